"""The tumbling target's systems: the target-state input, the camera that sees E relative to G, the estimator and
the laws with a moving reference (ffdrake.tracking), and the truth monitor relative to G.

Inputs `plant_state` are the robot's own state (FreeFloatingPlant.robot_state_port, layouts.plant_state);
`target_state` is the target instance's Drake state (layouts.TARGET_STATE). G's motion travels on the ports of
layouts.GRASP_MOTION: `grasp_pose` (G's pose in W, a pose port), `grasp_twist` (V_G = [v_G; w_G] in G) and
`grasp_acceleration` (A_G = d/dt V_G). Paper order (linear first) and body frames for every twist.

Each system but the truth monitor evaluates, with `fast` (the default), by one call of the compiled tracking kernels
(ffdrake.fast.tracking, `CompiledTracking`) per tick on work arrays allocated once; with fast=False by the reference
functions of ffdrake.tracking and ffdrake.target (numpy) over FastModel's methods for the robot (ee_state, estimate,
measured_terms). The truth monitor, evaluated at the logging period, stays on the reference functions.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import Diagram

from ffdrake import controllers as ctl
from ffdrake import layouts
from ffdrake import tracking as trk
from ffdrake.conventions import rotation_from_quaternion
from ffdrake.dynamics import RobotModel, SingularConfigurationError
from ffdrake.fast import MODE_DECOUPLING as FAST_DECOUPLING
from ffdrake.fast import MODE_EE_STATE, MODE_ESTIMATE, OK, FastModel
from ffdrake.fast import tracking as kernels
from ffdrake.fast.rotations import rotation_from_rotation_vector
from ffdrake.systems import _kernels
from ffdrake.plant import paper_state_from_vector
from ffdrake.systems.common import PackedLeaf, build_packed, measurements_from_vector, pose_to_port
from ffdrake.systems.evaluators import Computed, CompiledTruth, law_fields
from ffdrake.systems.monitor import truth
from ffdrake.systems.sensors import STREAMS, Draws, EndEffectorCamera, check_levels
from ffdrake.target import TargetBody, grasp_motion, momentum_W



def _plant_q(n: int) -> slice:
    """The slice of q in Drake's plant state (layouts.plant_state)."""
    return layouts.plant_state(n).slice("q")


def _input_offsets(mode: int, inputs: layouts.Layout, n: int) -> tuple[np.ndarray, int]:
    """(offsets of fast.tracking's quantities in u, the first entry of the target state in u) for a system's
    input layout."""
    if mode == kernels.MODE_GRASP:
        return np.zeros(0, dtype=np.int64), 0
    if mode == kernels.MODE_CAMERA:
        state = layouts.plant_state(n)
        return state.starts(*_kernels.STATE), state.size
    names = inputs.names
    k = inputs.start("ee_pose")
    first = {"p_TE": k + layouts.POSE.start("position"), "R_TE": k + layouts.POSE.start("rotation"),
             "nu_e": inputs.start("ee_twist")}
    return np.array([first[q] if q in first else inputs.start(q) if q in names else -1 for q in kernels.MEASURED],
                    dtype=np.int64), 0


def _output_offsets(mode: int, outputs: layouts.Layout) -> np.ndarray:
    """Where fast.tracking writes each output in y (kernels.GRASP_OUT for the sensor)."""
    if mode == kernels.MODE_GRASP:
        k = outputs.start("grasp_pose")
        return np.array([k + layouts.POSE.start("position"), k + layouts.POSE.start("rotation"),
                         outputs.start("grasp_twist"), outputs.start("grasp_acceleration")], dtype=np.int64)
    return _kernels.output_offsets(outputs)


