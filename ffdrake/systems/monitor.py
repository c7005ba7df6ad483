"""The truth monitor: what the analysis sees (true values from the plant state and the plant's own model)."""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.framework import Diagram

from ffdrake import dynamics as dy
from ffdrake.fast import MODE_TRUTH, FastModel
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
        n, r = model.n, model.r
        self._n = n
        self._sizes = [(name, r if size is None else size) for name, (size, _) in SIGNALS.items()]
        self._fast = FastModel(model) if fast else None
        self._kernel = kern.packed_arguments(MODE_TRUTH, self._fast.kernel_args, n, X_WT=X_WT) if fast else None
        leaf = PackedLeaf(2 * n + 13, sum(s for _, s in self._sizes), self._calc)
        build_packed(self, leaf, "signals", [("plant_state", 2 * n + 13)], self._sizes, packed_output="all")

    @staticmethod
    def signal_names() -> list[str]:
        return list(SIGNALS)

    def layout(self) -> list[tuple[str, int]]:
        """(name, size) of each signal in the output `all` (the signals concatenated in the order of SIGNALS)."""
        return list(self._sizes)

    def _calc(self, context, x, y):
        if self._kernel is not None:  # everything but the roll-pitch-yaw in one compiled call (systems._kernels)
            st, sig = kern.packed_into(*self._kernel, x, y)
            self._fast.check_status(st, sig, x[7:7 + self._n])
            y[14:17] = RollPitchYaw(Quaternion(y[10:14])).vector()
            return
        t = truth(self._model, self._X_WT, x)
        k = 0
        for name, size in self._sizes:
            y[k:k + size] = t[name]
            k += size


def truth(model: dy.RobotModel, X_WT, x: np.ndarray) -> dict[str, np.ndarray]:
    """The SIGNALS of TruthMonitor from Drake's plant state x (pure function, the reference of the compiled path:
    numpy and pydrake)."""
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
