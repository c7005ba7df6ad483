"""The camera's frames (slow, late) and the momentum-aware observer (ffdrake.observer) as Drake systems.

Both are discrete at the control rate and read the continuous plant's sensors at the tick itself, so the observer's
estimate of tick k (held over [t_k, t_k+1), a discrete state) comes from the joints measured at t_k: the control
loop through the encoders has no sample of delay (the roll mode of campaign.roll_mode stays deadbeat at 2 kHz).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, Diagram, DiagramBuilder, LeafSystem

from ffdrake import observer as ob
from ffdrake.dynamics import RobotModel
from ffdrake.fast import FastModel
from ffdrake.systems.common import POSE_SIZE, concatenation, pose_to_port, split

FRAME_SIZE = 2 + POSE_SIZE + 6  # [frame index (-1: none); tick taken; ee_pose (12); ee_twist (6)]


def frame_index(k: int, ratio: float) -> int | None:
    """The index of the frame a camera triggered by the control clock takes at tick k, or None: frame i is taken
    at the first tick at or after i / camera rate (ratio = control rate / camera rate >= 1)."""
    i = math.floor(k / ratio + 1e-9)
    return i if k == 0 or i > math.floor((k - 1) / ratio + 1e-9) else None


class CameraFrames(LeafSystem):
    """A camera at `camera_hz` (triggered by the control clock: a frame at the first tick at or after each frame
    time) whose frames arrive `latency_ticks` control periods after they were taken. Inputs `ee_pose` (12) and
    `ee_twist` (6): the camera's measurement now (EndEffectorCamera with its noise drawn per frame). Output
    `frame` (FRAME_SIZE): the newest frame that has arrived, [index; tick taken; ee_pose; ee_twist] (index -1
    before the first). State: the frames in flight (a FIFO, newest first)."""

    def __init__(self, control_hz: float, camera_hz: float, latency_ticks: int):
        super().__init__()
        if not 0 < camera_hz <= control_hz:
            raise ValueError(f"CameraFrames: camera rate {camera_hz} Hz must be in (0, {control_hz}] Hz.")
        self._dt, self._ratio, self._L = 1.0 / control_hz, control_hz / camera_hz, int(latency_ticks)
        self._depth = int(math.ceil(self._L / self._ratio)) + 2
        init = np.zeros(self._depth * FRAME_SIZE)
        init[0::FRAME_SIZE] = -1.0
        self._pose = self.DeclareVectorInputPort("ee_pose", POSE_SIZE)
        self._twist = self.DeclareVectorInputPort("ee_twist", 6)
        self._state = self.DeclareDiscreteState(BasicVector(init))
        self.DeclarePeriodicDiscreteUpdateEvent(self._dt, 0.0, self._push)
        self.DeclareVectorOutputPort("frame", FRAME_SIZE, self._calc_frame,
                                     prerequisites_of_calc={self.time_ticket(), self.xd_ticket(),
                                                            self.all_input_ports_ticket()})

    def _tick(self, context) -> int:
        return int(round(context.get_time() / self._dt))

    def _push(self, context, discrete_state):
        k = self._tick(context)
        i = frame_index(k, self._ratio)
        if i is None:
            return
        x = discrete_state.get_mutable_vector(self._state).get_mutable_value()
        x[FRAME_SIZE:] = x[:-FRAME_SIZE].copy()
        x[0], x[1] = i, k
        x[2:2 + POSE_SIZE] = self._pose.Eval(context)
        x[2 + POSE_SIZE:FRAME_SIZE] = self._twist.Eval(context)

    def _calc_frame(self, context, output):
        y = output.get_mutable_value()
        k = self._tick(context)
        if self._L == 0 and frame_index(k, self._ratio) is not None:  # taken now and not late
            y[0], y[1] = frame_index(k, self._ratio), k
            y[2:2 + POSE_SIZE] = self._pose.Eval(context)
            y[2 + POSE_SIZE:] = self._twist.Eval(context)
            return
        x = context.get_discrete_state(self._state).get_value().reshape(self._depth, FRAME_SIZE)
        for f in x:
            if f[0] >= 0 and f[1] + self._L <= k:
                y[:] = f
                return
        y[:] = -1.0


def observer_outputs(n: int, r: int) -> list[tuple[str, int]]:
    """The observer's output ports (name, size), in the order of its packed output: the controllers' measurement
    inputs and h, v_n, then what is logged: `ready` (1 once initialised), `base_pose` (X_TB as a pose port),
    `innovation` ([p (T); rotation vector (E)] of the last frame), `innovation_std` (sqrt diag S there), `h_std`
    (sqrt diag of h's covariance)."""
    return [("q", n), ("qdot", n), ("ee_pose", POSE_SIZE), ("ee_twist", 6), ("h", 6), ("v_n", r), ("ready", 1),
            ("base_pose", POSE_SIZE), ("innovation", 6), ("innovation_std", 6), ("h_std", 6)]


class _ObserverLeaf(LeafSystem):
    """The filter: input `u` = [q; qdot; frame], discrete state groups `estimate` (the packed outputs) and
    `filter` (ffdrake.observer's flat state with its history), updated once per control period."""

    def __init__(self, model: RobotModel, settings: ob.Settings):
        super().__init__()
        n, r = model.n, model.r
        self._cfg, self._n, self._r = settings, n, r
        self._terms = ob.fast_joint_terms(FastModel(model))
        self._sizes = observer_outputs(n, r)
        self._u = self.DeclareVectorInputPort("u", 2 * n + FRAME_SIZE)
        est0 = np.zeros(sum(s for _, s in self._sizes))
        self._out = dict(zip((name for name, _ in self._sizes), np.cumsum([0] + [s for _, s in self._sizes])))
        est0[self._out["ee_pose"]:self._out["ee_pose"] + POSE_SIZE] = pose_to_port(np.eye(3), np.zeros(3))
        self._est = self.DeclareDiscreteState(BasicVector(est0))
        self._filter = self.DeclareDiscreteState(BasicVector(ob.initial_vector(n, settings.history)))
        self.DeclarePeriodicDiscreteUpdateEvent(settings.dt, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)  # tick 0 before anything reads the estimate
        self.DeclareStateOutputPort("y", self._est)

    def _update(self, context, discrete_state):
        n, cfg = self._n, self._cfg
        u = self._u.Eval(context)
        q, qdot, fr = u[:n], u[n:2 * n], u[2 * n:]
        k = int(round(context.get_time() / cfg.dt))
        frame = None
        if fr[0] >= 0:
            R_TE = fr[2 + 3:2 + POSE_SIZE].reshape(3, 3, order="F")
            frame = ob.Frame(int(fr[0]), int(fr[1]), R_TE, fr[2:5], fr[2 + POSE_SIZE:])
        terms = self._terms(q)
        x = discrete_state.get_mutable_vector(self._filter).get_mutable_value()
        ob.step(x, cfg, k, q, qdot, terms, frame)
        c = ob.current(x, cfg)
        y = discrete_state.get_mutable_vector(self._est).get_mutable_value()
        o = self._out
        y[o["q"]:o["q"] + n], y[o["qdot"]:o["qdot"] + n] = q, qdot
        if not c["ready"]:  # the target pose at rest, h = v_n = 0: every law of ffdrake.controllers gives tau = 0
            return
        R_TE, p_TE, nu_e, v_n, _ = ob.estimate_outputs(c["R_TB"], c["p_TB"], c["h"], terms, qdot)
        y[o["ee_pose"]:o["ee_pose"] + POSE_SIZE] = pose_to_port(R_TE, p_TE)
        y[o["ee_twist"]:o["ee_twist"] + 6] = nu_e
        y[o["h"]:o["h"] + 6] = c["h"]
        y[o["v_n"]:o["v_n"] + self._r] = v_n
        y[o["ready"]] = 1.0
        y[o["base_pose"]:o["base_pose"] + POSE_SIZE] = pose_to_port(c["R_TB"], c["p_TB"])
        y[o["innovation"]:o["innovation"] + 6] = c["innovation"]
        y[o["innovation_std"]:o["innovation_std"] + 6] = c["innovation_std"]
        y[o["h_std"]:o["h_std"] + 6] = np.sqrt(np.diag(c["P"])[6:])


class MomentumObserver(Diagram):
    """The momentum-aware observer of ffdrake.observer (an error-state EKF on X_TB and h) at the control rate.

    Inputs: `q` (n) [rad], `qdot` (n) [rad/s] (the encoders at the tick), `frame` (CameraFrames). Outputs
    (`observer_outputs`): `q`, `qdot`, `ee_pose` (12), `ee_twist` (6, [v_e; w_e] in E), `h` (6, about To in T),
    `v_n` (r): the inputs of the controllers, estimated at the tick (the EE from the propagated base pose and q,
    (3), (47)); `ready`, `base_pose`, `innovation`, `innovation_std`, `h_std` for logging. Until the first frame
    arrives the EE outputs are the target pose at rest and h = v_n = 0, for which every controller gives zero
    torque. `model` is the observer's own (the controller's) robot model. A Diagram: a Selector gathers the
    inputs, the Python block `filter` updates once per period, a Selector splits its state."""

    def __init__(self, model: RobotModel, settings: ob.Settings):
        super().__init__()
        n, r = model.n, model.r
        b = DiagramBuilder()
        leaf = b.AddNamedSystem("filter", _ObserverLeaf(model, settings))
        inputs = [("q", n), ("qdot", n), ("frame", FRAME_SIZE)]
        gather = b.AddNamedSystem("filter_inputs", concatenation(inputs))
        b.Connect(gather.get_output_port(0), leaf.get_input_port(0))
        for i, (port, _) in enumerate(inputs):
            b.ExportInput(gather.get_input_port(i), port)
        outputs = observer_outputs(n, r)
        parts = b.AddNamedSystem("filter_outputs", split("y", outputs))
        b.Connect(leaf.get_output_port(0), parts.get_input_port(0))
        for i, (port, _) in enumerate(outputs):
            b.ExportOutput(parts.get_output_port(i), port)
        b.ExportOutput(leaf.get_output_port(0), "all")
        b.BuildInto(self)
