"""The truth monitor: what the analysis sees (true values from the plant state and the plant's own model)."""

from __future__ import annotations

import math

import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.framework import Diagram

from ffdrake import dynamics as dy
from ffdrake.fast import FastModel
from ffdrake.plant import X_TB_from_world, paper_state_from_vector
from ffdrake.systems import _kernels as kern
from ffdrake.systems.common import PackedLeaf, build_packed

# Output ports: name -> (size, description with units).
SIGNALS = {
    "ee_position_error": (3, "p_WE - p_WT in W [m]"),
    "ee_position_error_norm": (1, "|p_WE - p_WT| [m]"),
    "ee_orientation_error": (3, "rotation vector of R_TE [rad]"),
    "base_position": (3, "p_WB [m]"),
    "base_quaternion": (4, "quaternion of R_WB [w, x, y, z]"),
    "base_rpy": (3, "roll-pitch-yaw of R_WB [rad]"),
    "h_true": (6, "momentum about To in T [kg m/s; kg m^2/s]"),
    "v_n_true": (None, "null-space velocity N v [rad/s]"),
    "sigma_min": (1, "sigma_min(Jhat_m) of the plant's model"),
    "nu_e_true": (6, "EE body twist [v_e; w_e] in E [m/s; rad/s]"),
}


class TruthMonitor(Diagram):
    """True signals of the plant for logging and stop checks (never fed back to a controller).

    Input `plant_state`; one output port per entry of `SIGNALS` (names, sizes and units there; `v_n_true` has r),
    and `all`, the signals concatenated (`layout()`; one logger records them all). `model` is the plant's (nominal)
    model; X_WT the target pose; `fast` as the other systems. A Diagram (see common.build_packed): the Python block
    `signals` computes all of them once per evaluation (`truth`), a Selector splits them.
    """

    def __init__(self, model: dy.RobotModel, X_WT, *, fast: bool = True):
        super().__init__()
        self._model, self._X_WT = model, X_WT
        self._fast = FastModel(model) if fast else None
        n, r = model.n, model.r
        self._sizes = [(name, r if size is None else size) for name, (size, _) in SIGNALS.items()]
        self._work = _TruthWork(n, X_WT) if fast else None
        leaf = PackedLeaf(2 * n + 13, sum(s for _, s in self._sizes), self._calc)
        build_packed(self, leaf, "signals", [("plant_state", 2 * n + 13)], self._sizes, packed_output="all")

    @staticmethod
    def signal_names() -> list[str]:
        return list(SIGNALS)

    def layout(self) -> list[tuple[str, int]]:
        """(name, size) of each signal in the output `all` (the signals concatenated in the order of SIGNALS)."""
        return list(self._sizes)

    def _calc(self, context, x, y):
        t = truth(self._model, self._X_WT, x, self._fast, work=self._work)
        k = 0
        for name, size in self._sizes:
            y[k:k + size] = t[name]
            k += size


class _TruthWork:
    """Preallocated buffers and the target pose as arrays, for `truth` on the compiled path."""

    def __init__(self, n: int, X_WT):
        self.n = n
        self.R_WT = np.ascontiguousarray(X_WT.rotation().matrix())
        self.p_WT = np.ascontiguousarray(X_WT.translation())
        self.R_TB, self.p_TB = np.empty((3, 3)), np.empty(3)


def truth(model: dy.RobotModel, X_WT, x: np.ndarray, fast: FastModel | None = None, *,
          work: _TruthWork | None = None) -> dict[str, np.ndarray]:
    """The SIGNALS of TruthMonitor from Drake's plant state x (pure function; `fast` evaluates the same quantities
    with the compiled kernels, FastModel.truth, after reading the state with systems._kernels.state_in_target)."""
    if fast is None:
        s = paper_state_from_vector(x, model.n)
        R_WB, p_WB, q, v = s.R_WB, s.p_WB, s.q, s.v
        R_TB, p_TB = X_TB_from_world(X_WT, R_WB, p_WB)
        kin = model.kinematics(R_TB, p_TB, q, v)
        H, J, L = dy.mass_matrix(kin), dy.ee_jacobian(kin), dy.momentum_matrix_direct(kin)
        N = dy.nullspace_matrix(dy.nullspace_basis(dy.transformation(J, L), model.redundant), H) if model.r \
            else np.zeros((0, 6 + model.n))
        h, v_n, nu_e = L @ v, N @ v, J @ v
        R_TE, p_TE = kin.R_RE, kin.p_RE
        sig = dy.sigma_min(dy.generalized_jacobian(J, H))
        R_WT = X_WT.rotation().matrix()
    else:
        w = work or _TruthWork(model.n, X_WT)
        n = model.n
        R_WB, p_WB, q, v = np.empty((3, 3)), np.empty(3), np.empty(n), np.empty(6 + n)
        kern.state_in_target(x, n, w.R_WT, w.p_WT, R_WB, p_WB, w.R_TB, w.p_TB, q, v)
        # sigma_min by one-sided Jacobi (the stop monitor's method), equal to the SVD's to rounding
        h, v_n, nu_e, R_TE, p_TE, sig = fast.truth(w.R_TB, w.p_TB, q, v)
        R_WT = w.R_WT
    aa = RotationMatrix(R_TE).ToAngleAxis()
    err_W = R_WT @ p_TE
    R = RotationMatrix(R_WB)
    return {
        "ee_position_error": err_W,
        "ee_position_error_norm": np.array([math.sqrt(err_W @ err_W)]),  # as np.linalg.norm
        "ee_orientation_error": aa.axis() * aa.angle(),
        "base_position": p_WB,
        "base_quaternion": R.ToQuaternion().wxyz(),
        "base_rpy": RollPitchYaw(R).vector(),
        "h_true": h,
        "v_n_true": v_n,
        "sigma_min": np.array([sig]),
        "nu_e_true": nu_e,
    }
