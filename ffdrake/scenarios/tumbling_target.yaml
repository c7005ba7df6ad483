# Synchronizing with a tumbling target. The paper's robot, start and momentum (Section VII); the target
# is a free 800 kg satellite-like body (target_satellite) whose grasp frame G starts at the paper's target pose
# (the step target_dp_cm, target_dphi_deg from the initial EE pose) and tumbles at 2 deg/s about a non-principal
# axis (it nutates). The moving-reference decoupling law (ffdrake.tracking) holds E on G until the arm leaves Q.
model: free_floating_7dof
q0_deg: [0.0, 60.0, 0.0, -60.0, 0.0, 30.0, 0.0]
base_linear_velocity_mm_s: [-2.0, 1.0, 53.0]
base_angular_velocity_deg_s: [-0.2, -3.3, 0.2]
target_dp_cm: [-3.5, 0.0, -3.0]
target_dphi_deg: [0.0, 5.0, 0.0]
gains: {K_t: 165.0, K_r: 20.0, D_t: 175.0, D_r: 20.0, D_n: 40.0}
controller: decoupling
momentum_source: estimator
control_rate_hz: 2000.0
duration_s: 60.0
fixed_step: true
max_step_s: 0.0005
accuracy: 1.0e-8
sigma_0: 0.02
seed: 0
target:
  model: target_satellite
  grasp_frame: grasp
  rate_deg_s: 2.0
  axis: [1.0, 0.6, 0.3]
  com_velocity_mm_s: [0.0, 0.0, 0.0]
