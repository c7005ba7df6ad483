"""The momentum estimator of Section VI-B as a Drake system."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Diagram

from ffdrake import controllers as ctl
from ffdrake.dynamics import RobotModel
from ffdrake.fast import MODE_ESTIMATE, OK, FastModel
from ffdrake.systems import _kernels as kern
from ffdrake.systems.common import PackedLeaf, build_packed, measurement_input_sizes, measurements_from_vector


class MomentumEstimator(Diagram):
    """h (46) and v_n (47) from joint and end-effector measurements only, the base twist from (48):

        nu_b = J_b^{-1} (nu_e - J_m qdot),   h = L_b nu_b + L_m qdot,   v_n = N_b nu_b + N_m qdot.

    Inputs: `q` (n) [rad], `qdot` (n) [rad/s], `ee_pose` (12, EE pose in T), `ee_twist` (6, [v_e; w_e] in E).
    Outputs: `h` (6, [linear; angular about To] in T [kg m/s, kg m^2/s]), `v_n` (r) [rad/s], `nu_b` (6, the base
    body twist [v_b; w_b] in B). It never reads the base state. `model` is the estimator's own robot model;
    `fast` selects the compiled kernels of ffdrake.fast (else the reference ffdrake.controllers.estimate).

    A Diagram (see common.build_packed): a Selector gathers the inputs, the Python block `estimate` computes
    [h; v_n; nu_b] once per evaluation, a Selector splits it.
    """

    def __init__(self, model: RobotModel, *, fast: bool = True):
        super().__init__()
        self._model = model
        n, r = model.n, model.r
        self._n = n
        # the compiled kernel's arguments and buffers (the model-data split: allocated once, reused every tick)
        self._kernel = kern.packed_arguments(MODE_ESTIMATE, FastModel(model).kernel_args, n) if fast else None
        inputs = measurement_input_sizes(n)
        outputs = [("h", 6), ("v_n", r), ("nu_b", 6)]
        leaf = PackedLeaf(sum(s for _, s in inputs), 12 + r, self._calc)
        build_packed(self, leaf, "estimate", inputs, outputs)

    def _calc(self, context, u, y):
        if self._kernel is not None:
            if kern.packed_into(*self._kernel, u, y)[0] != OK:
                raise np.linalg.LinAlgError("Singular matrix")
            return
        h, v_n, nu_b = ctl.estimate(self._model, measurements_from_vector(u, self._n))
        r = self._model.r
        y[0:6], y[6:6 + r], y[6 + r:] = h, v_n, nu_b
