"""The camera's frames (slow, late) and the momentum-aware observer (ffdrake.observer) as Drake systems.

Both are discrete at the control rate and read the continuous plant's sensors at the tick itself, so the observer's
estimate of tick k (held over [t_k, t_k+1), a discrete state) comes from the joints measured at t_k: the control
loop through the encoders has no sample of delay (the roll mode of campaign.roll_mode stays deadbeat at 2 kHz).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, Diagram, DiagramBuilder, LeafSystem

from ffdrake import layouts
from ffdrake import observer as ob
from ffdrake.dynamics import RobotModel
from ffdrake.fast import FastModel
from ffdrake.fast import observer as compiled
from ffdrake.systems.common import pose_to_port, split

_F = layouts.CAMERA_FRAME
_INDEX, _TICK, _POSE, _TWIST = _F.start("index"), _F.start("tick"), _F.slice("ee_pose"), _F.slice("ee_twist")

FRAME_SIZE = layouts.CAMERA_FRAME.size


def frame_index(k: int, ratio: float) -> int | None:
    """The index of the frame a camera triggered by the control clock takes at tick k, or None: frame i is taken
    at the first tick at or after i / camera rate (ratio = control rate / camera rate >= 1)."""
    i = math.floor(k / ratio + 1e-9)
    return i if k == 0 or i > math.floor((k - 1) / ratio + 1e-9) else None


class CameraFrames(LeafSystem):
    """A camera at `camera_hz` (triggered by the control clock: a frame at the first tick at or after each frame
    time) whose frames arrive `latency_ticks` control periods after they were taken. Inputs `ee_pose` (12) and
    `ee_twist` (6): the camera's measurement now (EndEffectorCamera with its noise drawn per frame). Output
    `frame` (layouts.CAMERA_FRAME): at tick k the newest frame that has arrived (index -1 before the first). State:
    the frames in flight (a FIFO, newest first) and `arrived`, the newest frame taken at or before the last tick
    that has arrived by the next one: with a latency the output is that state (no calc; set at tick k - 1 for tick
    k, so a reader after tick k's update, a publish at t_k, sees tick k + 1's); without one, the frame taken at k
    if k takes one, else `arrived`."""

    def __init__(self, control_hz: float, camera_hz: float, latency_ticks: int):
        super().__init__()
        if not 0 < camera_hz <= control_hz:
            raise ValueError(f"CameraFrames: camera rate {camera_hz} Hz must be in (0, {control_hz}] Hz.")
        self._dt, self._ratio, self._L = 1.0 / control_hz, control_hz / camera_hz, int(latency_ticks)
        self._depth = int(math.ceil(self._L / self._ratio)) + 2
        init = np.zeros(self._depth * FRAME_SIZE)
        init[_INDEX::FRAME_SIZE] = -1.0
        self._pose = self.DeclareVectorInputPort("ee_pose", layouts.POSE.size)
        self._twist = self.DeclareVectorInputPort("ee_twist", 6)
        self._state = self.DeclareDiscreteState(BasicVector(init))
        self._arrived = self.DeclareDiscreteState(BasicVector(np.full(FRAME_SIZE, -1.0)))  # no frame: all -1
        self.DeclarePeriodicDiscreteUpdateEvent(self._dt, 0.0, self._push)
        if self._L > 0:
            self.DeclareStateOutputPort("frame", self._arrived)
        else:
            self.DeclareVectorOutputPort("frame", FRAME_SIZE, self._calc_frame,
                                         prerequisites_of_calc={self.time_ticket(), self.xd_ticket(),
                                                                self.all_input_ports_ticket()})

    def _tick(self, context) -> int:
        return int(round(context.get_time() / self._dt))

    def _push(self, context, discrete_state):
        k = self._tick(context)
        i = frame_index(k, self._ratio)
        j = min(k, k + 1 - self._L)  # the frame taken at j, if any, arrives at k + 1 (at k without latency)
        due = None if j < 0 else frame_index(j, self._ratio)
        if i is None and due is None:
            return
        x = discrete_state.get_mutable_value(self._state)
        if i is not None:
            x[FRAME_SIZE:] = x[:-FRAME_SIZE].copy()
            self._fill(x[:FRAME_SIZE], i, k, context)
        if due is not None:
            at = (int(x[_INDEX]) - due) * FRAME_SIZE  # newest first: the frame `due` is that many behind
            discrete_state.get_mutable_value(self._arrived)[:] = x[at:at + FRAME_SIZE]

    def _fill(self, y, i: int, k: int, context) -> None:
        y[_INDEX], y[_TICK] = i, k
        y[_POSE], y[_TWIST] = self._pose.Eval(context), self._twist.Eval(context)

    def _calc_frame(self, context, output):
        y = output.get_mutable_value()
        k = self._tick(context)
        i = frame_index(k, self._ratio)
        if i is not None:  # taken now and not late
            self._fill(y, i, k, context)
        else:
            y[:] = context.get_discrete_state(self._arrived).get_value()


class _ObserverLeaf(LeafSystem):
    """The filter: inputs as layouts.observer_inputs (`q`, `qdot`, `frame`, and with `wrench` the base wrench),
    discrete state groups `estimate` (the packed outputs, output `y`) and `filter` (ffdrake.observer's flat state
    with its history), updated once per control period by the compiled tick (ffdrake.fast.observer.ObserverTick;
    ffdrake.observer.step is its numpy reference)."""

    def __init__(self, model: RobotModel, settings: ob.Settings, *, wrench: bool = False):
        super().__init__()
        n, r = model.n, model.r
        self._dt = settings.dt
        out = layouts.observer_outputs(n, r)
        self._tick = compiled.ObserverTick(FastModel(model), settings, compiled.output_offsets(out))
        ports = {name: self.DeclareVectorInputPort(name, size)
                 for name, size in layouts.observer_inputs(n, wrench=wrench).fields}
        self._q, self._qdot, self._frame, self._wrench = (ports.get(name) for name in ("q", "qdot", "frame", "wrench"))
        est0 = np.zeros(out.size)
        est0[out.slice("ee_pose")] = pose_to_port(np.eye(3), np.zeros(3))
        self._est = self.DeclareDiscreteState(BasicVector(est0))
        self._filter = self.DeclareDiscreteState(BasicVector(ob.initial_vector(n, settings.history)))
        self.DeclarePeriodicDiscreteUpdateEvent(settings.dt, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)  # tick 0 before anything reads the estimate
        self.DeclareStateOutputPort("y", self._est)

    def _update(self, context, discrete_state):
        self._tick(discrete_state.get_mutable_value(self._filter), discrete_state.get_mutable_value(self._est),
                   int(round(context.get_time() / self._dt)), self._q.Eval(context), self._qdot.Eval(context),
                   self._frame.Eval(context), None if self._wrench is None else self._wrench.Eval(context))


class MomentumObserver(Diagram):
    """The momentum-aware observer of ffdrake.observer (an error-state EKF on X_TB and h) at the control rate.

    Inputs (layouts.observer_inputs): `q` (n) [rad], `qdot` (n) [rad/s] (the encoders at the tick), `frame`
    (CameraFrames). Outputs (layouts.observer_outputs), and `all` (them concatenated): `q`, `qdot`, `ee_pose`
    (12), `ee_twist` (6, [v_e; w_e] in E), `h` (6, about To in T),
    `v_n` (r): the inputs of the controllers, estimated at the tick (the EE from the propagated base pose and q,
    (3), (47)); `ready`, `base_pose`, `innovation`, `innovation_std`, `h_std` for logging. Until the first frame
    arrives the EE outputs are the target pose at rest and h = v_n = 0, for which every controller gives zero
    torque. `model` is the observer's own (the controller's) robot model. With `wrench`, an input `wrench` (6, the
    thrusters' F_b in B at Bo, [N; N m]) makes h follow the thrust in the propagation (h-dot = G(X_TB) F_b);
    without it h is conserved. A Diagram: the Python block `filter` reads the inputs and updates once per period,
    a Selector splits its state."""

    def __init__(self, model: RobotModel, settings: ob.Settings, *, wrench: bool = False):
        super().__init__()
        n, r = model.n, model.r
        b = DiagramBuilder()
        leaf = b.AddNamedSystem("filter", _ObserverLeaf(model, settings, wrench=wrench))
        for port, _ in layouts.observer_inputs(n, wrench=wrench).fields:
            b.ExportInput(leaf.GetInputPort(port), port)
        outputs = list(layouts.observer_outputs(n, r).fields)
        parts = b.AddNamedSystem("filter_outputs", split("y", outputs))
        b.Connect(leaf.GetOutputPort("y"), parts.get_input_port(0))
        for i, (port, _) in enumerate(outputs):
            b.ExportOutput(parts.get_output_port(i), port)
        b.ExportOutput(leaf.GetOutputPort("y"), "all")
        b.BuildInto(self)
