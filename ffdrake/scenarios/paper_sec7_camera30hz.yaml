# Section VII with real sensors: a tip camera at 30 Hz whose frames arrive 50 ms late, with noise
# 0.1 mm and 0.05 deg (1 sigma per axis), joint encoders read at the 2 kHz control rate with 1e-5 rad noise (the
# rates a filtered derivative of them: 3e-4 rad/s, the comparison's noise model), fused by the momentum-aware
# observer (ffdrake.observer; docs/observer.md). The paper's gains, unchanged: through the observer the roll loop
# closes on the encoders with no sample of delay (dt * D_r / I = 1.0 at 2 kHz, deadbeat).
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
# The camera twist (a derivative of its pose at 30 Hz) is used once, to initialise h from (46)-(48).
camera: {position: 1.0e-4, angle: 8.726646259971648e-4, linear_velocity: 3.0e-3, angular_velocity: 2.6e-2,
         sample_rate_hz: 30.0, delay_s: 0.05}
joint_sensors: {q: 1.0e-5, qdot: 3.0e-4}
# h is a state of the filter with a small random walk (1e-2 kg m/s and kg m^2/s per sqrt(s)): with an uncertain
# model the kinematics propagated between frames disagree with the plant's, and a strictly conserved h cannot absorb
# that (the uncertain member of the sweep ended at 0.59 mm with 0, 0.10 mm with 1e-2; docs/observer.md).
observer: {enabled: true, momentum_random_walk: [1.0e-2, 1.0e-2]}
seed: 0
