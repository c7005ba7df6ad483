"""The servicer's own navigation sensors (a star tracker, a gyro) and its navigation filter (ffdrake.navigation) as
Drake systems: the base pose, twist and momentum without the camera.

All three are clocked by the control rate. The star tracker's samples go through the camera's delay line
(systems.observer.CameraFrames): each carries the tick it was taken at, so the navigation corrects the state of
that tick and re-propagates. The gyro is read by the navigation at the tick itself (no sample of delay), as the
encoders are.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, Diagram, DiagramBuilder, LeafSystem

from ffdrake import layouts
from ffdrake import navigation as nav
from ffdrake.dynamics import RobotModel
from ffdrake.fast import FastModel
from ffdrake.fast import navigation as compiled
from ffdrake.observer import fast_joint_terms
from ffdrake.systems.common import build_packed
from ffdrake.systems.observer import CameraFrames
from ffdrake.systems.sensors import STREAMS, Draws, check_levels

_NO_NOISE = np.zeros(3)  # the draw of a noiseless sensor (read-only, as Draws' samples: one compiled signature)
_NO_NOISE.flags.writeable = False


class _Attitude(LeafSystem):
    """The star tracker's measurement now: `attitude` (layouts.POSE: R_WB exp([e]^), zero position) and `twist` (6,
    zero: the camera-frame layout's slot), e a rotation vector in B of white noise drawn once per `period`
    (compiled: fast.navigation.attitude_sample)."""

    def __init__(self, n: int, noise_angle: float, period: float, seed: int):
        super().__init__()
        self._quat = layouts.plant_state(n).start("base_quaternion")
        self._std = float(noise_angle)
        self._draws = Draws(seed, STREAMS["star_tracker"], period, 3)
        self._x = self.DeclareVectorInputPort("plant_state", layouts.plant_state(n).size)
        prereq = {self.all_input_ports_ticket()} | ({self.time_ticket()} if self._std else set())
        self.DeclareVectorOutputPort("attitude", layouts.POSE.size, self._calc, prerequisites_of_calc=prereq)
        self.DeclareVectorOutputPort("twist", 6, lambda context, output: output.SetZero(),
                                     prerequisites_of_calc={self.nothing_ticket()})

    def _calc(self, context, output):
        e = self._draws(context.get_time()) if self._std else _NO_NOISE
        compiled.attitude_sample(self._x.Eval(context), self._quat, self._std, e, output.get_mutable_value())


class StarTracker(Diagram):
    """A star tracker at `rate_hz` (triggered by the control clock at `control_hz`: a sample at the first tick at
    or after each sample time) whose samples arrive `latency_ticks` control periods after they were taken, each the
    base attitude R_WB times exp([e]^), e a rotation vector in B of white noise `noise_angle` [rad] per axis (one
    draw per sample, seeded by (seed, sample index)). Input `plant_state` (the robot's Drake state,
    layouts.plant_state). Output `star_frame` (layouts.STAR_FRAME): the newest sample that has arrived, with the
    tick it was taken at (index -1 before the first). A Diagram: the Python block `attitude` measures, the delay
    line `samples` (systems.observer.CameraFrames) samples and delays."""

    def __init__(self, n: int, control_hz: float, rate_hz: float, latency_ticks: int, *, noise_angle: float = 0.0,
                 seed: int = 0):
        super().__init__()
        if latency_ticks < 0:
            raise ValueError(f"StarTracker: latency_ticks must be >= 0, got {latency_ticks}.")
        check_levels("StarTracker", 1.0 / rate_hz if rate_hz > 0 else 1.0, noise_angle)
        b = DiagramBuilder()
        frames = b.AddNamedSystem("samples", CameraFrames(control_hz, rate_hz, int(latency_ticks)))
        att = b.AddNamedSystem("attitude", _Attitude(n, noise_angle, 1.0 / rate_hz, seed))
        b.Connect(att.GetOutputPort("attitude"), frames.GetInputPort("ee_pose"))
        b.Connect(att.GetOutputPort("twist"), frames.GetInputPort("ee_twist"))
        b.ExportInput(att.GetInputPort("plant_state"), "plant_state")
        b.ExportOutput(frames.GetOutputPort("frame"), "star_frame")
        b.BuildInto(self)


class Gyro(LeafSystem):
    """A rate gyro on the base: w_B = R_WB^T w_WB_W (the base's angular velocity in B) plus a constant `bias` (3, in
    B [rad/s]) and white noise of `noise` [rad/s] per axis, drawn once per `noise_period` [s] (seeded by (seed,
    sample index); give the control period so that each tick reads its own sample). Input `plant_state` (the
    robot's Drake state); output `w_B` (3) [rad/s]. Compiled: fast.navigation.gyro_rate."""

    def __init__(self, n: int, *, noise: float = 0.0, bias=(0.0, 0.0, 0.0), noise_period: float = 5e-4,
                 seed: int = 0):
        super().__init__()
        check_levels("Gyro", noise_period, noise)
        state = layouts.plant_state(n)
        self._at = state.starts("base_quaternion", "base_angular_velocity")
        self._std, self._bias = float(noise), np.asarray(bias, dtype=float).reshape(3)
        self._draws = Draws(seed, STREAMS["gyro"], noise_period, 3)
        self._x = self.DeclareVectorInputPort("plant_state", state.size)
        prereq = {self.all_input_ports_ticket()} | ({self.time_ticket()} if self._std else set())
        self.DeclareVectorOutputPort("w_B", 3, self._calc, prerequisites_of_calc=prereq)

    def _calc(self, context, output):
        e = self._draws(context.get_time()) if self._std else _NO_NOISE
        compiled.gyro_rate(self._x.Eval(context), self._at, self._bias, self._std, e, output.get_mutable_value())


class _NavigationLeaf(LeafSystem):
    """The filter: input `u` (layouts.navigation_inputs), discrete state groups `estimate` (the packed outputs)
    and `filter` (ffdrake.navigation's flat state with its history), updated once per control period by the
    compiled tick (ffdrake.fast.navigation.tick; ffdrake.navigation.step is its numpy reference) with the joints'
    terms of FastModel.joint_terms."""

    def __init__(self, model: RobotModel, settings: nav.Settings, X_WT, x0: np.ndarray, *, wrench: bool = False):
        super().__init__()
        n, r = model.n, model.r
        if settings.n != n or settings.r != r or not math.isclose(settings.mass, model.total_mass, rel_tol=1e-12):
            raise ValueError(f"BaseNavigation: the settings are for n = {settings.n}, r = {settings.r}, mass "
                             f"{settings.mass} kg, the model has {n}, {r}, {model.total_mass} kg; build them from it.")
        self._cfg, self._kernel_cfg = settings, nav.kernel_settings(settings)
        self._fast = FastModel(model)
        self._R_WT = np.array(X_WT.rotation().matrix(), dtype=float, order="C")
        self._in, self._out = layouts.navigation_inputs(n, wrench=wrench), layouts.navigation_outputs(n, r)
        self._u = self.DeclareVectorInputPort("u", self._in.size)
        self._q = self._in.slice("q")
        self._at = nav.tick_offsets(settings, self._in, self._out)
        x0 = np.asarray(x0, dtype=float)
        q0 = x0[layouts.plant_state(n).slice("q")]
        x = nav.initial_vector(settings, *nav.initial_state(x0, self._R_WT, X_WT.translation(),
                                                            fast_joint_terms(self._fast)(q0), settings))
        self._est = self.DeclareDiscreteState(BasicVector(np.zeros(self._out.size)))
        self._filter = self.DeclareDiscreteState(BasicVector(x))
        self.DeclarePeriodicDiscreteUpdateEvent(settings.dt, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)  # tick 0 before anything reads the estimate
        self.DeclareStateOutputPort("y", self._est)

    def _update(self, context, discrete_state):
        u = self._u.Eval(context)
        k = int(round(context.get_time() / self._cfg.dt))
        T, R_BE, p_BE = self._fast.joint_terms(u[self._q])
        x, y = discrete_state.get_mutable_value(self._filter), discrete_state.get_mutable_value(self._est)
        status, j = compiled.tick(x, self._at, k, u, T, R_BE, p_BE, self._R_WT, self._kernel_cfg, y)
        nav.check_status(status, j, k, self._cfg)


class BaseNavigation(Diagram):
    """The servicer's navigation of ffdrake.navigation (an attitude MEKF with the gyro bias, the linear momentum and
    the CoM dead-reckoned) at the control rate, in place of the camera-based MomentumObserver.

    Inputs (layouts.navigation_inputs): `q` (n) [rad], `qdot` (n) [rad/s] (the encoders at the tick),
    `star_frame` (StarTracker's), `gyro` (3, w_B in B [rad/s]; Gyro's `w_B`) and with `wrench` the thrusters' F_b
    (6, in B at Bo [N; N m]; without it the thrust is zero). Outputs (layouts.navigation_outputs), and `all` (them
    concatenated): `q`, `qdot`, `ee_pose` (12, X_TE), `ee_twist` (6, [v_e; w_e] in E), `h` (6, about To in T),
    `v_n` (r), `ready` (1 from the first tick), `base_pose` (12, X_TB) as MomentumObserver's; `base_twist` (6, nu_b
    = [v_b; w_b] in B); `attitude_innovation` (3), `attitude_innovation_std` (3), `attitude_std` (3),
    `gyro_bias` (3) for logging. `model` is the controller's robot model, X_WT the fixed frame T, `x0` the nominal
    initial robot state (Drake's, layouts.plant_state) the dead reckoning starts from, with the settings' errors.
    A Diagram (common.build_packed): a Selector gathers the inputs, the Python block `filter` updates once per
    period, a Selector splits its state."""

    def __init__(self, model: RobotModel, settings: nav.Settings, X_WT, x0: np.ndarray, *, wrench: bool = False):
        super().__init__()
        leaf = _NavigationLeaf(model, settings, X_WT, x0, wrench=wrench)
        build_packed(self, leaf, "filter", layouts.navigation_inputs(model.n, wrench=wrench),
                     layouts.navigation_outputs(model.n, model.r), packed_output="all")
