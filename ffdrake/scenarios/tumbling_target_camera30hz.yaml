# The composed scenario: the tumbling target of tumbling_target (800 kg, 2 deg/s about a non-principal axis), seen
# by the camera of paper_sec7_camera30hz (30 Hz, frames 50 ms late, 0.1 mm and 0.05 deg noise) through the
# momentum-aware observer (each frame moved into the fixed T with G's pose at its instant), with the base thrusters
# of paper_sec7_thrusters managing the servicer's momentum from 6 s, so the end effector holds G without leaving Q.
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
camera: {position: 1.0e-4, angle: 8.726646259971648e-4, linear_velocity: 3.0e-3, angular_velocity: 2.6e-2,
         sample_rate_hz: 30.0, delay_s: 0.05}
joint_sensors: {q: 1.0e-5, qdot: 3.0e-4}
# h conserved in the filter but for the thrust, which it is told (its wrench input): the model is the plant's here,
# and what remains of the EE error is the camera's noise, averaged by the filter (docs/tumbling-target.md).
observer: {enabled: true}
seed: 0
target:
  model: target_satellite
  grasp_frame: grasp
  rate_deg_s: 2.0
  axis: [1.0, 0.6, 0.3]
  com_velocity_mm_s: [0.0, 0.0, 0.0]
# Zero momentum would soon leave Q: the servicer would stay still while G swings about the target's CoM. h_cmd is
# the momentum with the longest window at 2 deg/s (the best initial momentum of `ffdrake singularity --scenario
# tumbling_target --best-momentum`, docs/measurements/tumbling), moved from Wo in W to To in T (the inertial frame G
# occupies at t = 0) [kg m/s; kg m^2/s]: the servicer drifts along with the grasp point.
thrusters: {enabled: true, compensate: true, layout: faces12, f_max_N: 10.0, start_s: 6.0, rate_hz: 10.0,
            k_linear: 1.0, k_angular: 1.0, isp_s: 220.0,
            h_cmd: [2.8074, -2.313, 22.4305, 16.309, -24.8257, -15.7049]}
