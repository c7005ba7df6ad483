"""The momentum decoupling controller and the generalized-Jacobian PD baseline as Drake systems."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Diagram

from ffdrake import controllers as ctl
from ffdrake.dynamics import RobotModel
from ffdrake.fast import MODE_DECOUPLING, MODE_PD, OK, FastModel
from ffdrake.systems import _kernels as kern
from ffdrake.systems.common import (POSE_SIZE, PackedLeaf, build_packed, measurement_input_sizes,
                                    measurements_from_vector)


class _MomentumLawController(Diagram):
    """Ports shared by the laws that use h and v_n (see the subclasses). A Diagram (see common.build_packed): a
    Selector gathers the inputs, the Python block `law` computes [tau; f_e; f_n; sigma_min] once per
    evaluation, a Selector splits it."""

    def __init__(self, model: RobotModel, gains: ctl.Gains, *, fast: bool = True):
        super().__init__()
        gains.check(model.r)
        self._model, self._gains = model, gains
        self._fast = FastModel(model) if fast else None
        n, r = model.n, model.r
        self._n, self._r = n, r
        inputs = measurement_input_sizes(n) + [("h", 6), ("v_n", r)]
        outputs = [("tau", n), ("f_e", 6), ("f_n", r), ("sigma_min", 1)]
        self._in = sum(s for _, s in inputs)
        self._kernel = kern.packed_arguments(MODE_DECOUPLING, self._fast.kernel_args, n, K=gains.K, D=gains.D,
                                             Dn=gains.D_n) if fast else None
        leaf = PackedLeaf(self._in, n + 7 + r, self._calc)
        build_packed(self, leaf, "law", inputs, outputs)

    def _law(self, m: ctl.Measurements, h, v_n) -> ctl.DecouplingOutput:
        raise NotImplementedError

    def _calc(self, context, u, y):
        n, r = self._n, self._r
        o = 2 * n + POSE_SIZE + 6
        out = self._law(measurements_from_vector(u, n), u[o:o + 6], u[o + 6:o + 6 + r])
        y[0:n], y[n:n + 6], y[n + 6:n + 6 + r], y[n + 6 + r] = out.tau, out.f_e, out.f_n, out.sigma_min


class MomentumDecouplingController(_MomentumLawController):
    """The momentum decoupling control: (26), (29), (30) for a redundant arm, (15)-(17) for 6 joints (r = 0):

        f_e = C_eh h + C_en v_n - J_x~nu^T K x~ - D nu_e,   f_n = C_nh h + C_ne nu_e - D_n v_n,
        tau = Jhat_m^T f_e + Nhat^T f_n.

    Inputs: `q`, `qdot`, `ee_pose`, `ee_twist` (as MomentumEstimator), `h` (6) and `v_n` (r) (from the estimator
    or the true values). Outputs: `tau` (n) [N m], `f_e` (6), `f_n` (r), `sigma_min` (1, of the controller's
    Jhat_m). `model` is the controller's own robot model (it may differ from the plant's); `fast` selects the
    compiled kernels of ffdrake.fast (else the reference functions of ffdrake.controllers).
    """

    def _calc(self, context, u, y):
        f = self._fast
        if f is None:
            return super()._calc(context, u, y)
        st, sig = kern.packed_into(*self._kernel, u, y)
        f.check_status(st, sig, u[:self._n])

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

    def __init__(self, model: RobotModel, gains: ctl.Gains, target: ctl.LinearTarget, *, fast: bool = True):
        super().__init__(model, gains, fast=fast)
        self._target = target

    def _law(self, m, h, v_n):
        if self._fast is None:
            return ctl.feedback_linearization_torque(self._model, m, h, v_n, self._gains, self._target)
        f = self._fast
        R_BE, p_BE = f.ee_pose_in_base(m.q)
        R_TB = m.R_TE @ R_BE.T
        _, _, nu_b = f.estimate(m)
        t = f.terms(R_TB, m.p_TE - R_TB @ p_BE, m.q, np.concatenate([nu_b, m.qdot]))
        return ctl.feedback_linearization_from_terms(t["M_N"], t["C_N"], t["Jhat_m"], t["N"][:, 6:], m, h, v_n,
                                                     self._gains, self._target)


class GeneralizedJacobianPD(Diagram):
    """The baseline (49): tau = Jhat_m^T (-J_x~nu^T K x~ - D nu_e), the transposed generalized Jacobian PD [6].

    Inputs: `q`, `qdot`, `ee_pose`, `ee_twist`. Output: `tau` (n) [N m]. `fast` as MomentumEstimator. A Diagram: a
    Selector gathers the inputs of the Python block `law`.
    """

    def __init__(self, model: RobotModel, gains: ctl.Gains, *, fast: bool = True):
        super().__init__()
        gains.check(model.r)
        self._model, self._gains = model, gains
        self._n = n = model.n
        self._kernel = kern.packed_arguments(MODE_PD, FastModel(model).kernel_args, n, K=gains.K,
                                             D=gains.D) if fast else None
        inputs = measurement_input_sizes(n)
        build_packed(self, PackedLeaf(sum(s for _, s in inputs), n, self._calc), "law", inputs, [("tau", n)])

    def _calc(self, context, u, y):
        if self._kernel is None:
            y[:] = ctl.pd_torque(self._model, measurements_from_vector(u, self._n), self._gains)
        elif kern.packed_into(*self._kernel, u, y)[0] != OK:
            raise np.linalg.LinAlgError("Singular matrix")
