"""Detumbling after capture as Drake systems: the computed-torque joint hold (ffdrake.detumble.joint_hold_torque),
the joined momentum h_J that the momentum manager drives to zero, and the joint torque limits read from the model.

Conventions: the paper's (ffdrake.detumble): q, qdot (n); base_pose X_TB and grasp X_EG0 as pose ports
(layouts.POSE: [p; R column-major]); base_twist nu_b = [v_b; w_b] in B; wrench F_b = [force; torque about Bo] in
B; h_J = [linear; angular about To] in T.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from ffdrake import detumble as dt
from ffdrake import layouts
from ffdrake.dynamics import RobotModel
from ffdrake.fast import OK, FastModel
from ffdrake.fast import joined as fj
from ffdrake.plant import FreeFloatingPlant
from ffdrake.target import TargetBody


def detumble_inputs(n: int) -> layouts.Layout:
    """The inputs of DetumbleController, in order."""
    return layouts.Layout((("q", n), ("qdot", n), ("base_pose", layouts.POSE.size), ("base_twist", 6),
                           ("wrench", 6), ("ee_wrench", 6), ("q_hold", n)))


def joined_momentum_inputs(n: int) -> layouts.Layout:
    """The inputs of JoinedMomentum, in order."""
    return layouts.Layout((("q", n), ("qdot", n), ("base_pose", layouts.POSE.size), ("base_twist", 6),
                           ("grasp", layouts.POSE.size)))


def joint_torque_limits(ffp: FreeFloatingPlant) -> np.ndarray:
    """tau_max (n) [N m]: each joint's effort limit (the SDF's <effort>, Drake's JointActuator.effort_limit; inf for
    an actuator without one), in the order of q."""
    plant = ffp.plant
    limits = np.full(ffp.n, np.inf)
    for k in (k for i in ffp.instances for k in plant.GetJointActuatorIndices(i)):
        actuator = plant.get_joint_actuator(k)
        limits[actuator.joint().position_start() - 7] = actuator.effort_limit()
    return limits


class _OnState(LeafSystem):
    """The inputs of `inputs` and the servicer's FastModel, shared by the detumble systems; their work in one call
    of ffdrake.fast.joined.evaluate."""

    def __init__(self, model: RobotModel, inputs: layouts.Layout):
        super().__init__()
        self._fast = FastModel(model)
        self._in = {name: self.DeclareVectorInputPort(name, size) for name, _, size in inputs}
        self._ports = tuple(self._in[name] for name in ("q", "qdot", "base_pose", "base_twist"))

    def _evaluate(self, context, mode: int, w1, w2, w3, prm, y) -> None:
        """fast.joined.evaluate on the state ports' values; raises SingularConfigurationError on its status."""
        q_in, qdot_in, pose_in, twist_in = self._ports
        q = q_in.Eval(context)
        st = fj.evaluate(mode, *self._fast.kernel_args, q, qdot_in.Eval(context), pose_in.Eval(context),
                         twist_in.Eval(context), w1, w2, w3, prm, y)
        if st != OK:
            raise self._fast.error(st, 0.0, q)


class DetumbleController(_OnState):
    """The computed-torque joint hold with thruster momentum dumping (ffdrake.detumble): the joints follow qdd_des =
    -K_p (q - q_hold) - K_d qdot while the thrusters give the base wrench F_b, the torques solved from the
    servicer's dynamics with the payload's reaction read by the wrist force-torque sensor (J3), H, S and J from
    ffdrake.fast's kernels (fast.joined, one call), and clipped to +-tau_max.

    Inputs (detumble_inputs): `q` (n) [rad], `qdot` (n) [rad/s], `base_pose` (12, X_TB), `base_twist` (6, nu_b in
    B), `wrench` (6, F_b in B at Bo), `ee_wrench` (6, the wrench on E, [force; torque about Eo] in E) and `q_hold`
    (n) [rad]. Outputs: `tau` (n) [N m] and `saturated` (1): 1 when any joint's torque was clipped at this
    evaluation, else 0. Raises SingularConfigurationError if the base block H_b of H is singular (it never is for
    positive masses)."""

    def __init__(self, model: RobotModel, tau_max: np.ndarray, gains: dt.HoldGains = dt.HoldGains()):
        super().__init__(model, detumble_inputs(model.n))
        n = model.n
        self._tau_max = np.asarray(tau_max, dtype=float)
        if self._tau_max.shape != (n,) or not np.all(self._tau_max > 0):
            raise ValueError(f"tau_max {self._tau_max.tolist()}: give {n} positive joint torque limits [N m].")
        self._prm = np.concatenate([[gains.k_p, gains.k_d], self._tau_max])
        self._n = n
        law = AbstractValue.Make(np.zeros(n + 1))
        self._law = self.DeclareCacheEntry("law", ValueProducer(allocate=law.Clone, calc=self._calc_law),
                                           {self.all_input_ports_ticket()})
        self.DeclareVectorOutputPort("tau", n, self._calc_tau, prerequisites_of_calc={self._law.ticket()})
        self.DeclareVectorOutputPort("saturated", 1, self._calc_saturated,
                                     prerequisites_of_calc={self._law.ticket()})

    def _calc_law(self, context, value):
        self._evaluate(context, fj.MODE_HOLD, self._in["wrench"].Eval(context), self._in["ee_wrench"].Eval(context),
                       self._in["q_hold"].Eval(context), self._prm, value.get_mutable_value())

    def _calc_tau(self, context, output):
        output.SetFromVector(self._law.Eval(context)[:self._n])

    def _calc_saturated(self, context, output):
        output.SetAtIndex(0, self._law.Eval(context)[self._n])


class JoinedMomentum(_OnState):
    """h_J (J2) of ffdrake.detumble, the joined momentum [linear; angular about To] in T, and the joined CoM p_TC in
    T (detumble.joined_com), on the rigid model. Inputs (joined_momentum_inputs) `q`, `qdot`, `base_pose`,
    `base_twist` as DetumbleController's and `grasp` (12, X_EG0: the payload's pose; its inertia M_P recomputed
    only when it changes, fast.joined's memo); outputs `h` (6) [kg m/s; kg m^2/s] and `com` (3) [m], both from one
    cache entry. J and H's first six rows at q alone (as FastModel.joint_terms), in one call of fast.joined."""

    def __init__(self, model: RobotModel, body: TargetBody):
        super().__init__(model, joined_momentum_inputs(model.n))
        self._parameters = fj.body_parameters(body.mass, body.R_BG, body.p_BG, body.com_B, body.I_B)
        self._memo = fj.new_memo()
        self._z1 = np.zeros(0)
        joined = AbstractValue.Make(np.zeros(9))
        self._joined = self.DeclareCacheEntry("joined", ValueProducer(allocate=joined.Clone, calc=self._calc_joined),
                                              {self.all_input_ports_ticket()})
        self.DeclareVectorOutputPort("h", 6, self._calc_h, prerequisites_of_calc={self._joined.ticket()})
        self.DeclareVectorOutputPort("com", 3, self._calc_com, prerequisites_of_calc={self._joined.ticket()})

    def _calc_joined(self, context, value):
        self._evaluate(context, fj.MODE_MOMENTUM, self._in["grasp"].Eval(context), self._memo, self._z1,
                       self._parameters, value.get_mutable_value())

    def _calc_h(self, context, output):
        output.SetFromVector(self._joined.Eval(context)[:6])

    def _calc_com(self, context, output):
        output.SetFromVector(self._joined.Eval(context)[6:])
