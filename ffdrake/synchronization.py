"""The synchronization window with a tumbling target (issue 15): how long the servicer holds the grasp point G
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
    x0 = np.asarray(x_target0, dtype=float)
    R0 = rotation_from_quaternion(x0[0:4])
    c = body.com_B
    p_cm0 = x0[4:7] + R0 @ c
    v_cm = x0[10:13] + np.cross(x0[7:10], R0 @ c)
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
    y0 = np.concatenate([q0, R0.ravel(), R0.T @ x0[7:10]])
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
# A scenario's window: from its start (pre-flight), from a run's converged state, against the tumble rate, and the
# initial momentum that makes it longest.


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


def scenario_target(s) -> TargetBody:
    """The TargetBody of a scenario's target (s.target.model, its grasp frame)."""
    from ffdrake.models import target_path
    from ffdrake.target import target_body
    return target_body(target_path(s.target.model), s.target.grasp_frame)


def scenario_window_start(s, model: dy.RobotModel, body: TargetBody) -> WindowStart:
    """Pre-flight: the scenario's initial state, E held at its initial offset from G (it has not reached G yet:
    the approach of the first seconds is left out, as in analysis.predict_drift's pre-flight)."""
    from ffdrake.scenario import initial_state, initial_target_state, target_pose
    x0 = initial_state(s, model)
    X_WT = target_pose(s, model, x0)
    R_BE, p_BE = model.ee_pose_in_base(x0.q)
    R_WG, p_WG = X_WT.rotation().matrix(), X_WT.translation()
    R_WE, p_WE = x0.R_WB @ R_BE, x0.p_WB + x0.R_WB @ p_BE
    return WindowStart(t0=0.0, q=x0.q, x_target=initial_target_state(s, body, X_WT), R_GE=R_WG.T @ R_WE,
                       p_GE=R_WG.T @ (p_WE - p_WG), h_W=robot_momentum_W(model, x0.R_WB, x0.p_WB, x0.q, x0.v))


def traces_window_start(traces, model: dy.RobotModel, body: TargetBody, k: int) -> WindowStart:
    """From sample k of a run with a target: its q, target state, E's pose in G (converged: ~identity) and the
    robot's momentum there."""
    from ffdrake.plant import paper_state_from_vector
    from ffdrake.target import grasp_motion
    x = paper_state_from_vector(traces.robot_state[k], model.n)
    xt = traces.target_state[k]
    R_WG, p_WG, _, _ = grasp_motion(body, xt)
    R_BE, p_BE = model.ee_pose_in_base(x.q)
    R_WE, p_WE = x.R_WB @ R_BE, x.p_WB + x.R_WB @ p_BE
    return WindowStart(t0=float(traces.t[k]), q=x.q, x_target=xt, R_GE=R_WG.T @ R_WE, p_GE=R_WG.T @ (p_WE - p_WG),
                       h_W=robot_momentum_W(model, x.R_WB, x.p_WB, x.q, x.v))


def predict_from(start: WindowStart, model: dy.RobotModel, body: TargetBody, sigma_0: float, *,
                 horizon_s: float = DEFAULT_HORIZON_S) -> WindowPrediction:
    """predict_window from a WindowStart (its times from start.t0)."""
    return predict_window(model, body, start.q, start.x_target, start.R_GE, start.p_GE, start.h_W, sigma_0,
                          horizon_s=horizon_s)


def window_against_rate(s, model: dy.RobotModel, rates, *, horizon_s: float = DEFAULT_HORIZON_S) -> list[dict]:
    """The pre-flight window [s] for each tumble rate [deg/s] (the scenario's axis, momentum and start)."""
    from ffdrake.scenario import with_changes
    body = scenario_target(s)
    out = []
    for rate in rates:
        sr = with_changes(s, target={"rate_deg_s": float(rate)})
        p = predict_from(scenario_window_start(sr, model, body), model, body, s.sigma_0, horizon_s=horizon_s)
        out.append({"rate_deg_s": float(rate), "t_leave_Q_predicted": p.t_leave_Q, "window_s": p.window_s(),
                    "t_joint_limit_predicted": p.t_joint_limit,
                    "joint_at_limit": None if p.joint_at_limit is None else p.joint_at_limit + 1})
    return out


