"""The truth monitor: what the analysis sees (true values from the plant state and the plant's own model)."""

from __future__ import annotations

import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.framework import LeafSystem

from ffdrake import dynamics as dy
from ffdrake.fast import FastModel
from ffdrake.plant import X_TB_from_world, paper_state_from_vector
from ffdrake.systems.common import value_producer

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


class TruthMonitor(LeafSystem):
    """True signals of the plant for logging and stop checks (never fed back to a controller).

    Input `plant_state`; one output port per entry of `SIGNALS` (names, sizes and units there; `v_n_true` has r).
    `model` is the plant's (nominal) model; X_WT the target pose; `fast` as the other systems.
    """

    def __init__(self, model: dy.RobotModel, X_WT, *, fast: bool = True):
        super().__init__()
        self._model, self._X_WT = model, X_WT
        self._fast = FastModel(model) if fast else None
        n, r = model.n, model.r
        self.DeclareVectorInputPort("plant_state", 2 * n + 13)
        self._cache = self.DeclareCacheEntry("truth", value_producer(self._calc), {self.all_input_ports_ticket()})
        for name, (size, _) in SIGNALS.items():
            self.DeclareVectorOutputPort(
                name, r if size is None else size,
                lambda c, o, name=name: o.SetFromVector(self._cache.Eval(c)[name]),
                prerequisites_of_calc={self._cache.ticket()})

    @staticmethod
    def signal_names() -> list[str]:
        return list(SIGNALS)

    def _calc(self, context, value):
        value.set_value(truth(self._model, self._X_WT, self.get_input_port().Eval(context), self._fast))


def truth(model: dy.RobotModel, X_WT, x: np.ndarray, fast: FastModel | None = None) -> dict[str, np.ndarray]:
    """The SIGNALS of TruthMonitor from Drake's plant state x (pure function; `fast` evaluates the same terms
    with the compiled kernels)."""
    s = paper_state_from_vector(x, model.n)
    R_TB, p_TB = X_TB_from_world(X_WT, s.R_WB, s.p_WB)
    if fast is None:
        kin = model.kinematics(R_TB, p_TB, s.q, s.v)
        H, J, L = dy.mass_matrix(kin), dy.ee_jacobian(kin), dy.momentum_matrix_direct(kin)
        Jh = dy.generalized_jacobian(J, H)
        N = dy.nullspace_matrix(dy.nullspace_basis(dy.transformation(J, L), model.redundant), H) if model.r \
            else np.zeros((0, 6 + model.n))
        R_TE, p_TE = kin.R_RE, kin.p_RE
    else:
        t = fast.terms(R_TB, p_TB, s.q, s.v)
        J, L, Jh, N = t["J"], t["L"], t["Jhat_m"], t["N"]
        R_TE, p_TE, _ = fast.ee_state(R_TB, p_TB, s.q, s.v)
    R_WT = X_WT.rotation().matrix()
    aa = RotationMatrix(R_TE).ToAngleAxis()
    err_W = R_WT @ p_TE
    return {
        "ee_position_error": err_W,
        "ee_position_error_norm": np.array([np.linalg.norm(err_W)]),
        "ee_orientation_error": aa.axis() * aa.angle(),
        "base_position": s.p_WB,
        "base_quaternion": RotationMatrix(s.R_WB).ToQuaternion().wxyz(),
        "base_rpy": RollPitchYaw(RotationMatrix(s.R_WB)).vector(),
        "h_true": L @ s.v,
        "v_n_true": N @ s.v,
        "sigma_min": np.array([dy.sigma_min(Jh)]),
        "nu_e_true": J @ s.v,
    }
