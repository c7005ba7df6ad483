"""Momentum management: the base wrench that drives the momentum h of (5)/(7) to a commanded value with the base
thrusters, within their limits (pure numeric functions, numpy in, numpy out).

With a base wrench F_b = [force; torque about Bo] in B (the paper's f_b of (1)), the momentum about To in T changes
by the wrench moved to To (the joint torques are internal and cancel):

    dh/dt = G(X_TB) F_b,   G = [[R_TB, 0], [[p_TB]^ R_TB, R_TB]]   (dynamics.adjoint_inverse_transpose(R_TB, p_TB)),

the same map that takes h_b of (4) to h (G = A^-T J_b^-T of (5)). The law (`dumping_thrusts`):

    hdot_des = -K_h (h - h_cmd),   K_h = diag(k_t I, k_r I) [1/s],
    f = argmin_{0 <= f <= f_max} |G (B f - G^-1 hdot_des)|   (thrusters.allocate with the weight G),

so the thrusts give the momentum rate G B f nearest (in [N; N m]) to hdot_des. Why it converges under saturation:
the projection property of the allocation (thrusters.allocate) gives hdot_des . hdot >= |hdot|^2 for the achieved
hdot = G B f, so V = (1/2) (h - h_cmd)^T K_h (h - h_cmd) has dV/dt = -hdot_des . hdot <= -|hdot|^2 < 0 until h =
h_cmd (the layout spans R^6 positively, so hdot = 0 only when hdot_des = 0). Unsaturated, each component of
h - h_cmd decays as exp(-k t); saturated, at the thrusters' full rate. G changes with the base pose but V does not
depend on it. Frames: h, h_cmd about To in T [kg m/s; kg m^2/s]; F_b in B at Bo [N; N m].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ffdrake.dynamics import adjoint_inverse_transpose
from ffdrake.thrusters import ThrusterLayout, allocate


@dataclass(frozen=True)
class MomentumGains:
    """K_h = diag(k_linear I, k_angular I) [1/s] of the momentum-management law."""

    k_linear: float = 1.0
    k_angular: float = 1.0

    def matrix(self) -> np.ndarray:
        return np.diag([self.k_linear] * 3 + [self.k_angular] * 3)


def wrench_to_target(R_TB: np.ndarray, p_TB: np.ndarray) -> np.ndarray:
    """G (6x6): a base wrench [force; torque about Bo] in B -> the same wrench about To in T (= dh/dt)."""
    return adjoint_inverse_transpose(R_TB, p_TB)


def momentum_rate_command(h: np.ndarray, h_cmd: np.ndarray, gains: MomentumGains) -> np.ndarray:
    """hdot_des = -K_h (h - h_cmd) [N; N m], about To in T."""
    return -gains.matrix() @ (np.asarray(h, float) - np.asarray(h_cmd, float))


def dumping_thrusts(layout: ThrusterLayout, R_TB: np.ndarray, p_TB: np.ndarray, h: np.ndarray, h_cmd: np.ndarray,
                    gains: MomentumGains) -> tuple[np.ndarray, np.ndarray]:
    """The law of the module docstring at one instant: (thrusts f (m) [N], the base wrench F_b = B f they give, in B
    at Bo [N; N m]). X_TB = (R_TB, p_TB): the base pose in T (from q and the measured EE pose,
    controllers.base_pose_in_target); h: the (estimated) momentum about To in T."""
    G = wrench_to_target(R_TB, p_TB)
    B = layout.wrench_matrix()
    F_cmd = np.linalg.solve(G, momentum_rate_command(h, h_cmd, gains))
    f = allocate(B, F_cmd, layout.f_max, weight=G)
    return f, B @ f


def momentum_rate(layout: ThrusterLayout, gains: MomentumGains, h_cmd=(0.0,) * 6):
    """The law as a momentum rate, (h, R_TB, p_TB) -> dh/dt = G B f (continuous, unsampled): for
    analysis.predict_drift's momentum_rate."""
    h_cmd = np.asarray(h_cmd, dtype=float)

    def rate(h: np.ndarray, R_TB: np.ndarray, p_TB: np.ndarray) -> np.ndarray:
        _, F_b = dumping_thrusts(layout, R_TB, p_TB, h, h_cmd, gains)
        return wrench_to_target(R_TB, p_TB) @ F_b

    return rate