@dataclass
class MomentumSearch:
    """The initial base twist [v_b; w_b] (in B, qdot0 as the scenario's) with the longest predicted window.
    Args: nu_b; h_W: its momentum; window_s; v_max [m/s], w_max [rad/s]: the bounds |v_b| <= v_max,
    |w_b| <= w_max; horizon_s; evaluations: predictions made; compared: {name: window_s} for the paper's and
    zero momentum."""

    nu_b: np.ndarray
    h_W: np.ndarray
    window_s: float
    v_max: float
    w_max: float
    horizon_s: float
    evaluations: int
    compared: dict

    def summary(self) -> dict:
        return {"base_linear_velocity_mm_s": (1e3 * self.nu_b[:3]).tolist(),
                "base_angular_velocity_deg_s": np.rad2deg(self.nu_b[3:]).tolist(), "h_W": self.h_W.tolist(),
                "window_s": self.window_s, "bounds": {"v_max_mm_s": 1e3 * self.v_max,
                                                       "w_max_deg_s": float(np.rad2deg(self.w_max))},
                "horizon_s": self.horizon_s, "evaluations": self.evaluations, "compared_window_s": self.compared}


def _in_ball(x: np.ndarray, radius: float) -> np.ndarray:
    """A smooth map of R^3 onto the open ball of `radius` (x tanh|x| / |x|), for an unconstrained search."""
    r = float(np.linalg.norm(x))
    return x * (radius * np.tanh(r) / r) if r > 0 else x * radius


def _from_ball(y: np.ndarray, radius: float) -> np.ndarray:
    r = float(np.linalg.norm(y))
    return y * (np.arctanh(min(r / radius, 1 - 1e-9)) / r) if r > 0 else y


