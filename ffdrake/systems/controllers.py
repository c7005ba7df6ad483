"""The momentum decoupling controller and the generalized-Jacobian PD baseline as Drake systems."""

from __future__ import annotations

from pydrake.systems.framework import LeafSystem

from ffdrake import controllers as ctl
from ffdrake.dynamics import RobotModel
from ffdrake.systems.common import POSE_SIZE, value_producer
from ffdrake.systems.estimator import measurements


def _declare_measurement_inputs(system: LeafSystem, n: int) -> None:
    system.DeclareVectorInputPort("q", n)
    system.DeclareVectorInputPort("qdot", n)
    system.DeclareVectorInputPort("ee_pose", POSE_SIZE)
    system.DeclareVectorInputPort("ee_twist", 6)


class _MomentumLawController(LeafSystem):
    """Ports and cache shared by the laws that use h and v_n (see the subclasses)."""

    def __init__(self, model: RobotModel, gains: ctl.Gains):
        super().__init__()
        gains.check(model.r)
        self._model, self._gains = model, gains
        n, r = model.n, model.r
        _declare_measurement_inputs(self, n)
        self.DeclareVectorInputPort("h", 6)
        self.DeclareVectorInputPort("v_n", r)
        self._cache = self.DeclareCacheEntry("law", value_producer(self._calc_law), {self.all_input_ports_ticket()})
        prereq = {self._cache.ticket()}
        self.DeclareVectorOutputPort("tau", n, lambda c, o: o.SetFromVector(self._cache.Eval(c).tau),
                                     prerequisites_of_calc=prereq)
        self.DeclareVectorOutputPort("f_e", 6, lambda c, o: o.SetFromVector(self._cache.Eval(c).f_e),
                                     prerequisites_of_calc=prereq)
        self.DeclareVectorOutputPort("f_n", r, lambda c, o: o.SetFromVector(self._cache.Eval(c).f_n),
                                     prerequisites_of_calc=prereq)
        self.DeclareVectorOutputPort("sigma_min", 1, lambda c, o: o.SetAtIndex(0, self._cache.Eval(c).sigma_min),
                                     prerequisites_of_calc=prereq)

    def _law(self, m: ctl.Measurements, h, v_n) -> ctl.DecouplingOutput:
        raise NotImplementedError

    def _calc_law(self, context, value):
        m = measurements(self, context)
        value.set_value(self._law(m, self.GetInputPort("h").Eval(context), self.GetInputPort("v_n").Eval(context)))


class MomentumDecouplingController(_MomentumLawController):
    """The momentum decoupling control: (26), (29), (30) for a redundant arm, (15)-(17) for 6 joints (r = 0):

        f_e = C_eh h + C_en v_n - J_x~nu^T K x~ - D nu_e,   f_n = C_nh h + C_ne nu_e - D_n v_n,
        tau = Jhat_m^T f_e + Nhat^T f_n.

    Inputs: `q`, `qdot`, `ee_pose`, `ee_twist` (as MomentumEstimator), `h` (6) and `v_n` (r) (from the estimator
    or the true values). Outputs: `tau` (n) [N m], `f_e` (6), `f_n` (r), `sigma_min` (1, of the controller's
    Jhat_m). `model` is the controller's own robot model (it may differ from the plant's).
    """

    def _law(self, m, h, v_n):
        return ctl.decoupling_torque(self._model, m, h, v_n, self._gains)


class FeedbackLinearizationController(_MomentumLawController):
    """Exact operational-space feedback linearization with momentum (the comparator of Sec. I, [11]); see
    `ffdrake.controllers.feedback_linearization_torque` for the equations, derived from (28) with h-dot = 0:

        f_e = M_e a_e + C_e nu_e + C_eh h + C_en v_n,  f_n = M_n a_n + C_ne nu_e + C_nh h + C_n v_n,
        tau = Jhat_m^T f_e + Nhat^T f_n,

    imposing Lambda_x x~'' + D_x x~' + K x~ = 0 and M_n0 v_n' + D_n v_n = 0 (`target`, fixed at the initial state).
    Ports as MomentumDecouplingController.
    """

    def __init__(self, model: RobotModel, gains: ctl.Gains, target: ctl.LinearTarget):
        super().__init__(model, gains)
        self._target = target

    def _law(self, m, h, v_n):
        return ctl.feedback_linearization_torque(self._model, m, h, v_n, self._gains, self._target)


class GeneralizedJacobianPD(LeafSystem):
    """The baseline (49): tau = Jhat_m^T (-J_x~nu^T K x~ - D nu_e), the transposed generalized Jacobian PD [6].

    Inputs: `q`, `qdot`, `ee_pose`, `ee_twist`. Output: `tau` (n) [N m].
    """

    def __init__(self, model: RobotModel, gains: ctl.Gains):
        super().__init__()
        gains.check(model.r)
        self._model, self._gains = model, gains
        _declare_measurement_inputs(self, model.n)
        self.DeclareVectorOutputPort("tau", model.n, self.CalcTau)

    def CalcTau(self, context, output):
        output.SetFromVector(ctl.pd_torque(self._model, measurements(self, context), self._gains))

