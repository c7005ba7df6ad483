"""The truth monitor: what the analysis sees (true values from the plant state and the plant's own model)."""

from __future__ import annotations

import math

import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.framework import Diagram

from ffdrake import dynamics as dy
from ffdrake import layouts
from ffdrake.fast import FastModel
from ffdrake.plant import X_TB_from_world, paper_state_from_vector
from ffdrake.systems.common import PackedLeaf, build_packed
from ffdrake.systems.evaluators import CompiledTruth, Computed


class TruthMonitor(Diagram):
    """True signals of the plant for logging and stop checks (never fed back to a controller).

    Input `plant_state`; one output port per signal of layouts.truth (names, sizes and units there; `v_n_true` has
    r), and `all`, the signals concatenated (`layout()`; one logger records them all). `model` is the plant's
    (nominal) model; X_WT the target pose; `fast` as the other systems. A Diagram (see common.build_packed): the
    Python block `signals` computes all of them once per evaluation, a Selector splits them.
    """

    def __init__(self, model: dy.RobotModel, X_WT, *, fast: bool = True):
        super().__init__()
        self._model, self._X_WT = model, X_WT
        inputs, self._layout = layouts.plant_state(model.n), layouts.truth(model.r)
        self._evaluate = (CompiledTruth(FastModel(model), inputs, self._layout, X_WT) if fast else
                          Computed(lambda x: truth(self._model, self._X_WT, x), self._layout))
        leaf = PackedLeaf(inputs.size, self._layout.size, self._calc)
        build_packed(self, leaf, "signals", inputs.as_port("plant_state"), self._layout, packed_output="all")

    @staticmethod
    def signal_names() -> list[str]:
        return layouts.truth(0).names

    def layout(self) -> layouts.Layout:
        """The signals in the output `all` (layouts.truth)."""
        return self._layout

    def _calc(self, context, x, y):
        self._evaluate(x, y)


def truth(model: dy.RobotModel, X_WT, x: np.ndarray) -> dict[str, np.ndarray]:
    """The signals of TruthMonitor (layouts.truth) from Drake's plant state x (pure function, the reference of the
    compiled path: numpy and pydrake)."""
    s = paper_state_from_vector(x, model.n)
    R_WB, p_WB, q, v = s.R_WB, s.p_WB, s.q, s.v
    R_TB, p_TB = X_TB_from_world(X_WT, R_WB, p_WB)
    kin = model.kinematics(R_TB, p_TB, q, v)
    H, J, L = dy.mass_matrix(kin), dy.ee_jacobian(kin), dy.momentum_matrix_direct(kin)
    N = dy.nullspace_matrix(dy.nullspace_basis(dy.transformation(J, L), model.redundant), H) if model.r \
        else np.zeros((0, 6 + model.n))
    R_TE, p_TE = kin.R_RE, kin.p_RE
    aa = RotationMatrix(R_TE).ToAngleAxis()
    err_W = X_WT.rotation().matrix() @ p_TE
    R = RotationMatrix(R_WB)
    return {
        "ee_position_error": err_W,
        "ee_position_error_norm": np.array([math.sqrt(err_W @ err_W)]),  # as np.linalg.norm
        "ee_orientation_error": aa.axis() * aa.angle(),
        "base_position": p_WB,
        "base_quaternion": R.ToQuaternion().wxyz(),
        "base_rpy": RollPitchYaw(R).vector(),
        "h_true": L @ v,
        "v_n_true": N @ v,
        "sigma_min": np.array([dy.sigma_min(dy.generalized_jacobian(J, H))]),
        "nu_e_true": J @ v,
    }
