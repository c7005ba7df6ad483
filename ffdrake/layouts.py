"""Every vector layout of the systems, declared once as data: named consecutive slices built from n and r.

The systems declare their ports from these, the compiled kernels read their offsets (`Layout.starts`), the loggers
record them and `Traces` names its signals after them. Sizes: n joints, r = n - 6.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Layout:
    """Named consecutive slices of a vector: `fields` ((name, size), ...) in order; `units` (name -> description
    with units) where known."""

    fields: tuple[tuple[str, int], ...]
    units: dict[str, str] = field(default_factory=dict, compare=False)

    @property
    def size(self) -> int:
        return sum(size for _, size in self.fields)

    @property
    def names(self) -> list[str]:
        return [name for name, _ in self.fields]

    def __iter__(self):
        """(name, first entry, size) of each field."""
        k = 0
        for name, size in self.fields:
            yield name, k, size
            k += size

    def __add__(self, other: Layout) -> Layout:
        """This layout followed by `other`."""
        return Layout(self.fields + other.fields, {**self.units, **other.units})

    def as_port(self, name: str) -> Layout:
        """The whole vector as one field `name` (one port carrying it)."""
        return Layout(((name, self.size),))

    def start(self, name: str) -> int:
        return next(k for field_name, k, _ in self if field_name == name)

    def slice(self, name: str) -> slice:
        k = self.start(name)
        return slice(k, k + dict(self.fields)[name])

    @functools.cached_property
    def slices(self) -> dict[str, slice]:
        """The slice of each field, by name (computed once per layout)."""
        return {name: slice(k, k + size) for name, k, size in self}

    def span(self, first: str, last: str) -> slice:
        """The slice from the field `first` through the field `last` (consecutive fields)."""
        return slice(self.slices[first].start, self.slices[last].stop)

    def starts(self, *names: str) -> np.ndarray:
        """The first entries of the named fields (all, in order, by default): the offsets the kernels read."""
        first = {name: k for name, k, _ in self}
        return np.array([first[name] for name in (names or self.names)], dtype=np.int64)

    def unpack(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """The fields of x (views)."""
        return {name: x[k:k + size] for name, k, size in self}


# The base pose, the first entries of Drake's state of the free-floating plant whatever n: the quaternion
# [w, x, y, z] of R_WB (Drake's order, scalar first) and p_WB.
BASE_POSE = Layout((("base_quaternion", 4), ("base_position", 3)))


@functools.lru_cache(maxsize=None)
def plant_state(n: int) -> Layout:
    """Drake's state of the free-floating plant: the base pose (BASE_POSE), q, Drake's base velocities (angular, then
    linear, in W) and qdot (see ffdrake.conventions). Drake's positions are span("base_quaternion", "q"), its
    velocities span("base_angular_velocity", "qdot")."""
    return BASE_POSE + Layout((("q", n), ("base_angular_velocity", 3), ("base_linear_velocity", 3), ("qdot", n)))


# A pose port: [p (3); R column-major (9)].
POSE = Layout((("position", 3), ("rotation", 9)))

# The camera's outputs: the EE pose in T and its body twist [v_e; w_e] in E.
CAMERA = Layout((("ee_pose", POSE.size), ("ee_twist", 6)))


def joint_sensors(n: int) -> Layout:
    return Layout((("q", n), ("qdot", n)))


def measurements(n: int) -> Layout:
    """What the estimator and the controllers measure: the joint sensors' and the camera's outputs."""
    return joint_sensors(n) + CAMERA


def momentum(r: int) -> Layout:
    """The momentum h (46) and the null-space velocity v_n (47)."""
    return Layout((("h", 6), ("v_n", r)))


def estimator_outputs(r: int) -> Layout:
    return momentum(r) + Layout((("nu_b", 6),))


def law_inputs(n: int, r: int) -> Layout:
    """The inputs of the momentum laws (decoupling, feedback linearization)."""
    return measurements(n) + momentum(r)


def law_outputs(n: int, r: int) -> Layout:
    """The outputs of the momentum laws: the torque and its parts."""
    return Layout((("tau", n), ("f_e", 6), ("f_n", r), ("sigma_min", 1)))


def pd_outputs(n: int) -> Layout:
    return Layout((("tau", n),))


# The truth monitor's signals, in order: name -> (size, None for r; description with units).
_TRUTH = (
    ("ee_position_error", 3, "p_WE - p_WT in W [m]"),
    ("ee_position_error_norm", 1, "|p_WE - p_WT| [m]"),
    ("ee_orientation_error", 3, "rotation vector of R_TE [rad]"),
    ("base_position", 3, "p_WB [m]"),
    ("base_quaternion", 4, "quaternion of R_WB [w, x, y, z]"),
    ("base_rpy", 3, "roll-pitch-yaw of R_WB [rad]"),
    ("h_true", 6, "momentum about To in T [kg m/s; kg m^2/s]"),
    ("v_n_true", None, "null-space velocity N v [rad/s]"),
    ("sigma_min", 1, "sigma_min(Jhat_m) of the plant's model"),
    ("nu_e_true", 6, "EE body twist [v_e; w_e] in E [m/s; rad/s]"),
)


def truth(r: int) -> Layout:
    """The truth monitor's signals (one output port each, and all of them concatenated)."""
    return Layout(tuple((name, r if size is None else size) for name, size, _ in _TRUTH),
                  {name: units for name, _, units in _TRUTH})


