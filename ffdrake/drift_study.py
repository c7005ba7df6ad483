"""The drift (ffdrake.analysis) of a scenario and checked against its simulated run: where a scenario starts in
the target frame with its momentum for each momentum scale (`start_in_target`), when a run's EE has converged
(`converged_index`), and the predicted against the simulated time of leaving Q (`leave_Q_check`,
`leave_Q_summary`). Frames and units as in ffdrake.analysis (X_TB in the target frame T; h = [linear; angular about
To] in T; q [rad]); joints are counted from 1 in the dicts."""

from __future__ import annotations

import numpy as np

from ffdrake import dynamics as dy
from ffdrake.analysis import (CONVERGED_ERROR_M, DEFAULT_HORIZON_S, DriftPrediction, check_sigma_0, check_scales,
                              first_joint_limit, joint_rate_agreement, predict_drift, sigma_min_at, state_in_target)
from ffdrake.metrics import error_norm, first_index_below
from ffdrake.scenario import initial_state, target_pose, with_changes
from ffdrake.simulation import stop_kind


def start_in_target(scenario, model: dy.RobotModel, scales=(1.0,)):
    """The start of a scenario in the target frame and its momentum for each momentum scale:
    (q0, R_TB0, p_TB0, [(scale, h), ...]) with h about To in T from `ffdrake.scenario.initial_state` (the base
    twist, or base_momentum, times `momentum_scale` = scale) and T from `target_pose`. The EE starts at its initial
    pose; a drift predicted from here holds it there (not at the target, 4.6 cm and 5 deg away in the paper)."""
    scales = check_scales(scales)
    x0 = initial_state(scenario, model)
    X_WT = target_pose(scenario, model, x0)
    R_WT, p_WT = X_WT.rotation().matrix(), np.asarray(X_WT.translation())
    R_TB, p_TB = R_WT.T @ x0.R_WB, R_WT.T @ (x0.p_WB - p_WT)
    momenta = []
    for k in scales:
        xk = initial_state(with_changes(scenario, momentum_scale=float(k)), model)
        kin = model.kinematics(R_TB, p_TB, xk.q, xk.v)
        momenta.append((float(k), dy.momentum_matrix_direct(kin) @ xk.v))
    return x0.q, R_TB, p_TB, momenta


def converged_index(traces, threshold_m: float = CONVERGED_ERROR_M) -> int | None:
    """The first sample from which the EE position error stays below threshold_m until the end (None: never)."""
    return first_index_below(error_norm(traces), threshold_m)


def leave_Q_check(traces, model: dy.RobotModel, sigma_0: float, *, horizon_s: float = DEFAULT_HORIZON_S,
                  threshold_m: float = CONVERGED_ERROR_M) -> tuple[dict, DriftPrediction | None]:
    """`leave_Q_summary`'s dict and the prediction behind it (None when there is none; its times are from the
    convergence time, the dict's from the start of the run)."""
    sigma_0 = check_sigma_0(sigma_0)
    t_sim = float(traces.t_stop) if stop_kind(str(traces.stop_reason)) == "left Q" else None
    out = {"t_leave_Q_predicted": None, "t_leave_Q_simulated": t_sim, "t_converged": None,
           "t_joint_limit_predicted": None, "joint_at_limit": None, "rel_error": None, "rel_error_of_drift": None,
           "joint_rate_rel_error_max": None, "horizon_s": float(horizon_s), "stop_reason": str(traces.stop_reason)}
    out["t_joint_limit_simulated"], out["joint_at_limit_simulated"] = first_joint_limit(traces, model)
    k = converged_index(traces, threshold_m)
    if k is None:
        out["note"] = f"the EE never stayed below {threshold_m * 1e3:g} mm of position error; no prediction."
        return out, None
    t_c = float(traces.t[k])
    q, R_TB, p_TB, _ = state_in_target(traces.state[k], traces.X_WT, model.n)
    h = np.asarray(traces["h_true"])[k]
    out["t_converged"] = t_c
    if not sigma_min_at(model, q) > sigma_0:
        out["note"] = "the run was already outside Q when the EE converged."
        return out, None
    pr = predict_drift(model, q, R_TB, p_TB, h, sigma_0, horizon_s=horizon_s)
    if pr.t_leave_Q is not None:
        out["t_leave_Q_predicted"] = t_c + pr.t_leave_Q
    if pr.t_joint_limit is not None:
        out["t_joint_limit_predicted"] = t_c + pr.t_joint_limit
        out["joint_at_limit"] = pr.joint_at_limit + 1
    if out["t_leave_Q_predicted"] is not None and t_sim is not None:
        d = out["t_leave_Q_predicted"] - t_sim
        out["rel_error"] = d / t_sim
        out["rel_error_of_drift"] = d / (t_sim - t_c) if t_sim > t_c else None
    out["joint_rate_rel_error_max"] = joint_rate_agreement(traces, model, k)["max_rel_error"]
    return out, pr


def leave_Q_summary(traces, model: dy.RobotModel, sigma_0: float, *, horizon_s: float = DEFAULT_HORIZON_S,
                    threshold_m: float = CONVERGED_ERROR_M) -> dict:
    """The predicted and the simulated time of leaving Q for a simulated run (`ffdrake.traces.Traces`).

    The prediction starts from the simulated state at convergence (the first sample from which the EE position
    error stays below threshold_m = 0.05 mm) with the run's true momentum there (traces["h_true"]) and holds the
    EE at its pose there. Times are from the start of the run [s]; None: the EE never converged or the prediction
    does not leave Q within the horizon (predicted), or the run did not stop by leaving Q (simulated).

    Keys: t_leave_Q_predicted, t_leave_Q_simulated, t_converged, t_joint_limit_predicted, joint_at_limit
    (1-based), t_joint_limit_simulated and joint_at_limit_simulated (`first_joint_limit`), rel_error
    ((predicted - simulated) / simulated), rel_error_of_drift (the same over the drift's duration
    t_leave_Q_simulated - t_converged), joint_rate_rel_error_max (`joint_rate_agreement`), horizon_s,
    stop_reason (the run's), and "note" when there is no prediction."""
    return leave_Q_check(traces, model, sigma_0, horizon_s=horizon_s, threshold_m=threshold_m)[0]
