# Beyond the paper's limit: Section VII's scenario (paper_sec7), with base thrusters that dump the
# momentum once the end effector has converged, so the arm holds the target for 120 s and never leaves Q. The
# decoupling law cancels the thrust (its terms of (28) with h-dot != 0, from the achieved thrust).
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
duration_s: 120.0
fixed_step: true
max_step_s: 0.0005
accuracy: 1.0e-8
sigma_0: 0.02
seed: 0
# 12 thrusters of 10 N on the base's faces, commanded at 10 Hz from t = 6 s (the EE has converged to 0.05 mm at
# 5.65 s in paper_sec7), driving h to zero with K_h = 1/s.
thrusters:
  enabled: true
  compensate: true
  layout: faces12
  f_max_N: 10.0
  start_s: 6.0
  rate_hz: 10.0
  k_linear: 1.0
  k_angular: 1.0
  isp_s: 220.0
