"""The scenario schema: the dataclasses a scenario YAML file is read into (pydrake.common.yaml.yaml_load_typed),
every field with its unit and default."""

from dataclasses import dataclass, field

@dataclass
class GainsConfig:
    """Gains of (17)/(30)/(49). Args:
        K_t: translational stiffness [N/m]. K_r: rotational stiffness [N m/rad].
        D_t: translational damping [N s/m]. D_r: rotational damping [N m s/rad].
        D_n: null-space damping [N m s/rad] on v_n (the redundant joints' rate, see dynamics.nullspace_basis).
    """

    K_t: float = 165.0  # N/m
    K_r: float = 20.0  # N m/rad
    D_t: float = 175.0  # N s/m
    D_r: float = 20.0  # N m s/rad
    D_n: float = 40.0  # N m s/rad


@dataclass
class SamplingConfig:
    """A sensor's sampling and transport delay (the fields every sensor config starts with). Args:
        sample_rate_hz: 0 = continuous; else a zero-order hold at that rate (and the noise is drawn per sample).
        delay_s: transport delay [s], a whole number of samples. period: noise sample period when continuous [s].
    """

    sample_rate_hz: float = 0.0  # Hz
    delay_s: float = 0.0  # s
    period: float = 1e-3  # s


@dataclass
class CameraConfig(SamplingConfig):
    """The end-effector camera: white Gaussian noise (per axis), bias, sampling and transport delay. Args:
        position [m], angle [rad], linear_velocity [m/s], angular_velocity [rad/s]: noise standard deviations.
        bias_position [m] (in T), bias_angle [rad] (rotation vector in E), bias_twist [m/s, rad/s] (6): biases.
        The sampling and delay: SamplingConfig.
    """

    position: float = 0.0  # m
    angle: float = 0.0  # rad
    linear_velocity: float = 0.0  # m/s
    angular_velocity: float = 0.0  # rad/s
    bias_position: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # m
    bias_angle: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # rad
    bias_twist: list[float] = field(default_factory=lambda: [0.0] * 6)  # m/s, rad/s


@dataclass
class JointSensorConfig(SamplingConfig):
    """The joint encoders and rate sensors. Args:
        q [rad], qdot [rad/s]: noise standard deviations. bias_q [rad], bias_qdot [rad/s]: biases (all joints).
        The sampling and delay: SamplingConfig.
    """

    q: float = 0.0  # rad
    qdot: float = 0.0  # rad/s
    bias_q: float = 0.0  # rad
    bias_qdot: float = 0.0  # rad/s


@dataclass
class TargetSensorConfig(SamplingConfig):
    """The target-state input: G's pose, twist and acceleration relative to the inertial frame as the controller
    reads them (the truth by default). White noise (standard deviations, per axis) on the twist V_G and the
    acceleration A_G (body frame G) and a bias on the twist; sampling and transport delay. Args:
        linear_velocity [m/s], angular_velocity [rad/s], linear_acceleration [m/s^2], angular_acceleration
        [rad/s^2]: noise. bias_twist [m/s, rad/s] (6): a bias on the twist. The sampling and delay:
        SamplingConfig.
    """

    linear_velocity: float = 0.0  # m/s
    angular_velocity: float = 0.0  # rad/s
    linear_acceleration: float = 0.0  # m/s^2
    angular_acceleration: float = 0.0  # rad/s^2
    bias_twist: list[float] = field(default_factory=lambda: [0.0] * 6)  # m/s, rad/s


@dataclass
class TargetConfig:
    """A tumbling target: the target becomes a second free body whose grasp frame G the end effector
    must reach and hold; G starts at the paper's target pose (target_dp_cm, target_dphi_deg). Args:
        model: "" = no target body (T fixed in inertial space, as in the paper); else a packaged target
            (`target_satellite`) or an SDF file (in a scenario file, relative to its folder) of one link.
        grasp_frame: the name of G in the target's model.
        rate_deg_s: the initial tumble rate [deg/s]. axis: its axis in the target's body frame (normalised; a
            non-principal axis nutates). com_velocity_mm_s: the target CoM's initial velocity in W [mm/s].
        sensor: the target-state input's noise, bias, rate and delay (TargetSensorConfig).
    """

    model: str = ""
    grasp_frame: str = "grasp"
    rate_deg_s: float = 0.0  # deg/s
    axis: list[float] = field(default_factory=lambda: [1.0, 0.6, 0.3])  # in the target's body frame
    com_velocity_mm_s: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # mm/s
    sensor: TargetSensorConfig = field(default_factory=TargetSensorConfig)