def momentum_manager_inputs(n: int) -> Layout:
    """The momentum manager's inputs (systems.thrusters.MomentumManager): q, the EE pose in T and the estimated h."""
    return Layout((("q", n), ("ee_pose", POSE.size), ("h", 6)))


def thrust_compensation_inputs(n: int) -> Layout:
    """The thrust compensation's inputs (systems.thrusters.ThrustCompensation): q and the achieved base wrench."""
    return Layout((("q", n), ("wrench", 6)))


def wrench_in_target_inputs(n: int) -> Layout:
    """The inputs of systems.thrusters.WrenchInTarget: Drake's plant state and the achieved base wrench."""
    return Layout((("plant_state", plant_state(n).size), ("wrench", 6)))


# The base thrusters' logged signals (ffdrake.systems.thrusters), m thrusters: name -> (size, None for m; units).
_THRUSTERS = (
    ("thrust", None, "thrust of each thruster [N]"),
    ("thruster_wrench", 6, "the base wrench they give, [force; torque about Bo] in B [N; N m]"),
    ("thruster_impulse", None, "integral of each thrust [N s]"),
    ("thrust_momentum", 6, "integral of their wrench about To in T [N s; N m s]"),
)


def thruster_signals(m: int) -> dict[str, Layout]:
    """The thrusters' logged ports, one signal each, by logger name (m thrusters)."""
    return {name: Layout(((name, m if size is None else size),), {name: units}) for name, size, units in _THRUSTERS}


# A camera frame as systems.observer.CameraFrames outputs it: its index (-1 before the first), the control tick it
# was taken at, and the camera's outputs then.
CAMERA_FRAME = Layout((("index", 1), ("tick", 1))) + CAMERA


# The external wrench on the servicer's base as an estimator reads it (the thrust, and the grasp's pull).
BASE_WRENCH = Layout((("wrench", 6),), {"wrench": "N; N m, in B at Bo"})


def _described(fields) -> Layout:
    """The Layout of (name, size, description) triples, the descriptions as its units."""
    return Layout(tuple((name, size) for name, size, _ in fields), {name: units for name, _, units in fields})


def observer_inputs(n: int, *, wrench: bool = False) -> Layout:
    """The momentum-aware observer's inputs: the encoders at the tick and the newest camera frame, and with
    `wrench` the base thrusters' wrench (F_b [force; torque about Bo] in B, as the momentum manager's `wrench`)."""
    base = joint_sensors(n) + CAMERA_FRAME.as_port("frame")
    return base + BASE_WRENCH if wrench else base