class CompiledTracking:
    """y = a tracking system's outputs at u by one call of fast.tracking.tracking_into in `mode` (its arguments,
    work arrays and offsets allocated once). `fast`: the robot's FastModel (none for the target-state sensor);
    `body`: the target (the sensor, the camera); `gains`, `target`: the laws' gains and feedback linearization's
    LinearTarget. Raises SingularConfigurationError as the reference does."""

    _FAST_MODE = {kernels.MODE_GRASP: MODE_EE_STATE, kernels.MODE_CAMERA: MODE_EE_STATE,
                  kernels.MODE_ESTIMATE: MODE_ESTIMATE, kernels.MODE_DECOUPLING: FAST_DECOUPLING,
                  kernels.MODE_PD: FAST_DECOUPLING, kernels.MODE_FL: FAST_DECOUPLING}

    def __init__(self, mode: int, fast: FastModel | None, body: TargetBody | None, inputs: layouts.Layout,
                 outputs: layouts.Layout, *, gains: ctl.Gains | None = None, target: ctl.LinearTarget | None = None):
        self._fast = fast
        z1, z2 = np.zeros(0), np.zeros((0, 0))
        n = fast.n if fast is not None else 0
        robot = fast.kernel_args if fast is not None else (np.zeros(0, dtype=np.int64), z1, z1.copy(),
                                                             np.zeros(0, dtype=np.int64))
        tb, grasp = body.kernel_data if body is not None else (z1, z1)

        def mat(x):
            return z2 if x is None else np.ascontiguousarray(x, dtype=np.float64)

        g = gains
        fl = (np.linalg.inv(target.Lambda_x), target.D_x, np.linalg.inv(target.M_n0)) if target is not None else \
            (None, None, None)
        u_at, start = _input_offsets(mode, inputs, n)
        y_at = _output_offsets(mode, outputs)
        at = np.full((3, max(len(u_at), len(y_at), 1)), -1, dtype=np.int64)
        at[0, :len(u_at)], at[1, :len(y_at)], at[2, 0] = u_at, y_at, start
        tw = np.zeros(kernels.work_size(n) if fast is not None else 0)
        self._args = (mode, self._FAST_MODE[mode], *robot, tb, grasp, tw, np.zeros(kernels.WORK_INTS, dtype=np.int64),
                      mat(g and g.K), mat(g and g.D), mat(g and g.D_n), *(mat(x) for x in fl), z1, z2, at)
        self._q = _plant_q(n) if mode == kernels.MODE_CAMERA else inputs.slice("q") if fast is not None else None

    def __call__(self, u: np.ndarray, y: np.ndarray) -> None:
        st, sig = kernels.tracking_into(*self._args, u, y)
        if st == OK:
            return
        q = u[self._q]
        if st == kernels.SINGULAR_JX:
            raise SingularConfigurationError(
                f"J_x~nu of (18) is singular at q = {np.round(q, 4).tolist()}: the EE is turned by 180 deg from G, "
                "where feedback linearization cannot invert it; start closer to G or use the decoupling law.")
        raise self._fast.error(st, sig, q)


