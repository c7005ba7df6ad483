"""The synchronization window (ffdrake.synchronization) of a scenario and of a simulated run with a tumbling
target: the scenario's target body and its pre-flight start, the window against the tumble rate, the initial
momentum that makes it longest, and a run's numbers (its errors relative to G, the window simulated and predicted
from its converged state). Frames and orders as in ffdrake.synchronization (the paper's v = [v_b; w_b; qdot], body
twists linear first; h_W about Wo in W; the target's state Drake's)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from ffdrake import dynamics as dy
from ffdrake.analysis import CONVERGED_ERROR_M
from ffdrake.metrics import first_index_below, momentum_drift_rel
from ffdrake.models import target_path
from ffdrake.plant import paper_state_from_vector
from ffdrake.scenario import initial_state, initial_target_state, target_pose, with_changes
from ffdrake.simulation import stop_kind
from ffdrake.synchronization import DEFAULT_HORIZON_S, WindowStart, predict_from, robot_momentum_W
from ffdrake.target import TargetBody, grasp_motion, target_body

POSITION_BOUND_M = 0.1e-3  # m: the bound on E's position error relative to G once converged
ANGLE_BOUND_DEG = 0.01  # deg: and on its attitude error


# ---------------------------------------------------------------------------------------------------------------
# A scenario's window: from its start (pre-flight), from a run's converged state, against the tumble rate, and the
# initial momentum that makes it longest.


def scenario_target(s) -> TargetBody:
    """The TargetBody of a scenario's target (s.target.model, its grasp frame)."""
    return target_body(target_path(s.target.model), s.target.grasp_frame)


def scenario_window_start(s, model: dy.RobotModel, body: TargetBody) -> WindowStart:
    """Pre-flight: the scenario's initial state, E held at its initial offset from G (it has not reached G yet:
    the approach of the first seconds is left out, as in analysis.predict_drift's pre-flight)."""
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
    x = paper_state_from_vector(traces.robot_state[k], model.n)
    xt = traces.target_state[k]
    R_WG, p_WG, _, _ = grasp_motion(body, xt)
    R_BE, p_BE = model.ee_pose_in_base(x.q)
    R_WE, p_WE = x.R_WB @ R_BE, x.p_WB + x.R_WB @ p_BE
    return WindowStart(t0=float(traces.t[k]), q=x.q, x_target=xt, R_GE=R_WG.T @ R_WE, p_GE=R_WG.T @ (p_WE - p_WG),
                       h_W=robot_momentum_W(model, x.R_WB, x.p_WB, x.q, x.v))


def window_against_rate(s, model: dy.RobotModel, rates, *, horizon_s: float = DEFAULT_HORIZON_S) -> list[dict]:
    """The pre-flight window [s] for each tumble rate [deg/s] (the scenario's axis, momentum and start)."""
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
    t = np.asarray(traces.t, float)
    e, ang = relative_errors(traces)
    out = {"position_bound_mm": POSITION_BOUND_M * 1e3, "angle_bound_deg": ANGLE_BOUND_DEG}
    for key, x, bound, scale in (("position", e, POSITION_BOUND_M, 1e3), ("angle", ang, ANGLE_BOUND_DEG, 1.0)):
        k = first_index_below(x, bound)
        out[f"t_{key}_below_s"] = None if k is None else float(t[k])
        unit = "mm" if key == "position" else "deg"
        out[f"max_{key}_after_{unit}"] = None if k is None else float(x[k:].max() * scale)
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