@dataclass
class ThrusterConfig:
    """Base thrusters that dump the momentum (ffdrake.thrusters, ffdrake.momentum_management). Args:
        enabled: add the thrusters (off: the paper's free-floating plant).
        compensate: the laws with momentum (decoupling, fl) cancel the thrust (controllers.thrust_compensation,
            from (28) with h-dot != 0); False: the naive variant, the law unchanged (h-dot = 0 assumed). PD (49)
            ignores h and is never compensated: the baseline under the same actuation.
        layout: the thruster layout (thrusters.LAYOUTS). size_m: the base cube's side [m] (0 = read from the model's
            base box, plant.base_cube_side; give it for a base of another shape). lever_m: the
            thrusters' offset on a face [m] (0 = 0.4 size_m). f_max_N: the largest thrust of each [N].
        start_s: when the dumping starts [s] (the first command sample at or after it). rate_hz: the command rate.
        k_linear, k_angular: K_h of the momentum law [1/s]. h_cmd: the commanded momentum about To in T (with a
            tumbling target, T is the inertial frame G occupies at t = 0) [kg m/s (3); kg m^2/s (3)] (empty =
            zero). isp_s: the specific impulse of the propellant [s].
    """

    enabled: bool = False
    compensate: bool = True
    layout: str = "faces12"
    size_m: float = 0.0  # m (0 = the model's base cube)
    lever_m: float = 0.0  # m (0 = 0.4 size_m)
    f_max_N: float = 10.0  # N
    start_s: float = 0.0  # s
    rate_hz: float = 10.0  # Hz
    k_linear: float = 1.0  # 1/s
    k_angular: float = 1.0  # 1/s
    h_cmd: list[float] = field(default_factory=list)  # kg m/s, kg m^2/s
    isp_s: float = 220.0  # s (hydrazine)


@dataclass
class ObserverConfig:
    """The momentum-aware observer (ffdrake.observer; docs/observer.md): when enabled, the controllers read its
    estimate at the control rate instead of the sensors and (46)-(48). The camera's rate and latency are
    camera.sample_rate_hz and camera.delay_s (a whole number of control periods); the encoders are read at every
    control tick. Args:
        enabled: use the observer (needs control_rate_hz > 0 and camera.sample_rate_hz > 0).
        position_std [m], angle_std [rad]: the camera noise the filter assumes (0 = the camera's own, camera.position
            and camera.angle); the encoder and twist noise it assumes are the sensors' own.
        pose_random_walk: [position m/sqrt(s), angle rad/sqrt(s)]: process noise on the base pose (model error).
        momentum_random_walk: [linear kg m/s/sqrt(s), angular kg m^2/s/sqrt(s)]: process noise on h (0 = conserved).
        initial_momentum_std: [linear kg m/s, angular kg m^2/s]: added to h's initial covariance.
    """

    enabled: bool = False
    position_std: float = 0.0  # m
    angle_std: float = 0.0  # rad
    pose_random_walk: list[float] = field(default_factory=lambda: [0.0, 0.0])  # m/sqrt(s), rad/sqrt(s)
    momentum_random_walk: list[float] = field(default_factory=lambda: [0.0, 0.0])  # kg m/s/sqrt(s), kg m^2/s/sqrt(s)
    initial_momentum_std: list[float] = field(default_factory=lambda: [0.0, 0.0])  # kg m/s, kg m^2/s


@dataclass
class StarTrackerConfig(SamplingConfig):
    """The star tracker on the base, which measures the base attitude R_WB. Args:
        angle [rad]: white noise, a rotation vector in B (per axis and sample).
        The sampling and delay: SamplingConfig (the delay a whole number of control periods).
    """

    angle: float = 2.4e-5  # rad (5 arcsec)
    sample_rate_hz: float = 10.0  # Hz
    delay_s: float = 0.05  # s