def best_initial_momentum(s, model: dy.RobotModel, *, horizon_s: float = 120.0, max_evaluations: int = 120,
                          v_max: float | None = None, w_max: float | None = None) -> MomentumSearch:
    """The initial base twist within the scenario's bounds (default: the magnitudes of its own base twist, |v_b| and
    |w_b|) that maximizes the pre-flight window (capped at horizon_s: the search stops at the first twist that
    reaches it), by scipy's Powell from the scenario's twist and from zero. The windows of the scenario's and of
    zero momentum are reported alongside."""
    from scipy.optimize import minimize

    from ffdrake.scenario import initial_state, with_changes
    body = scenario_target(s)
    nu0 = initial_state(s, model).nu_b
    v_max = float(np.linalg.norm(nu0[:3])) if v_max is None else v_max
    w_max = float(np.linalg.norm(nu0[3:])) if w_max is None else w_max
    seen: dict[tuple, float] = {}

    class Reached(Exception):
        """The window reached the horizon: nothing can be longer."""

    def window(nu_b: np.ndarray) -> float:
        key = tuple(np.round(nu_b, 12))
        if key not in seen:
            sv = with_changes(s, base_momentum=[], momentum_scale=1.0,
                              base_linear_velocity_mm_s=(1e3 * nu_b[:3]).tolist(),
                              base_angular_velocity_deg_s=np.rad2deg(nu_b[3:]).tolist())
            try:
                seen[key] = predict_from(scenario_window_start(sv, model, body), model, body, s.sigma_0,
                                         horizon_s=horizon_s).window_s()
            except ValueError:  # starts outside Q
                seen[key] = 0.0
        return seen[key]

    def twist(x: np.ndarray) -> np.ndarray:
        return np.concatenate([_in_ball(x[:3], v_max), _in_ball(x[3:], w_max)])

    compared = {"scenario": window(nu0), "zero": window(np.zeros(6))}
    best = max(((compared["scenario"], nu0), (compared["zero"], np.zeros(6))), key=lambda p: p[0])
    def objective(x: np.ndarray) -> float:
        w = window(twist(x))
        if w > best[0]:
            best[:] = [w, twist(x)]
        if w >= horizon_s:
            raise Reached
        return -w

    best = list(best)
    for start in (0.999 * nu0, np.zeros(6)):
        if best[0] >= horizon_s:
            break
        x0 = np.concatenate([_from_ball(start[:3], v_max), _from_ball(start[3:], w_max)])
        try:
            minimize(objective, x0, method="Powell",
                     options={"maxfev": max_evaluations // 2, "xtol": 1e-2, "ftol": 1e-3})
        except Reached:
            break
    nu_b = best[1]
    x0 = initial_state(s, model)
    h_W = robot_momentum_W(model, x0.R_WB, x0.p_WB, x0.q, np.concatenate([nu_b, x0.qdot]))
    return MomentumSearch(nu_b=nu_b, h_W=h_W, window_s=best[0], v_max=v_max, w_max=w_max, horizon_s=horizon_s,
                          evaluations=len(seen), compared=compared)


# ---------------------------------------------------------------------------------------------------------------
# A run with a tumbling target, summarised.

POSITION_BOUND_M = 0.1e-3  # m: the bound on E's position error relative to G once converged
ANGLE_BOUND_DEG = 0.01  # deg: and on its attitude error
CONVERGED_ERROR_M = 0.05e-3  # m: the prediction starts once the position error stays below this (as analysis)


def relative_errors(traces) -> tuple[np.ndarray, np.ndarray]:
    """E's position error [m] and attitude error [deg] relative to G per sample of a tumbling run."""
    e = np.asarray(traces["ee_position_error_norm"], float)[:, 0]
    return e, np.rad2deg(np.linalg.norm(np.asarray(traces["ee_orientation_error"], float), axis=1))


def tumbling_summary(traces, model: dy.RobotModel, body: TargetBody, sigma_0: float, *,
                     horizon_s: float = DEFAULT_HORIZON_S) -> dict:
    """The numbers of a run with a tumbling target: when E's errors relative to G fall below the bounds for good
    (t_position_below_s, t_angle_below_s) and their largest values from then on; each body's momentum drift about
    Wo (relative); the window simulated (the time the run left Q, None if it did not) and predicted (predict_window
    from the state where the position error stays below CONVERGED_ERROR_M, with the run's momentum there)."""
    from ffdrake.metrics import first_index_below, momentum_drift_rel
    from ffdrake.simulation import stop_kind
    t = np.asarray(traces.t, float)
    e, ang = relative_errors(traces)
    out = {"position_bound_mm": POSITION_BOUND_M * 1e3, "angle_bound_deg": ANGLE_BOUND_DEG}
    for key, x, bound, scale in (("position", e, POSITION_BOUND_M, 1e3), ("angle", ang, ANGLE_BOUND_DEG, 1.0)):
        k = first_index_below(x, bound)
        out[f"t_{key}_below_s"] = None if k is None else float(t[k])
        out[f"max_{key}_after_{'mm' if key == 'position' else 'deg'}"] = None if k is None else float(x[k:].max() * scale)
    out["final_position_error_mm"], out["final_angle_error_deg"] = float(e[-1] * 1e3), float(ang[-1])
    out["momentum_drift_rel_robot"] = momentum_drift_rel(traces, "robot_momentum_W")
    out["momentum_drift_rel_target"] = momentum_drift_rel(traces, "target_momentum_W")
    out["window_simulated_s"] = float(traces.t_stop) if stop_kind(str(traces.stop_reason)) == "left Q" else None
    k = first_index_below(e, CONVERGED_ERROR_M)
    out["t_converged_s"] = None if k is None else float(t[k])
    out["window_predicted_s"] = out["window_rel_error"] = None
    if k is not None:
        start = traces_window_start(traces, model, body, k)
        p = predict_from(start, model, body, sigma_0, horizon_s=horizon_s)
        out["window_predicted_s"] = None if p.t_leave_Q is None else start.t0 + p.t_leave_Q
        out["prediction"] = p.summary()
        if out["window_predicted_s"] is not None and out["window_simulated_s"] is not None:
            out["window_rel_error"] = abs(out["window_predicted_s"] - out["window_simulated_s"]) / \
                out["window_simulated_s"]
    return out
