"""The momentum decoupling controller and the generalized-Jacobian PD baseline as Drake systems."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Diagram

from ffdrake import controllers as ctl
from ffdrake import layouts
from ffdrake.dynamics import RobotModel
from ffdrake.fast import MODE_DECOUPLING, MODE_PD, FastModel
from ffdrake.systems.common import PackedLeaf, build_packed, measurements_from_vector
from ffdrake.systems.evaluators import Compiled, Computed, law_fields, workspace_of


class _MomentumLawController(Diagram):
    """Ports shared by the laws that use h and v_n (see the subclasses; layouts.law_inputs, law_outputs). A Diagram
    (see common.build_packed): a Selector gathers the inputs, the Python block `law` computes [tau; f_e; f_n;
    sigma_min] once per evaluation (its evaluator, chosen by `fast`), a Selector splits it. `workspace`: the
    FastModel of `model` the kernels run on (default: a new one), that of the MomentumEstimator of the same model
    for the law to start from the estimator's terms (ffdrake.fast.memo); `self.workspace` is the one used (None
    without `fast`)."""

    def __init__(self, model: RobotModel, gains: ctl.Gains, *, fast: bool = True, workspace: FastModel | None = None):
        super().__init__()
        gains.check(model.r)
        self._model, self._gains = model, gains
        n, r = model.n, model.r
        self._inputs, outputs = layouts.law_inputs(n, r), layouts.law_outputs(n, r)
        self._h, self._v_n = self._inputs.slice("h"), self._inputs.slice("v_n")
        self.workspace = workspace_of(model, workspace) if fast else None
        self._evaluate = self._compiled(self.workspace, outputs) if fast else Computed(self._reference, outputs)
        build_packed(self, PackedLeaf(self._inputs.size, outputs.size, self._calc), "law", self._inputs, outputs)

    def _compiled(self, fast: FastModel, outputs: layouts.Layout):
        raise NotImplementedError

    def _law(self, m: ctl.Measurements, h: np.ndarray, v_n: np.ndarray) -> ctl.DecouplingOutput:
        """The reference law."""
        raise NotImplementedError

    def _reference(self, u: np.ndarray) -> dict:
        return law_fields(self._law(measurements_from_vector(u, self._inputs), u[self._h], u[self._v_n]))

    def _calc(self, context, u, y):
        self._evaluate(u, y)


class MomentumDecouplingController(_MomentumLawController):
    """The momentum decoupling control: (26), (29), (30) for a redundant arm, (15)-(17) for 6 joints (r = 0):

        f_e = C_eh h + C_en v_n - J_x~nu^T K x~ - D nu_e,   f_n = C_nh h + C_ne nu_e - D_n v_n,
        tau = Jhat_m^T f_e + Nhat^T f_n.

    Inputs: `q`, `qdot`, `ee_pose`, `ee_twist` (as MomentumEstimator), `h` (6) and `v_n` (r) (from the estimator
    or the true values). Outputs: `tau` (n) [N m], `f_e` (6), `f_n` (r), `sigma_min` (1, of the controller's
    Jhat_m). `model` is the controller's own robot model (it may differ from the plant's); `fast` selects the
    compiled kernels of ffdrake.fast (else the reference functions of ffdrake.controllers).
    """

    def _compiled(self, fast, outputs):
        g = self._gains
        return Compiled(MODE_DECOUPLING, fast, self._inputs, outputs, K=g.K, D=g.D, Dn=g.D_n)

    def _law(self, m, h, v_n):
        return ctl.decoupling_torque(self._model, m, h, v_n, self._gains)


class FeedbackLinearizationController(_MomentumLawController):
    """Exact operational-space feedback linearization with momentum (the comparator of Sec. I, [11]); see
    `ffdrake.controllers.feedback_linearization_torque` for the equations, derived from (28) with h-dot = 0:

        f_e = M_e a_e + C_e nu_e + C_eh h + C_en v_n,  f_n = M_n a_n + C_ne nu_e + C_nh h + C_n v_n,
        tau = Jhat_m^T f_e + Nhat^T f_n,

    imposing Lambda_x x~'' + D_x x~' + K x~ = 0 and M_n0 v_n' + D_n v_n = 0 (`target`, fixed at the initial state).
    Ports as MomentumDecouplingController; `fast`: the transformed dynamics by the compiled kernels
    (FastModel.measured_terms) under the same numpy law (controllers.feedback_linearization_from_terms).
    """

    def __init__(self, model: RobotModel, gains: ctl.Gains, target: ctl.LinearTarget, *, fast: bool = True,
                 workspace: FastModel | None = None):
        self._target = target
        super().__init__(model, gains, fast=fast, workspace=workspace)

    def _compiled(self, fast, outputs):
        def law(u):
            m = measurements_from_vector(u, self._inputs)
            t = fast.measured_terms(m)
            return law_fields(ctl.feedback_linearization_from_terms(
                t["M_N"], t["C_N"], t["Jhat_m"], t["N"][:, 6:], m, u[self._h], u[self._v_n], self._gains,
                self._target))
        return Computed(law, outputs)

    def _law(self, m, h, v_n):
        return ctl.feedback_linearization_torque(self._model, m, h, v_n, self._gains, self._target)


class GeneralizedJacobianPD(Diagram):
    """The baseline (49): tau = Jhat_m^T (-J_x~nu^T K x~ - D nu_e), the transposed generalized Jacobian PD [6].

    Inputs: `q`, `qdot`, `ee_pose`, `ee_twist`. Output: `tau` (n) [N m]. `fast` as MomentumEstimator. A Diagram: a
    Selector gathers the inputs of the Python block `law`.
    """

    def __init__(self, model: RobotModel, gains: ctl.Gains, *, fast: bool = True):
        super().__init__()
        gains.check(model.r)
        self._model, self._gains = model, gains
        inputs, outputs = layouts.measurements(model.n), layouts.pd_outputs(model.n)
        self._inputs = inputs
        self._evaluate = (Compiled(MODE_PD, FastModel(model), inputs, outputs, K=gains.K, D=gains.D) if fast else
                          Computed(self._reference, outputs))
        build_packed(self, PackedLeaf(inputs.size, outputs.size, self._calc), "law", inputs, outputs)

    def _reference(self, u: np.ndarray) -> dict:
        return {"tau": ctl.pd_torque(self._model, measurements_from_vector(u, self._inputs), self._gains)}

    def _calc(self, context, u, y):
        self._evaluate(u, y)
