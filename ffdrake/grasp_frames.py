"""Changes of frame between the fixed target frame T and a moving grasp frame G (pure numeric functions, numpy in,
numpy out).

With a tumbling target, T is the inertial frame that G occupies at t = 0 (X_WT). A camera on E sees E relative to
G (X_GE and nu_r, E's twist relative to G in E); the observer and the momentum manager work in the fixed T (X_TE,
nu_e E's inertial twist in E, h about To in T); the tracking laws read the relative quantities and h about G's
current origin in G. Paper order (linear first) and body frames for every twist; h = [p; L] like a wrench.
"""

from __future__ import annotations

import numpy as np

from ffdrake.dynamics import adjoint_inverse_transpose
from ffdrake.tracking import reference_twist


def grasp_in_target(R_WT: np.ndarray, p_WT: np.ndarray, R_WG: np.ndarray,
                    p_WG: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """X_TG = X_WT^-1 X_WG: (R_TG, p_TG)."""
    return R_WT.T @ R_WG, R_WT.T @ (p_WG - p_WT)


def grasp_from_ee(R_WT: np.ndarray, p_WT: np.ndarray, R_TE: np.ndarray, p_TE: np.ndarray, R_GE: np.ndarray,
                  p_GE: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """X_WG = X_WT X_TE X_GE^-1: G's pose in W from E's pose in T (the servicer's navigation) and E's pose in G (the
    camera): (R_WG, p_WG)."""
    R_WE, p_WE = R_WT @ R_TE, p_WT + R_WT @ p_TE
    R_WG = R_WE @ R_GE.T
    return R_WG, p_WE - R_WG @ p_GE


def ee_in_target(R_TG: np.ndarray, p_TG: np.ndarray, R_GE: np.ndarray, p_GE: np.ndarray, nu_r: np.ndarray,
                 V_G: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(R_TE, p_TE, nu_e): E's pose in T and its inertial body twist nu_e = nu_r + Ad_{X_EG} V_G (in E), from E's
    pose in G, its twist relative to G and G's body twist V_G (in G)."""
    return R_TG @ R_GE, p_TG + R_TG @ p_GE, nu_r + reference_twist(R_GE, p_GE, V_G)


def ee_in_grasp(R_TG: np.ndarray, p_TG: np.ndarray, R_TE: np.ndarray, p_TE: np.ndarray, nu_e: np.ndarray,
                V_G: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The inverse of ee_in_target: (R_GE, p_GE, nu_r)."""
    R_GE, p_GE = R_TG.T @ R_TE, R_TG.T @ (p_TE - p_TG)
    return R_GE, p_GE, nu_e - reference_twist(R_GE, p_GE, V_G)


def momentum_in_target(R_TG: np.ndarray, p_TG: np.ndarray, h_G: np.ndarray) -> np.ndarray:
    """h about To in T from h about Go in G: [R_TG p; R_TG L + p_TG x R_TG p] (a momentum moves like a wrench)."""
    return adjoint_inverse_transpose(R_TG, p_TG) @ h_G


def momentum_in_grasp(R_TG: np.ndarray, p_TG: np.ndarray, h_T: np.ndarray) -> np.ndarray:
    """The inverse of momentum_in_target: h about Go in G from h about To in T."""
    return adjoint_inverse_transpose(R_TG.T, -R_TG.T @ p_TG) @ h_T
