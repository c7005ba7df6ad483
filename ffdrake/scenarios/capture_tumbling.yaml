# The whole capture: the servicer of paper_sec7 with its momentum approaches the tumbling target of tumbling_target
# (800 kg, 2 deg/s about a non-principal axis), synchronizes with its grasp frame G, grasps it and brings the joined
# system to rest. The servicer navigates by a star tracker, a gyro and its encoders; the camera (30 Hz, frames 50 ms
# late) feeds the target's filter alone, which estimates G's motion for the laws and the momentum manager. The
# approach is fast (the grasp closes near 2.35 s, well inside the 19 s window of the arm without thrust); the
# thrusters would hold the servicer's momentum at the best window's until the grasp, and from it drive the joined
# momentum to zero while the joints are held (docs/capture.md).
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
fixed_step: true
max_step_s: 0.0005
accuracy: 1.0e-8
sigma_0: 0.02
camera: {position: 1.0e-4, angle: 8.726646259971648e-4, sample_rate_hz: 30.0, delay_s: 0.05}
joint_sensors: {q: 1.0e-5, qdot: 3.0e-4}
# The star tracker: 5 arcsec at 10 Hz, 50 ms late; the gyro: 1e-5 rad/s of white noise per tick, a bias of about
# 0.6 deg/h (2.7e-6 rad/s) that the navigation estimates.
navigation:
  enabled: true
  star_tracker: {angle: 2.4e-5, sample_rate_hz: 10.0, delay_s: 0.05}
  gyro: {angular_velocity: 1.0e-5, bias: [1.0e-6, -2.0e-6, 1.5e-6]}
target_filter: {enabled: true}
seed: 0
target:
  model: target_satellite
  grasp_frame: grasp
  rate_deg_s: 2.0
  axis: [1.0, 0.6, 0.3]
  com_velocity_mm_s: [0.0, 0.0, 0.0]
# h_cmd: the best window's momentum at 2 deg/s (tumbling_target_camera30hz), about To in T, until the grasp; then 0
# for the joined system. From 2.5 s: the grasp closes near 2.35 s, so the thrusters detumble from the start.
thrusters: {enabled: true, compensate: true, layout: faces12, f_max_N: 10.0, start_s: 2.5, rate_hz: 10.0,
            k_linear: 1.0, k_angular: 1.0, isp_s: 220.0,
            h_cmd: [2.8074, -2.313, 22.4305, 16.309, -24.8257, -15.7049]}
# The grasp's load limits: a run whose grasp force or torque exceeds one stops ("grasp load").
gripper: {enabled: true, max_force_N: 50.0, max_torque_Nm: 25.0}
detumble: {enabled: true}
