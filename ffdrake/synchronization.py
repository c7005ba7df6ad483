"""The synchronization window with a tumbling target: how long the servicer holds the grasp point G
before its arm leaves the region Q (32). The moving-target extension of `analysis.predict_drift`.

Once the moving-reference law has converged (tracking.py: nu_r = 0, v_n = 0, x~ = 0), E rides on G at a fixed
offset X_GE and the robot's velocities are fixed by the target's motion and the conserved momentum: with the
inertial frame W, T = [J; L_W] of (8) and the EE twist nu_e = Ad_{X_EG} V_G,

    v = T^# [Ad_{X_EG} V_G; h_W]      (T^# the H-weighted pseudoinverse: N v = 0, Appendix A),

which for a still target is the drift (45a)-(45b). The base pose follows from q and G's pose (X_WB = X_WG X_GE
X_BE(q)^-1), so only q and the target's free motion are integrated (scipy's solve_ivp, DOP853, with an event on
sigma_min = sigma_0). Frames and orders: the paper's (v = [v_b; w_b; qdot], body twists linear first), h_W =
[linear; angular about Wo] in W; the target's state is Drake's (see ffdrake.target).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from ffdrake import dynamics as dy
from ffdrake.analysis import sigma_min_at
from ffdrake.conventions import rotation_from_quaternion, skew
from ffdrake.layouts import TARGET_STATE
from ffdrake.target import TargetBody, euler_acceleration, grasp_motion_at
from ffdrake.tracking import reference_twist

DEFAULT_HORIZON_S = 300.0  # s, as analysis.DEFAULT_HORIZON_S


@dataclass
class HeldMotion:
    """The robot's motion that holds E at X_GE on a moving G. Args: v = [nu_b; qdot] (paper order); R_WB, p_WB:
    the base pose; sigma_min: sigma_min(Jhat_m(q))."""

    v: np.ndarray
    R_WB: np.ndarray
    p_WB: np.ndarray
    sigma_min: float


def held_motion(model: dy.RobotModel, q: np.ndarray, R_WG: np.ndarray, p_WG: np.ndarray, V_G: np.ndarray,
                R_GE: np.ndarray, p_GE: np.ndarray, h_W: np.ndarray) -> HeldMotion:
    """v = T^# [Ad_{X_EG} V_G; h_W] at q with E at X_GE on G (pose X_WG, body twist V_G in G)."""
    R_WE, p_WE = R_WG @ R_GE, p_WG + R_WG @ p_GE
    R_BE, p_BE = model.ee_pose_in_base(q)
    R_WB = R_WE @ R_BE.T
    p_WB = p_WE - R_WB @ p_BE
    kin = model.kinematics(R_WB, p_WB, q, np.zeros(6 + model.n))
    H, J = dy.mass_matrix(kin), dy.ee_jacobian(kin)
    T = dy.transformation(J, dy.momentum_matrix(R_WE, p_WE, J, H))
    v = dy.weighted_pseudoinverse(T, H) @ np.concatenate([reference_twist(R_GE, p_GE, V_G), h_W])
    return HeldMotion(v=v, R_WB=R_WB, p_WB=p_WB, sigma_min=dy.sigma_min(dy.generalized_jacobian(J, H)))


@dataclass
class WindowPrediction:
    """The predicted window. Times from the prediction's start [s]. Args:
        t, q (points x n), sigma_min: the integrated path. t_leave_Q, q_leave_Q: where sigma_min reaches sigma_0
        (None: not within the horizon). t_joint_limit, joint_at_limit: the first joint limit reached before (None:
        none; 0-based joint; the prediction goes on through it, as the plant does). horizon_s, sigma_0. stop_reason: "left Q" or "horizon". evaluations: of the rates.
    """

    t: np.ndarray
    q: np.ndarray
    sigma_min: np.ndarray
    t_leave_Q: float | None
    q_leave_Q: np.ndarray | None
    t_joint_limit: float | None
    joint_at_limit: int | None
    horizon_s: float
    sigma_0: float
    stop_reason: str
    evaluations: int

    def window_s(self) -> float:
        """The window: the time to leave Q, or the horizon if the arm stays in Q."""
        return self.horizon_s if self.t_leave_Q is None else self.t_leave_Q

    def summary(self) -> dict:
        """The JSON-able numbers (None: not within the horizon; joint_at_limit counts joints from 1)."""
        return {"t_leave_Q": self.t_leave_Q, "stop_reason": self.stop_reason, "horizon_s": self.horizon_s,
                "sigma_0": self.sigma_0, "t_joint_limit": self.t_joint_limit,
                "joint_at_limit": None if self.joint_at_limit is None else self.joint_at_limit + 1,
                "q_leave_Q_deg": None if self.q_leave_Q is None else np.rad2deg(self.q_leave_Q).tolist(),
                "sigma_min_start": float(self.sigma_min[0]), "evaluations": self.evaluations}