_OBSERVER_LOG = (
    ("ready", 1, "1 once the first camera frame has initialised the observer"),
    ("base_pose", POSE.size, "the estimated base pose X_TB as a pose port"),
    ("innovation", 6, "the last frame's residual [p_TE (in T) m; rotation vector (in E) rad]"),
    ("innovation_std", 6, "its predicted standard deviation, sqrt diag S [m; rad]"),
    ("h_std", 6, "the estimated standard deviation of h, sqrt diag P_h [kg m/s; kg m^2/s]"),
)


def observer_outputs(n: int, r: int) -> Layout:
    """The observer's outputs: what the momentum laws read (the measurements and h, v_n, estimated at the tick),
    then what is logged of the filter."""
    return law_inputs(n, r) + _described(_OBSERVER_LOG)


# Names in Traces of the observer's logged outputs (the rest are the state's, or logged by "h_est" and "v_n").
_OBSERVER_TRACED = {"ee_pose": "ee_pose_est", "ee_twist": "ee_twist_est", "ready": "observer_ready",
                    "base_pose": "base_pose_est", "innovation": "innovation", "innovation_std": "innovation_std",
                    "h_std": "h_std"}


# The servicer's navigation (ffdrake.navigation, systems.navigation.BaseNavigation).

# A star-tracker sample as systems.navigation.StarTracker outputs it: a camera frame (CAMERA_FRAME, from
# systems.observer.CameraFrames: index (-1 before the first), the control tick it was taken at) whose `ee_pose`
# holds the measured attitude R_WB as a pose port with zero position, and whose `ee_twist` is zero.
STAR_FRAME = CAMERA_FRAME


def navigation_inputs(n: int, *, wrench: bool = False) -> Layout:
    """The navigation's inputs: the encoders at the tick, the newest star-tracker sample (STAR_FRAME), the gyro
    (w_B, 3, in B [rad/s]) and with `wrench` the base thrusters' F_b ([force; torque about Bo] in B)."""
    base = joint_sensors(n) + STAR_FRAME.as_port("star_frame") + Layout((("gyro", 3),))
    return base + BASE_WRENCH if wrench else base


_NAVIGATION_LOG = (
    ("ready", 1, "1 from the first tick (the filter starts from the nominal initial state)"),
    ("base_pose", POSE.size, "the estimated base pose X_TB as a pose port"),
    ("base_twist", 6, "the estimated base twist nu_b = [v_b; w_b] in B [m/s; rad/s]"),
    ("attitude_innovation", 3, "the last star-tracker residual, a rotation vector in B [rad]"),
    ("attitude_innovation_std", 3, "its predicted standard deviation, sqrt diag S [rad]"),
    ("attitude_std", 3, "the attitude's estimated standard deviation, sqrt diag P_theta (in B) [rad]"),
    ("gyro_bias", 3, "the estimated gyro bias in B [rad/s]"),
)


def navigation_outputs(n: int, r: int) -> Layout:
    """The navigation's outputs: what the momentum laws read (as observer_outputs begins: the measurements
    and h, v_n at the tick; then `ready` and `base_pose`), then the base twist and what is logged of the filter."""
    return law_inputs(n, r) + _described(_NAVIGATION_LOG)



# ---------------------------------------------------------------------------------------------------------------
# A tumbling target: a second free body, its grasp frame G, and the laws that track G.

# The target's Drake state (a free body): the pose of its body frame (quaternion [w, x, y, z], p_WBo) and its spatial
# velocity (angular, then linear, in W).
TARGET_STATE = Layout((("target_quaternion", 4), ("target_position", 3), ("target_angular_velocity", 3),
                       ("target_linear_velocity", 3)))

# The target body packed for the compiled tracking kernels (TargetBody.kernel_data, ffdrake.fast.tracking).
TARGET_BODY = Layout((("com_B", 3), ("I_B", 9), ("I_B_inv", 9), ("R_BG", 9), ("p_BG", 3), ("Ad_GB", 36)))
# G's motion at one target state, the array the tracking systems of one body share: the state it is at, R_WB, G's
# pose in W, V_B, A_B, V_G, A_G, scratch, and 1 once set.
GRASP_CACHE = Layout((("state", 13), ("R_WB", 9), ("R_WG", 9), ("p_WG", 3), ("V_B", 6), ("A_B", 6), ("V_G", 6),
                      ("A_G", 6), ("scratch", 6), ("set", 1)))