class TargetStateSensor(Diagram):
    """The target-state input: G's pose, twist and acceleration relative to W from the target's state (the truth),
    with optional white noise (standard deviations `noise_linear_velocity` [m/s], `noise_angular_velocity`
    [rad/s], `noise_linear_acceleration` [m/s^2], `noise_angular_acceleration` [rad/s^2], per axis, in G) and a
    constant `bias_twist` (6). Input `target_state` (13); outputs `grasp_pose`, `grasp_twist`,
    `grasp_acceleration` (layouts.GRASP_MOTION). Sampling and delay: sensors.add_sampling_and_delay after it.
    `fast`: G's motion by the compiled kernel (fast.tracking.grasp_motion), else target.grasp_motion."""

    def __init__(self, body: TargetBody, *, noise_linear_velocity: float = 0.0, noise_angular_velocity: float = 0.0,
                 noise_linear_acceleration: float = 0.0, noise_angular_acceleration: float = 0.0,
                 bias_twist=(0.0,) * 6, noise_period: float = 1e-3, seed: int = 0, fast: bool = True):
        super().__init__()
        self._body = body
        self._std = np.repeat([noise_linear_velocity, noise_angular_velocity, noise_linear_acceleration,
                               noise_angular_acceleration], 3)
        check_levels("TargetStateSensor", noise_period, self._std)
        self._bias = np.concatenate([np.asarray(bias_twist, dtype=float), np.zeros(6)])
        self._draws = Draws(seed, STREAMS["target"], noise_period, 12)
        inputs, outputs = layouts.TARGET_STATE.as_port("target_state"), layouts.GRASP_MOTION
        self._pose = outputs.slice("grasp_pose")
        self._rates = slice(self._pose.stop, outputs.size)
        self._compiled = CompiledTracking(kernels.MODE_GRASP, None, body, inputs, outputs) if fast else None
        leaf = PackedLeaf(inputs.size, outputs.size, self._calc, depends_on_time=bool(self._std.any()))
        build_packed(self, leaf, "grasp", inputs, outputs)

    def _calc(self, context, x, y):
        if self._compiled is None:
            R_WG, p_WG, V_G, A_G = grasp_motion(self._body, x)
            y[self._pose] = pose_to_port(R_WG, p_WG)
            y[self._rates] = np.concatenate([V_G, A_G]) + self._bias
        else:
            self._compiled(x, y)
            if self._bias.any():
                y[self._rates] += self._bias
        if self._std.any():
            y[self._rates] += self._std * self._draws(context.get_time())


def relative_ee_state(body: TargetBody, n: int, ee, x: np.ndarray, x_target: np.ndarray):
    """(R_GE, p_GE, nu_r): E's pose in G and its twist relative to G (in E) at the robot's state x and the target's
    x_target; `ee(R_GB, p_GB, q, v)` is an ee_state (FastModel.ee_state or sensors.ee_state)."""
    R_WG, p_WG, V_G, _ = grasp_motion(body, x_target)
    s = paper_state_from_vector(x, n)
    R_GE, p_GE, nu_e = ee(R_WG.T @ s.R_WB, R_WG.T @ (s.p_WB - p_WG), s.q, s.v)
    return R_GE, p_GE, nu_e - trk.reference_twist(R_GE, p_GE, V_G)


class GraspCamera(EndEffectorCamera):
    """The tip camera looking at the grasp frame G of a moving target: `ee_pose` is E's pose in G ([p_GE; R_GE]),
    `ee_twist` E's twist relative to G, nu_r = [v_r; w_r] in E. Inputs `plant_state` (the robot's) and
    `target_state` (the target's); noise and bias as EndEffectorCamera (`bias_position` in G). `fast`: one call
    of the compiled kernels (fast.tracking, G's motion shared with the target-state sensor), else
    `relative_ee_state` with FastModel.ee_state."""

    def __init__(self, model: RobotModel, body: TargetBody, **noise):
        self._body = body
        super().__init__(model, None, **noise)

    def _input_layout(self, n: int) -> layouts.Layout:
        return layouts.plant_state(n).as_port("plant_state") + layouts.TARGET_STATE.as_port("target_state")

    def _true_outputs(self, model: RobotModel, outputs: layouts.Layout, fast: bool):
        n = model.n
        if fast:
            return CompiledTracking(kernels.MODE_CAMERA, FastModel(model), self._body, self._input_layout(n), outputs)
        split = layouts.plant_state(n).size
        ee = FastModel(model).ee_state

        def outputs_of(u):
            R, p, nu_r = relative_ee_state(self._body, n, ee, u[:split], u[split:])
            return {"ee_pose": pose_to_port(R, p), "ee_twist": nu_r}
        return Computed(outputs_of, outputs)