def predict_window(model: dy.RobotModel, body: TargetBody, q0: np.ndarray, x_target0: np.ndarray,
                   R_GE: np.ndarray, p_GE: np.ndarray, h_W: np.ndarray, sigma_0: float, *,
                   horizon_s: float = DEFAULT_HORIZON_S, rtol: float = 1e-9, atol: float = 1e-11,
                   max_dq: float = 0.05) -> WindowPrediction:
    """Integrate the held motion from q0 with the target at its Drake state x_target0 (13), E at X_GE on G and the
    momentum h_W conserved, until sigma_min(Jhat_m) reaches sigma_0 or the horizon. Steps of at most `max_dq` rad
    of joint motion (at the start's rates), so that a dip of sigma_min is not stepped over.

    Raises ValueError for a start outside Q."""
    n = model.n
    q0 = np.asarray(q0, dtype=float)
    x0 = TARGET_STATE.unpack(np.asarray(x_target0, dtype=float))
    R0 = rotation_from_quaternion(x0["target_quaternion"])
    w0 = x0["target_angular_velocity"]
    c = body.com_B
    p_cm0 = x0["target_position"] + R0 @ c
    v_cm = x0["target_linear_velocity"] + np.cross(w0, R0 @ c)
    evals = 0

    def motion(t, y):
        nonlocal evals
        evals += 1
        R = y[n:n + 9].reshape(3, 3)
        w_B = y[n + 9:n + 12]
        w_W = R @ w_B
        Rc = R @ c
        R_WG, p_WG, V_G, _ = grasp_motion_at(body, R, p_cm0 + v_cm * t - Rc, w_W, v_cm - np.cross(w_W, Rc))
        return held_motion(model, y[:n], R_WG, p_WG, V_G, R_GE, p_GE, h_W), R, w_B

    def rates(t, y):
        m, R, w_B = motion(t, y)
        return np.concatenate([m.v[6:], (R @ skew(w_B)).ravel(), euler_acceleration(body.I_B, w_B)])

    def leave_Q(t, y):
        return sigma_min_at(model, y[:n]) - sigma_0

    leave_Q.terminal, leave_Q.direction = True, -1

    def limit_event(j: int, upper: bool):
        def event(t, y):
            return (model.q_upper[j] - y[j]) if upper else (y[j] - model.q_lower[j])
        event.terminal, event.direction = False, -1
        return event

    limits = [limit_event(j, upper) for j in range(n) for upper in (False, True)]
    y0 = np.concatenate([q0, R0.ravel(), R0.T @ w0])
    s0 = leave_Q(0.0, y0) + sigma_0
    if not s0 > sigma_0:
        raise ValueError(f"the prediction starts outside Q: sigma_min = {s0:.4g} <= sigma_0 = {sigma_0:g}.")
    qd_max = float(np.abs(rates(0.0, y0)[:n]).max())
    max_step = min(horizon_s, max_dq / qd_max) if qd_max > 0 else horizon_s
    sol = solve_ivp(rates, (0.0, horizon_s), y0, method="DOP853", events=[leave_Q] + limits, rtol=rtol, atol=atol,
                    max_step=max_step)
    if sol.status == -1:
        raise RuntimeError(f"predict_window: the integration failed ({sol.message}).")
    t_Q = float(sol.t_events[0][0]) if len(sol.t_events[0]) else None
    ts = sol.t
    qs = sol.y[:n].T
    sig = np.array([sigma_min_at(model, q) for q in qs])
    t_J = j_J = None
    for k, times in enumerate(sol.t_events[1:]):  # the first limit reached (the plant does not enforce limits)
        if len(times) and (t_J is None or times[0] < t_J):
            t_J, j_J = float(times[0]), k // 2
    return WindowPrediction(t=ts, q=qs, sigma_min=sig, t_leave_Q=t_Q,
                            q_leave_Q=None if t_Q is None else sol.y_events[0][0][:n].copy(),
                            t_joint_limit=t_J, joint_at_limit=j_J, horizon_s=horizon_s, sigma_0=sigma_0,
                            stop_reason="left Q" if t_Q is not None else "horizon", evaluations=evals)


def robot_momentum_W(model: dy.RobotModel, R_WB: np.ndarray, p_WB: np.ndarray, q: np.ndarray,
                     v: np.ndarray) -> np.ndarray:
    """h_W = [linear; angular about Wo] in W of the robot at (X_WB, q, v = [nu_b; qdot]) (7) with T := W."""
    return dy.momentum_matrix_direct(model.kinematics(R_WB, p_WB, q, v)) @ v


# ---------------------------------------------------------------------------------------------------------------
# Where a prediction starts (a scenario's start and a run's converged state: ffdrake.window_study).


@dataclass
class WindowStart:
    """Where a window prediction starts. Args: t0 [s]; q [rad]; x_target: the target's Drake state (13); R_GE,
    p_GE: E's (held) pose in G; h_W: the robot's momentum about Wo in W."""

    t0: float
    q: np.ndarray
    x_target: np.ndarray
    R_GE: np.ndarray
    p_GE: np.ndarray
    h_W: np.ndarray


def predict_from(start: WindowStart, model: dy.RobotModel, body: TargetBody, sigma_0: float, *,
                 horizon_s: float = DEFAULT_HORIZON_S) -> WindowPrediction:
    """predict_window from a WindowStart (its times from start.t0)."""
    return predict_window(model, body, start.q, start.x_target, start.R_GE, start.p_GE, start.h_W, sigma_0,
                          horizon_s=horizon_s)