# The target-state input: G's pose in W, its body twist V_G = [v_G; w_G] in G and that twist's rate A_G.
GRASP_MOTION = Layout((("grasp_pose", POSE.size), ("grasp_twist", 6), ("grasp_acceleration", 6)))


# The target filter's estimate (ffdrake.target_filter), for logging: the body state, the std of the error state at
# the last frame's tick (sqrt diag P: [rad; rad/s; m; m/s]), the last innovation [m (W); rad (G)] and its predicted
# std (sqrt diag S).
TARGET_ESTIMATE = Layout((("w_B", 3), ("com_position", 3), ("com_velocity", 3), ("std", 12), ("innovation", 6),
                          ("innovation_std", 6)),
                         {"w_B": "the target's angular velocity in B [rad/s]", "com_position": "p_cm in W [m]",
                          "com_velocity": "v_cm in W [m/s]",
                          "std": "sqrt diag P at the last frame [rad; rad/s; m; m/s]",
                          "innovation": "the last frame's residual [m (in W); rad (in G)]",
                          "innovation_std": "its predicted std, sqrt diag S [m; rad]"})
# The target filter's outputs: G's motion (as ffdrake.systems.target.TargetStateSensor's), the target's momentum
# about Wo in W, 1 once the first frame has arrived, and the estimate.
TARGET_FILTER_OUTPUTS = GRASP_MOTION + Layout((("target_momentum", 6), ("ready", 1),
                                               ("estimate", TARGET_ESTIMATE.size)))


# The gripper's discrete state, its `status` output (systems.gripper.Gripper) (times in s, NaN until they happen).
GRIPPER_STATUS = Layout(
    (("closed", 1), ("tolerance_since", 1), ("close_time", 1), ("pose_at_close", POSE.size),
     ("twist_at_close", 6), ("energy_at_close", 1), ("peak_force", 1), ("peak_torque", 1)),
    {"closed": "1 once closed (never reopens), else 0",
     "tolerance_since": "time since when E has held G within the tolerances at every check, NaN if not now [s]",
     "close_time": "time of closing, NaN while open [s]",
     "pose_at_close": "X_EG0, G's pose in E at closing (the joint's rest pose), a pose port [m; -]",
     "twist_at_close": "G's motion relative to E's body at closing, [w; v] in W (gripper.relative_motion) "
                       "[rad/s; m/s]",
     "energy_at_close": "kinetic energy at closing above the locked motion's, T_rel of gripper.load_bound [J]",
     "peak_force": "largest |f| of the joint at the checks since closing [N]",
     "peak_torque": "largest |t| of the joint at the checks since closing [N m]"})


def plant_state_with_target(n: int) -> Layout:
    """Drake's state of the plant holding the robot and then the target: positions (the robot's, the target's),
    then velocities (the robot's, the target's)."""
    robot, target = plant_state(n), TARGET_STATE
    pos = lambda layout, k: layout.fields[:k]  # noqa: E731
    vel = lambda layout, k: layout.fields[k:]  # noqa: E731
    return Layout(pos(robot, 3) + pos(target, 2) + vel(robot, 3) + vel(target, 2))


def tracking_measurements(n: int) -> Layout:
    """What the tracking estimator and laws read: the joint sensors, the camera (E relative to G: `ee_pose` X_GE,
    `ee_twist` nu_r in E) and the target-state input."""
    return measurements(n) + GRASP_MOTION


def tracking_law_inputs(n: int, r: int) -> Layout:
    """The inputs of the tracking laws with momentum (decoupling, feedback linearization)."""
    return tracking_measurements(n) + momentum(r)