@dataclass
class GyroConfig:
    """The rate gyro on the base, read at every control tick, which measures the base angular velocity w_B (in B).
    Args:
        angular_velocity [rad/s]: white noise (per axis and tick). bias [rad/s]: a constant bias (3, in B).
    """

    angular_velocity: float = 1e-5  # rad/s
    bias: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # rad/s


@dataclass
class NavigationConfig:
    """The servicer's navigation from the sensors a servicer carries, never the camera (ffdrake.navigation): the
    attitude from the star tracker and the gyro (an attitude and gyro-bias filter), the linear momentum and the CoM
    dead-reckoned from the initial state and the thrust, the joints from the encoders. When enabled the laws and the
    momentum manager read it instead of the estimator (46)-(48) or the observer. Args:
        enabled: use it (needs control_rate_hz > 0). star_tracker, gyro: the sensors.
        initial_linear_momentum_error: added to the navigation's initial linear momentum of the servicer, in T
            [kg m/s] (3; empty = none: the initial state is known). The angular momentum needs no such error: the
            gyro measures it.
    """

    enabled: bool = False
    star_tracker: StarTrackerConfig = field(default_factory=StarTrackerConfig)
    gyro: GyroConfig = field(default_factory=GyroConfig)
    initial_linear_momentum_error: list[float] = field(default_factory=list)  # kg m/s


@dataclass
class TargetFilterConfig:
    """The target's motion estimated from the camera (ffdrake.target_filter): each frame of E relative to G, taken at
    camera.sample_rate_hz and camera.delay_s late, is composed with the navigation's pose of E into a measured pose of
    G, and an EKF with the target's torque-free motion (Euler's equations, the nominal inertia) estimates its pose,
    angular velocity and CoM velocity; the laws and the momentum manager read the estimate. Needs a target,
    the camera sampled, and the navigation (so that no sensor enters two filters). Args:
        enabled: estimate the target (else the target-state input, target.sensor).
        position_std [m], angle_std [rad]: the measured pose's noise the filter assumes (0 = the camera's own).
        angular_velocity_std [rad/s], linear_velocity_std [m/s]: the prior's standard deviations (the prior's mean
            is a target at rest).
        angular_acceleration_walk [rad/s^2/sqrt(Hz)], linear_acceleration_walk [m/s^2/sqrt(Hz)]: process noise.
    """

    enabled: bool = False
    position_std: float = 0.0  # m
    angle_std: float = 0.0  # rad
    angular_velocity_std: float = 0.1  # rad/s
    linear_velocity_std: float = 0.05  # m/s
    angular_acceleration_walk: float = 0.0  # rad/s^2/sqrt(Hz)
    linear_acceleration_walk: float = 0.0  # m/s^2/sqrt(Hz)


@dataclass
class GripperConfig:
    """The gripper (ffdrake.gripper; the defaults' reasons: gripper.GripperSettings): it closes once E has held G
    within the tolerances for dwell_s, then joins E and G with a stiff spring-damper about the pose X_EG it closed
    at. Args:
        enabled: add the gripper (needs a target).
        position_mm [mm], angle_deg [deg], linear_velocity_mm_s [mm/s], angular_velocity_deg_s [deg/s]: the
            closing tolerances on E relative to G. dwell_s [s]: how long they must hold.
        k_t [N/m], k_r [N m/rad], d_t [N s/m], d_r [N m s/rad]: the joint's stiffness and damping.
        check_rate_hz: the closing logic's rate [Hz].
        max_force_N [N], max_torque_Nm [N m]: the grasp's load limits: a run whose grasp force or torque (the
            peaks at the checks since the closing) exceeds one stops there, "grasp load: ..." (0 = no limit).
    """

    enabled: bool = False
    position_mm: float = 5.0  # mm
    angle_deg: float = 2.0  # deg
    linear_velocity_mm_s: float = 5.0  # mm/s
    angular_velocity_deg_s: float = 1.0  # deg/s
    dwell_s: float = 0.2  # s
    k_t: float = 1.0e5  # N/m
    k_r: float = 2.0e3  # N m/rad
    d_t: float = 1.0e3  # N s/m
    d_r: float = 5.0  # N m s/rad
    check_rate_hz: float = 100.0  # Hz
    max_force_N: float = 0.0  # N
    max_torque_Nm: float = 0.0  # N m


