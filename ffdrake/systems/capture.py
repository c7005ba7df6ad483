"""The switch at the grasp: what the gripper's closing changes in a scenario's Diagram. Before it the tracking law
drives the arm and the momentum manager holds the servicer's momentum at its command; from the first tick after
it the post-capture law drives the arm and the manager brings the joined momentum to zero. Drake's PortSwitch
passes one of two inputs; `GraspSelector` tells it which, from the gripper's status; `LatchAtGrasp` holds a signal
as it was at the grasp (the joints the post-capture law holds). `BaseWrench` adds the grasp's pull to the thrust for
the servicer's navigation; `JoinedMomentumEstimate` is the joined momentum the manager reads after the grasp.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, DiagramBuilder, InputPortIndex, LeafSystem, OutputPort
from pydrake.systems.primitives import PortSwitch

from ffdrake import layouts
from ffdrake.dynamics import RobotModel, world_to_frame
from ffdrake.fast import FastModel
from ffdrake.fast import joined as fj
from ffdrake.target import TargetBody

BEFORE, AFTER = "before_grasp", "after_grasp"


class GraspSelector(LeafSystem):
    """Input `status` (the gripper's status vector, whose entry `closed_index` is 1 once it has closed); abstract
    output `selector`: the PortSwitch input index of `after` once closed, of `before` until then."""

    def __init__(self, status_size: int, closed_index: int, before: InputPortIndex, after: InputPortIndex):
        super().__init__()
        self._k, self._before, self._after = int(closed_index), before, after
        self._status = self.DeclareVectorInputPort("status", status_size)
        self.DeclareAbstractOutputPort("selector", lambda: AbstractValue.Make(InputPortIndex(0)), self._calc,
                                       prerequisites_of_calc={self._status.ticket()})

    def _calc(self, context, output):
        closed = self._status.Eval(context)[self._k] > 0.5
        output.set_value(self._after if closed else self._before)


def add_grasp_switch(builder: DiagramBuilder, name: str, status: OutputPort, closed_index: int,
                     before: OutputPort, after: OutputPort) -> OutputPort:
    """A PortSwitch `name` passing `before` until the gripper's `status` says closed, `after` from then on (both
    vector ports of one size); its output port."""
    switch = builder.AddNamedSystem(name, PortSwitch(before.size()))
    first, second = switch.DeclareInputPort(BEFORE), switch.DeclareInputPort(AFTER)
    selector = builder.AddNamedSystem(f"{name}_selector", GraspSelector(status.size(), closed_index,
                                                                        first.get_index(), second.get_index()))
    builder.Connect(status, selector.GetInputPort("status"))
    builder.Connect(selector.GetOutputPort("selector"), switch.get_port_selector_input_port())
    builder.Connect(before, first)
    builder.Connect(after, second)
    return switch.get_output_port()


class LatchAtGrasp(LeafSystem):
    """Input `value` (size) latched at the first update at or after the gripper's closing (`status` entry
    `closed_index`), sampled at `rate_hz`; output `value`: the latched value, and the input itself until it is
    latched (so that a law reading it at the closing instant, before the latch's update, sees the present value).
    State: [latched (1); value (size)]."""

    def __init__(self, size: int, status_size: int, closed_index: int, rate_hz: float):
        super().__init__()
        self._k = int(closed_index)
        self._value = self.DeclareVectorInputPort("value", size)
        self._status = self.DeclareVectorInputPort("status", status_size)
        self._state = self.DeclareDiscreteState(BasicVector(np.zeros(1 + size)))
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / rate_hz, 0.0, self._update)
        self.DeclareVectorOutputPort("value", size, self._calc,
                                     prerequisites_of_calc={self.xd_ticket(), self._value.ticket()})

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value()
        if x[0] or not self._status.Eval(context)[self._k] > 0.5:
            return
        out = discrete_state.get_mutable_vector(self._state).get_mutable_value()
        out[0] = 1.0
        out[1:] = self._value.Eval(context)

    def _calc(self, context, output):
        x = context.get_discrete_state(self._state).get_value()
        output.get_mutable_value()[:] = x[1:] if x[0] else self._value.Eval(context)


class BaseWrench(LeafSystem):
    """The external wrench on the servicer moved to its base, what its navigation integrates: the thrusters' F_b
    plus the grasp's wrench on E as the wrist sensor reads it, moved from Eo in E to Bo in B with the EE pose in B at
    q (X_BE: [R_BE f; R_BE t + p_BE x R_BE f]; X_BE from ffdrake.fast's kinematics, in one call of fast.joined).
    Inputs `q` (n) [rad], `thrust` (6, F_b in B at Bo), `ee_wrench` (6, [force; torque about Eo] in E); output
    `wrench` (6, [force; torque about Bo] in B) [N; N m]. Before the grasp the wrist reads zero and this is F_b;
    after it, the target's pull on the servicer enters the dead reckoning of its linear momentum as the thrust
    does. `model`: the controller's."""

    def __init__(self, model: RobotModel):
        super().__init__()
        self._fast = FastModel(model)
        self._q = self.DeclareVectorInputPort("q", model.n)
        self._thrust = self.DeclareVectorInputPort("thrust", 6)
        self._ee = self.DeclareVectorInputPort("ee_wrench", 6)
        self.DeclareVectorOutputPort("wrench", 6, self._calc, prerequisites_of_calc={self.all_input_ports_ticket()})

    def _calc(self, context, output):
        F_E = self._ee.Eval(context)
        if not F_E.any():  # no grasp load (before the grasp): the thrust alone, q not read
            output.SetFromVector(self._thrust.Eval(context))
            return
        fj.base_wrench(*self._fast.kernel_args, self._q.Eval(context), self._thrust.Eval(context), F_E,
                       output.get_mutable_value())


class JoinedMomentumEstimate(LeafSystem):
    """The momentum of servicer and target together about To in T, what the momentum manager drives to zero after the
    grasp: until the grasp the sum of the servicer's estimate and the target's momentum from G's estimated motion
    (target.grasp_momentum_W, the nominal target); from the first tick after the gripper's closing the thrust's
    change, exact (momentum_management.wrench_to_target: the grasp's forces are internal), with the angular momentum
    about the joined CoM C pulled towards the rigid model's (J2) on the measured motion (JoinedMomentum):

        h_J += dt G(X_TB) F_b,    L_J += (dt / tau) ((L_J2 - L_J) - p_TC x (P_J2 - P_J))    per tick,

    h_J = [P_J; L_J], tau = correction_time_s. The angular momentum about C reads the gyro and the encoders alone (a
    velocity common to the whole system drops out), so L_J about C comes to what the joined system's turning
    says, whatever the error of the estimate at the grasp (the target's model and filter, the servicer's model);
    tau well above the grasp's oscillation (the payload turning on the spring-damper, which (J2) reads as a change
    of momentum) keeps that oscillation out of the manager's loop; tau = 0: dead reckoning alone. The linear
    momentum is dead-reckoned only: nothing the servicer carries measures it (the gauge of ffdrake.navigation; (J2)'s
    linear rows are the servicer's dead-reckoned momentum plus the payload's from it).

    Inputs: `status` (the gripper's), `h` (6, the servicer's about To in T), `grasp_pose` (12, X_WG), `grasp_twist`
    (6, V_G in G), `base_pose` (12, X_TB), `wrench` (6, F_b in B at Bo), `h_rigid` (6, h_J2 about To in T), `com`
    (3, p_TC in T). Output `h` (6) [kg m/s; kg m^2/s]. State: [latched (1); h_J (6)], updated at `rate_hz`."""

    def __init__(self, body: TargetBody, X_WT: RigidTransform, status_size: int, closed_index: int,
                 rate_hz: float, correction_time_s: float = 0.0):
        super().__init__()
        if not correction_time_s >= 0:
            raise ValueError(f"correction_time_s {correction_time_s}: give a time constant >= 0 [s] (0: none).")
        self._k, self._dt = int(closed_index), 1.0 / rate_hz
        self._gain = self._dt / correction_time_s if correction_time_s else 0.0
        self._to_T = world_to_frame(X_WT.rotation().matrix(), X_WT.translation())
        self._in = {name: self.DeclareVectorInputPort(name, size) for name, size in (
            ("status", status_size), ("h", 6), ("grasp_pose", layouts.POSE.size), ("grasp_twist", 6),
            ("base_pose", layouts.POSE.size), ("wrench", 6), ("h_rigid", 6), ("com", 3))}
        self._state = self.DeclareDiscreteState(BasicVector(np.zeros(7)))
        self.DeclarePeriodicDiscreteUpdateEvent(self._dt, 0.0, self._update)
        self.DeclareVectorOutputPort("h", 6, self._calc, prerequisites_of_calc={self.xd_ticket()})
        self._before = np.concatenate([fj.body_parameters(body.mass, body.R_BG, body.p_BG, body.com_B, body.I_B),
                                       self._to_T.ravel()])
        self._scratch, self._z1 = np.zeros(fj.SCRATCH), np.zeros(0)

    def _update(self, context, discrete_state):
        x = discrete_state.get_mutable_vector(self._state).get_mutable_value()
        read = self._in
        if x[0]:
            rigid = (read["h_rigid"].Eval(context), read["com"].Eval(context)) if self._gain else (self._z1,) * 2
            fj.estimate_after(x, read["base_pose"].Eval(context), read["wrench"].Eval(context), *rigid, self._gain,
                              self._dt, self._scratch)
            return
        fj.estimate_before(x, read["h"].Eval(context), read["grasp_pose"].Eval(context),
                           read["grasp_twist"].Eval(context), self._before, self._scratch)
        x[0] = float(read["status"].Eval(context)[self._k] > 0.5)

    def _calc(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._state).get_value()[1:])