class _Reader:
    """The Measurements, GraspMotion, h and v_n in a vector of `layout` (slices found once)."""

    def __init__(self, layout: layouts.Layout):
        self.layout = layout
        names = layout.names
        self._V, self._A = layout.slice("grasp_twist"), layout.slice("grasp_acceleration")
        self._h = layout.slice("h") if "h" in names else None
        self._v_n = layout.slice("v_n") if "v_n" in names else None

    def measurements(self, u: np.ndarray) -> ctl.Measurements:
        return measurements_from_vector(u, self.layout)

    def grasp(self, u: np.ndarray) -> trk.GraspMotion:
        return trk.GraspMotion(V_G=u[self._V], A_G=u[self._A])

    def momentum(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return u[self._h], u[self._v_n]


class TrackingEstimator(Diagram):
    """(46)-(48) for a moving G (tracking.estimate): h about G's current origin in G, v_n and nu_b from the joint
    sensors, the camera's relative measurements and the target-state input. Inputs: layouts.tracking_measurements;
    outputs: layouts.estimator_outputs. `fast`: one call of the compiled kernels (fast.tracking: nu_f, then
    (46)-(48) at the inertial measurements), else the reference: tracking.reference_twist and FastModel.estimate
    at the inertial measurements."""

    def __init__(self, model: RobotModel, *, fast: bool = True):
        super().__init__()
        self._model = model
        self._inputs, outputs = layouts.tracking_measurements(model.n), layouts.estimator_outputs(model.r)
        read = _Reader(self._inputs)
        f = FastModel(model)

        def outputs_of(u):
            m, g = read.measurements(u), read.grasp(u)
            h, v_n, nu_b = f.estimate(trk.inertial_measurements(m, trk.reference_twist(m.R_TE, m.p_TE, g.V_G)))
            return {"h": h, "v_n": v_n, "nu_b": nu_b}
        self._evaluate = (CompiledTracking(kernels.MODE_ESTIMATE, FastModel(model), None, self._inputs, outputs)
                          if fast else Computed(outputs_of, outputs))
        build_packed(self, PackedLeaf(self._inputs.size, outputs.size, self._calc), "estimate", self._inputs, outputs)

    def _calc(self, context, u, y):
        self._evaluate(u, y)


class TrackingController(Diagram):
    """The laws with a moving reference G (ffdrake.tracking): `law` = "decoupling" ((26), (29), (30) with the
    feedforward of G's twist and acceleration), "pd" ((49) with the same feedforward) or "fl" (feedback
    linearization; `target` its LinearTarget). Inputs: layouts.tracking_law_inputs ("pd": without `h`, `v_n`);
    outputs: layouts.law_outputs ("pd": `tau`). `fast`: one call of the compiled kernels (fast.tracking: the
    feedforward, the paper's terms and the law), else the reference functions of ffdrake.tracking (the terms by
    FastModel.measured_terms at the inertial measurements, the law in numpy)."""

    def __init__(self, model: RobotModel, gains: ctl.Gains, law: str, *, target: ctl.LinearTarget | None = None,
                 fast: bool = True):
        super().__init__()
        gains.check(model.r)
        if law not in ("decoupling", "pd", "fl"):
            raise ValueError(f"law = {law!r}: give 'decoupling', 'pd' or 'fl'.")
        self._model, self._gains, self._law, self._target = model, gains, law, target
        n, r = model.n, model.r
        if law == "pd":
            self._inputs, outputs = layouts.tracking_measurements(n), layouts.pd_outputs(n)
        else:
            self._inputs, outputs = layouts.tracking_law_inputs(n, r), layouts.law_outputs(n, r)
        self._fast = FastModel(model)
        self._read = _Reader(self._inputs)
        mode = {"decoupling": kernels.MODE_DECOUPLING, "pd": kernels.MODE_PD, "fl": kernels.MODE_FL}[law]
        self._evaluate = (CompiledTracking(mode, self._fast, None, self._inputs, outputs, gains=gains,
                                           target=target if law == "fl" else None)
                          if fast else Computed(self._outputs_of, outputs))
        build_packed(self, PackedLeaf(self._inputs.size, outputs.size, self._calc), "law", self._inputs, outputs)

    def _outputs_of(self, u: np.ndarray) -> dict:
        """The reference: ffdrake.tracking's law on the terms of FastModel.measured_terms."""
        m, g = self._read.measurements(u), self._read.grasp(u)
        gains, f = self._gains, self._fast
        ff = trk.feedforward(m, g)
        if self._law == "pd":
            t = f.measured_terms(ff.inertial)
            return {"tau": trk.pd_tracking_from_terms(t["M_N"], t["C_N"], t["Jhat_m"], m, ff, gains)}
        h, v_n = self._read.momentum(u)
        t = f.measured_terms(ff.inertial)
        if self._law == "decoupling":
            out = trk.decoupling_tracking_from_terms(t["M_N"], t["C_N"], t["Jhat_m"], t["N"][:, 6:], m, ff, h, v_n,
                                                     gains)
        else:
            out = trk.feedback_linearization_tracking_from_terms(t["M_N"], t["C_N"], t["Jhat_m"], t["N"][:, 6:], m,
                                                                 ff, h, v_n, gains, self._target)
        return law_fields(out)

    def _calc(self, context, u, y):
        self._evaluate(u, y)


def tracking_truth(model: RobotModel, body: TargetBody, x: np.ndarray, x_target: np.ndarray) -> dict:
    """The signals of layouts.tracking_truth at the robot's state x and the target's x_target: monitor.truth with
    G's current frame as T (errors, h about Go in G; nu_e_true becomes the twist relative to G) and each body's
    momentum about Wo in W (both conserved: no force between them)."""
    R_WG, p_WG, V_G, _ = grasp_motion(body, x_target)
    out = truth(model, RigidTransform(RotationMatrix(R_WG), p_WG), x)
    R_BE, p_BE = model.ee_pose_in_base(np.asarray(x[_plant_q(model.n)]))
    s = paper_state_from_vector(x, model.n)
    R_GE = R_WG.T @ s.R_WB @ R_BE
    p_GE = R_WG.T @ (s.p_WB + s.R_WB @ p_BE - p_WG)
    out["nu_e_true"] = out["nu_e_true"] - trk.reference_twist(R_GE, p_GE, V_G)
    h_G = out["h_true"]  # [p; L about Go] in G -> about Wo in W
    p_W, L_W = R_WG @ h_G[:3], R_WG @ h_G[3:]
    out["robot_momentum_W"] = np.concatenate([p_W, L_W + np.cross(p_WG, p_W)])
    out["target_momentum_W"] = target_momentum_W(body, x_target)
    return out


def target_momentum_W(body: TargetBody, x_target: np.ndarray) -> np.ndarray:
    """The target's momentum about Wo in W (target.momentum_W) from its Drake state."""
    f = layouts.TARGET_STATE.unpack(np.asarray(x_target))
    R = rotation_from_quaternion(f["target_quaternion"])
    w, c_W = f["target_angular_velocity"], R @ body.com_B
    return momentum_W(body, R, R.T @ w, f["target_position"] + c_W, f["target_linear_velocity"] + np.cross(w, c_W))


class CompiledTrackingTruth(CompiledTruth):
    """tracking_truth by the compiled truth kernel with T = G's current frame (its R_WT, p_WT written before each
    call), G's motion by fast.tracking.grasp_motion (into this monitor's own grasp array), then the twist relative
    to G (E's pose in G read back from the kernel's EE errors, fast.tracking.reference_twist) and each body's
    momentum about Wo in W (target.momentum_W, written out). u = [robot's plant state; target state] (the kernel
    reads the first part)."""

    def __init__(self, fast: FastModel, body: TargetBody, outputs: layouts.Layout):
        # G's motion at the last target state (layouts.GRASP_CACHE); the truth kernel reads X_WG from it as its X_WT
        self._grasp = g = np.zeros(layouts.GRASP_CACHE.size)
        self._R_WG, self._p_WG = g[kernels.G_RWG:kernels.G_RWG + 9].reshape(3, 3), g[kernels.G_PWG:kernels.G_PWG + 3]
        super().__init__(fast, layouts.plant_state(fast.n), outputs, (self._R_WG, self._p_WG))
        self._body, self._split = body, layouts.plant_state(fast.n).size
        self._tb, self._nu_f = body.kernel_data[0], np.zeros(6)
        self._R_WB, self._V_G = g[kernels.G_RWB:kernels.G_RWB + 9].reshape(3, 3), g[kernels.G_V:kernels.G_V + 6]
        ts = {name: slice(self._split + k, self._split + k + size) for name, k, size in layouts.TARGET_STATE}
        self._tp, self._tw = ts["target_position"], ts["target_angular_velocity"]
        self._tv = ts["target_linear_velocity"]
        at = outputs.slices
        self._err, self._rot, self._nu = at["ee_position_error"], at["ee_orientation_error"], at["nu_e_true"]
        self._h, self._robot, self._target = at["h_true"], at["robot_momentum_W"], at["target_momentum_W"]

    def __call__(self, u: np.ndarray, y: np.ndarray) -> None:
        kernels.grasp_motion(self._tb, u, self._split, self._grasp)
        R_WG, p_WG = self._R_WG, self._p_WG
        super().__call__(u, y)
        R_GE = rotation_from_rotation_vector(y[self._rot])  # E's attitude in G as a rotation vector
        p_GE = R_WG.T @ y[self._err]  # its position error in W
        kernels.reference_twist(R_GE, p_GE, self._V_G, 0, self._nu_f)
        y[self._nu] -= self._nu_f
        h_G = y[self._h]  # [p; L about Go] in G -> about Wo in W
        p_W = R_WG @ h_G[:3]
        y[self._robot][:3], y[self._robot][3:] = p_W, R_WG @ h_G[3:] + _cross(p_WG, p_W)
        b, R_WB, w = self._body, self._R_WB, u[self._tw]
        c_W = R_WB @ b.com_B
        p_cm, lin = u[self._tp] + c_W, b.mass * (u[self._tv] + _cross(w, c_W))
        y[self._target][:3], y[self._target][3:] = lin, R_WB @ (b.I_B @ (R_WB.T @ w)) + _cross(p_cm, lin)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of two 3-vectors (np.cross costs several times more on 3 entries)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


class TrackingTruthMonitor(Diagram):
    """True signals of the robot relative to the moving G, and each body's momentum (layouts.tracking_truth), for
    logging and stop checks (fed back only with momentum_source "truth": `h_true`, `v_n_true`). Inputs
    `plant_state` (the robot's), `target_state`; one output per signal and `all`. `fast`: compiled
    (CompiledTrackingTruth), else the reference functions (tracking_truth: numpy, pydrake)."""

    def __init__(self, model: RobotModel, body: TargetBody, fast: bool = True):
        super().__init__()
        self._model, self._body = model, body
        self._split = layouts.plant_state(model.n).size
        inputs = layouts.plant_state(model.n).as_port("plant_state") + layouts.TARGET_STATE.as_port("target_state")
        self._layout = layouts.tracking_truth(model.r)
        self._evaluate = (CompiledTrackingTruth(FastModel(model), body, self._layout) if fast else
                          Computed(lambda u: tracking_truth(self._model, self._body, u[:self._split],
                                                            u[self._split:]), self._layout))
        build_packed(self, PackedLeaf(inputs.size, self._layout.size, self._calc), "signals", inputs, self._layout,
                     packed_output="all")

    def layout(self) -> layouts.Layout:
        return self._layout

    def _calc(self, context, u, y):
        self._evaluate(u, y)