@dataclass
class DetumbleConfig:
    """After the grasp (ffdrake.detumble): the joints held where they closed by computed torque on the joined
    system's dynamics, and the thrusters driving the joined momentum to zero. Args:
        enabled: switch to it at the grasp (needs the gripper and the thrusters).
        K_p [1/s^2], K_d [1/s]: the joints' hold, qdd_des = -K_p (q - q_grasp) - K_d qdot. The wrist sensor is read
            at the control ticks, so the torque reaches the payload's with a lag of some 7 s (the 800 kg target
            against the arm's links, ffdrake.detumble); the hold is stable for K_d / K_p well above it (20 s here;
            4 and 4 oscillate and diverge within 20 s).
        tau_max_Nm: the joint torque limits [N m] (one, or one per joint; empty = the model's effort limits).
        correction_time_s: the time constant [s] with which the joined angular momentum (about the joined CoM) the
            thrusters drive to zero forgets its error at the grasp, pulled towards the rigid model (J2) on the
            measured motion (ffdrake.systems.capture.JoinedMomentumEstimate; 0 = the thrust dead-reckoned alone).
    The thrusters' law and gains (thrusters.k_linear, k_angular) drive the joined momentum to zero.
    """

    enabled: bool = False
    K_p: float = 0.1  # 1/s^2
    K_d: float = 2.0  # 1/s
    tau_max_Nm: list[float] = field(default_factory=list)  # N m
    correction_time_s: float = 2.0  # s