# The tracking truth monitor's signals: the truth signals with G's current frame as T (their meaning changes where
# named here), then each body's momentum about Wo in W.
_TRACKING_TRUTH_UNITS = {
    "ee_position_error": "p_WE - p_WG in W [m]",
    "ee_position_error_norm": "|p_WE - p_WG| [m]",
    "ee_orientation_error": "rotation vector of R_GE [rad]",
    "h_true": "the robot's momentum about Go in G (G's current frame) [kg m/s; kg m^2/s]",
    "nu_e_true": "EE body twist relative to G, nu_r = [v_r; w_r] in E [m/s; rad/s]",
    "robot_momentum_W": "the robot's momentum about Wo in W [kg m/s; kg m^2/s]",
    "target_momentum_W": "the target's momentum about Wo in W [kg m/s; kg m^2/s]",
}


def tracking_truth(r: int) -> Layout:
    """The tracking truth monitor's signals (one output port each, and all of them concatenated)."""
    base = truth(r)
    return Layout(base.fields + (("robot_momentum_W", 6), ("target_momentum_W", 6)),
                  {**base.units, **_TRACKING_TRUTH_UNITS})


def logged_signals(n: int, r: int, *, thrusters: int = 0, observer: bool = False, target: bool = False,
                   navigation: bool = False, target_filter: bool = False, gripper: bool = False,
                   detumble: bool = False) -> dict[str, Layout]:
    """What each logger of a scenario's Diagram records, by logger name: the layout of the logged port, of which
    Traces keeps the named signals of `traced_signals` (`thrusters`: their number, 0 without; `target`: a scenario
    with a tumbling target; the others: the features of that name). With the observer (or the navigation), `h_est`
    and `v_n` are its estimates and `observer` (`navigation`) records all its outputs."""
    out = {"state": plant_state_with_target(n) if target else plant_state(n),
           "truth": tracking_truth(r) if target else truth(r), "h_est": Layout((("h_est", 6),)),
           "v_n": Layout((("v_n", r),)), "tau": pd_outputs(n)}
    if observer:
        out["observer"] = observer_outputs(n, r)
    if navigation:
        out["navigation"] = navigation_outputs(n, r)
    if target_filter:
        out.update(target_filter=TARGET_ESTIMATE, grasp_pose_est=Layout((("grasp_pose", POSE.size),)))
    out.update(thruster_signals(thrusters) if thrusters else {})
    if gripper:
        out.update(gripper=GRIPPER_STATUS, grasp_wrench=Layout((("grasp_wrench", 6),)))
    if detumble:
        out.update(joined_momentum=Layout((("joined_momentum", 6),)),
                   joined_momentum_rigid=Layout((("joined_momentum_rigid", 6),)))
    return out


# What Traces calls the signals of the estimators' loggers (those not listed are not kept).
_TRACED_NAMES = {
    "observer": _OBSERVER_TRACED,
    "navigation": {"ee_pose": "ee_pose_est", "ee_twist": "ee_twist_est", "ready": "navigation_ready",
                   "base_pose": "base_pose_est", "base_twist": "base_twist_est",
                   "attitude_innovation": "attitude_innovation", "attitude_innovation_std": "attitude_innovation_std",
                   "attitude_std": "attitude_std", "gyro_bias": "gyro_bias_est"},
    "target_filter": {name: f"target_{name}_est" for name in TARGET_ESTIMATE.names},
    "grasp_pose_est": {"grasp_pose": "grasp_pose_est"},
    "gripper": {name: f"gripper_{name}" for name in GRIPPER_STATUS.names},
    "joined_momentum": {"joined_momentum": "joined_momentum_est"},
    "joined_momentum_rigid": {"joined_momentum_rigid": "joined_momentum_rigid_est"},
}


def traced_signals(n: int, r: int, **features) -> dict[str, list[tuple[str, int, int]]]:
    """Per logger, the signals Traces keeps: (name, first entry, size) in the logged port's layout (`features` as
    logged_signals takes them)."""
    logged = logged_signals(n, r, **features)
    out = {name: list(layout) for name, layout in logged.items()}
    out["state"] = [s for s in out["state"] if s[0] in ("q", "qdot")]
    for logger, names in _TRACED_NAMES.items():
        if logger in out:
            out[logger] = [(names[name], k, size) for name, k, size in out[logger] if name in names]
    return out
