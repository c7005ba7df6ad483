# Section VII of the paper: the 7-DoF robot of Table I with linear and angular momentum, a step of the end
# effector, the momentum decoupling control (26), (29), (30) with the estimator (46)-(48), sampled at 2 kHz.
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
duration_s: 30.0
# RK3 (the default scheme) in steps of the 0.5 ms control period: the same run as with error control to 1e-8
# (fixed_step: false, max_step_s: 0.01), which never shrinks a step below the control period here (identical
# states), without the cost of the error estimate (tests/test_scenario.py).
fixed_step: true
max_step_s: 0.0005
accuracy: 1.0e-8
sigma_0: 0.02
seed: 0