@dataclass
class Scenario:
    """One run. Args:
        model: the plant's model: a packaged name (`free_floating_7dof` / `free_floating_6dof`), or an SDF, URDF or
            Drake model directives (.dmd.yaml) file (in a scenario file, relative to that file's folder; load_scenario
            makes it absolute).
        controller_model: the same for the controller's and estimator's own model ("" = the plant's).
        ee_frame: the name of the end-effector frame E in the model (and the controller's model): `ee` in the
            packaged ones; a ROS arm's is often `tool0` or `flange` (a scoped name, `arm::tool0`, picks the model
            instance of a directives model).
        ee_offset: E's pose in that frame, [x, y, z, roll, pitch, yaw] [m, deg] (empty = E is the frame itself).
        packages: the folders of the packages the model's `package://` URIs name, {name: folder} (relative to the
            scenario file's folder); a model file's own package (the first package.xml from its folder up) needs
            none.
        drop_world_weld: remove the model's weld of its root link to the world (a ROS URDF's `world` link), so that
            the root floats (a warning line says so).
        weld_joints: joints of the model welded where they stand at zero (a gripper's prismatic fingers), by name.
        q0_deg: initial joint angles [deg]. qdot0_deg_s: initial joint rates [deg/s] (empty = zero).
        base_linear_velocity_mm_s, base_angular_velocity_deg_s: initial base body twist [v_b; w_b] in B.
        base_momentum: if not empty, the initial momentum about B in B [h_bt (kg m/s); h_br (kg m^2/s)]; the
            base twist is then solved from (4) for the given joint rates (and the two fields above are ignored).
        momentum_scale: multiplies the initial base twist (or base_momentum) (0 = no momentum for zero rates).
        target_dp_cm: target position step from the initial EE position, in the world frame [cm].
        target_dphi_deg: target rotation step, roll-pitch-yaw about world axes through the EE [deg].
        gains: see GainsConfig. controller: "decoupling", "pd" (49) or "fl" (exact feedback linearization).
        momentum_source: where the decoupling (and fl) controller gets h and v_n: "estimator" (46)-(48) or "truth".
        control_rate_hz: 0 for continuous control, else the controller's sample rate (a zero-order hold on the plant
            state it measures, or on its torques: see holds_state).
        duration_s: simulated time [s]. accuracy: the error-controlled integrator's target accuracy.
        integrator: Drake integrator scheme (e.g. "runge_kutta3", "radau3"). max_step_s: its largest step [s].
        fixed_step: take steps of exactly max_step_s without error control (the accuracy is then unused; the
            schemes "runge_kutta2", "explicit_euler" always do). With sampled control and max_step_s the control
            period, RK3 takes one step per period either way; the packaged scenarios do so (the error control never
            shrank a step in their runs; tests/test_scenario.py, and docs/performance.md).
        publish_period_s: logging period [s]. sigma_0: the bound of the region Q (32); a run stops below it.
        redundant_joints: 1-based joints forming T_r of footnote 3 (empty = the model's default: joint 3).
        camera: the EE camera's noise, bias, rate, delay (CameraConfig). joint_sensors: the same for q, qdot
            (JointSensorConfig). The estimator and controllers see the measured signals, the analysis the true ones.
        seed: seeds every random draw of the run.
        target: a tumbling target (TargetConfig; none by default).
        thrusters: base thrusters that dump the momentum (ThrusterConfig; off by default).
        observer: the momentum-aware observer between the sensors and the controller (ObserverConfig).
        navigation: the servicer's navigation from a star tracker, a gyro and the encoders (NavigationConfig).
        target_filter: the target's motion estimated from the camera (TargetFilterConfig).
        gripper: the grasp (GripperConfig). detumble: the law after the grasp (DetumbleConfig).
    """

    model: str = "free_floating_7dof"
    controller_model: str = ""
    ee_frame: str = "ee"
    ee_offset: list[float] = field(default_factory=list)  # m, deg
    packages: dict[str, str] = field(default_factory=dict)
    drop_world_weld: bool = False
    weld_joints: list[str] = field(default_factory=list)
    q0_deg: list[float] = field(default_factory=lambda: [0.0, 60.0, 0.0, -60.0, 0.0, 30.0, 0.0])  # deg
    qdot0_deg_s: list[float] = field(default_factory=list)  # deg/s
    base_linear_velocity_mm_s: list[float] = field(default_factory=lambda: [-2.0, 1.0, 53.0])  # mm/s
    base_angular_velocity_deg_s: list[float] = field(default_factory=lambda: [-0.2, -3.3, 0.2])  # deg/s
    base_momentum: list[float] = field(default_factory=list)  # kg m/s (3), kg m^2/s (3)
    momentum_scale: float = 1.0  # -
    target_dp_cm: list[float] = field(default_factory=lambda: [-3.5, 0.0, -3.0])  # cm
    target_dphi_deg: list[float] = field(default_factory=lambda: [0.0, 5.0, 0.0])  # deg
    gains: GainsConfig = field(default_factory=GainsConfig)
    controller: str = "decoupling"
    momentum_source: str = "estimator"
    control_rate_hz: float = 2000.0  # Hz (0 = continuous)
    duration_s: float = 30.0  # s
    accuracy: float = 1e-8  # -
    integrator: str = "runge_kutta3"
    max_step_s: float = 0.01  # s
    fixed_step: bool = False  # True: steps of exactly max_step_s, no error control
    publish_period_s: float = 0.01  # s
    sigma_0: float = 0.02  # -
    redundant_joints: list[int] = field(default_factory=list)  # 1-based
    camera: CameraConfig = field(default_factory=CameraConfig)
    joint_sensors: JointSensorConfig = field(default_factory=JointSensorConfig)
    seed: int = 0
    target: TargetConfig = field(default_factory=TargetConfig)
    thrusters: ThrusterConfig = field(default_factory=ThrusterConfig)
    observer: ObserverConfig = field(default_factory=ObserverConfig)
    navigation: NavigationConfig = field(default_factory=NavigationConfig)
    target_filter: TargetFilterConfig = field(default_factory=TargetFilterConfig)
    gripper: GripperConfig = field(default_factory=GripperConfig)
    detumble: DetumbleConfig = field(default_factory=DetumbleConfig)
