"""The momentum estimator of Section VI-B as a Drake system."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Diagram

from ffdrake import controllers as ctl
from ffdrake import layouts
from ffdrake.dynamics import RobotModel
from ffdrake.fast import MODE_ESTIMATE, FastModel
from ffdrake.systems.common import PackedLeaf, build_packed, measurements_from_vector
from ffdrake.systems.evaluators import Compiled, Computed, workspace_of


class MomentumEstimator(Diagram):
    """h (46) and v_n (47) from joint and end-effector measurements only, the base twist from (48):

        nu_b = J_b^{-1} (nu_e - J_m qdot),   h = L_b nu_b + L_m qdot,   v_n = N_b nu_b + N_m qdot.

    Inputs: `q` (n) [rad], `qdot` (n) [rad/s], `ee_pose` (12, EE pose in T), `ee_twist` (6, [v_e; w_e] in E).
    Outputs: `h` (6, [linear; angular about To] in T [kg m/s, kg m^2/s]), `v_n` (r) [rad/s], `nu_b` (6, the base
    body twist [v_b; w_b] in B). It never reads the base state. `model` is the estimator's own robot model;
    `fast` selects the compiled kernels of ffdrake.fast (else the reference ffdrake.controllers.estimate).
    `workspace`: the FastModel of `model` whose work buffers the kernel runs on (default: a new one); given the
    same one, a MomentumDecouplingController (or FeedbackLinearizationController) of the same model starts from
    the terms the estimator leaves in it at the same measurements (ffdrake.fast.memo). `self.workspace` is the
    one used (None without `fast`).

    A Diagram (see common.build_packed): a Selector gathers the inputs, the Python block `estimate` computes
    [h; v_n; nu_b] once per evaluation, a Selector splits it.
    """

    def __init__(self, model: RobotModel, *, fast: bool = True, workspace: FastModel | None = None):
        super().__init__()
        self._model = model
        inputs, outputs = layouts.measurements(model.n), layouts.estimator_outputs(model.r)
        self._inputs = inputs
        # the compiled kernel's arguments and buffers are allocated once (the model-data split), reused every tick
        self.workspace = workspace_of(model, workspace) if fast else None
        self._evaluate = (Compiled(MODE_ESTIMATE, self.workspace, inputs, outputs) if fast else
                          Computed(self._reference, outputs))
        build_packed(self, PackedLeaf(inputs.size, outputs.size, self._calc), "estimate", inputs, outputs)

    def _reference(self, u: np.ndarray) -> dict:
        h, v_n, nu_b = ctl.estimate(self._model, measurements_from_vector(u, self._inputs))
        return {"h": h, "v_n": v_n, "nu_b": nu_b}

    def _calc(self, context, u, y):
        self._evaluate(u, y)
