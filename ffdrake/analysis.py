"""The region Q (32) and the drift that momentum forces (Sections V-VI): pure numeric functions, numpy in, numpy out.

* `sigma_min_at`, `sigma_margin`, `joint_limit_distance`, `margins_along`: how far a configuration (or every
  sample of a trace) is from leaving Q = {q : sigma_min(Jhat_m(q)) > sigma_0} and from the model's joint limits.
* `steady_drift`: once the end effector and the null-space velocity have converged (nu_e = 0, v_n = 0), the base
  and the joints keep moving with v = T^# [0; h] (Appendix A), which is (45a)-(45b) (`steady_drift_formula`).
* `predict_drift`: that motion integrated in time (a kinematic model, no dynamic simulation): when the arm leaves
  Q and when a joint reaches a limit, with the configuration there.
* `sigma_min_slice`, `momentum_sweep`: the maps; `joint_rate_agreement`, `first_joint_limit`, `trace_margins`:
  a simulated run's samples against them (its Traces read, not imported). A scenario's start and the whole check
  against its run, which need a Scenario and a simulation, are in `ffdrake.drift_study`.

Frames and units as in `ffdrake.dynamics`: the base pose X_TB in the target frame T; the base body twist
nu_b = [v_b; w_b] in B [m/s, rad/s]; q [rad]; h = [linear; angular about To] in T [kg m/s; kg m^2/s]. Joint
indices are 0-based here (the command line counts joints from 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ffdrake import dynamics as dy
from ffdrake.conventions import rotation_from_quaternion
from ffdrake.layouts import plant_state

DEFAULT_HORIZON_S = 300.0  # s: a prediction that has not left Q by then reports None ("not within horizon")
CONVERGED_ERROR_M = 0.05e-3  # m: the EE has converged once its position error stays below this
MOMENTUM_KINDS = ("linear", "angular", "both")


# ---------------------------------------------------------------------------------------------------------------
# Input checks.


def _check_q(model: dy.RobotModel, q, what: str = "q") -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape != (model.n,):
        raise ValueError(f"{what} has shape {q.shape}; the model has {model.n} joints, so give {model.n} joint "
                         "angles [rad].")
    if not np.all(np.isfinite(q)):
        raise ValueError(f"{what} = {q.tolist()} holds a non-finite value.")
    return q


def check_sigma_0(sigma_0) -> float:
    """The bound sigma_0 of the region Q (32): a positive finite number (ValueError otherwise)."""
    s = float(sigma_0)
    if not (math.isfinite(s) and s > 0):
        raise ValueError(f"sigma_0 = {sigma_0}: the bound of the region Q (32) must be a positive number.")
    return s


def _check_h(h) -> np.ndarray:
    h = np.asarray(h, dtype=float)
    if h.shape != (6,) or not np.all(np.isfinite(h)):
        raise ValueError(f"h has shape {h.shape} (values {np.ravel(h).tolist()}); give the 6 finite components "
                         "[linear (kg m/s); angular about To (kg m^2/s)] in T.")
    return h


def _check_pose(R, p) -> tuple[np.ndarray, np.ndarray]:
    R = np.asarray(R, dtype=float)
    p = np.asarray(p, dtype=float)
    if R.shape != (3, 3) or p.shape != (3,):
        raise ValueError(f"base pose: R_TB has shape {R.shape} and p_TB {p.shape}; expected (3, 3) and (3,).")
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise ValueError("R_TB is not a rotation matrix (R^T R != I or det R < 0).")
    return R, p


def check_horizon(horizon_s) -> float:
    """A prediction horizon [s]: positive and finite (ValueError otherwise)."""
    t = float(horizon_s)
    if not (math.isfinite(t) and t > 0):
        raise ValueError(f"horizon_s = {horizon_s}: give a positive, finite prediction horizon [s].")
    return t


# ---------------------------------------------------------------------------------------------------------------
# 1. The region Q and the joint limits.


def _H_J(model: dy.RobotModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """H (paper coordinates) and J (EE body twist): both depend on q only, so any base pose will do."""
    kin = model.kinematics(np.eye(3), np.zeros(3), q, np.zeros(6 + model.n))
    return dy.mass_matrix(kin), dy.ee_jacobian(kin)


def sigma_min_at(model: dy.RobotModel, q) -> float:
    """sigma_min(Jhat_m(q)), the measure of the region Q (32) (it depends on q only)."""
    q = _check_q(model, q)
    H, J = _H_J(model, q)
    return dy.sigma_min(dy.generalized_jacobian(J, H))


def sigma_margin(model: dy.RobotModel, q, sigma_0: float) -> float:
    """sigma_min(Jhat_m(q)) - sigma_0: positive inside Q, negative outside."""
    sigma_0 = check_sigma_0(sigma_0)
    return sigma_min_at(model, q) - sigma_0


def in_Q(model: dy.RobotModel, q, sigma_0: float) -> bool:
    """q in Q = {q : sigma_min(Jhat_m(q)) > sigma_0} (32)."""
    return sigma_margin(model, q, sigma_0) > 0.0


def joint_limit_distance(model: dy.RobotModel, q) -> np.ndarray:
    """Per joint, the distance [rad] to the nearer limit: min(q - q_lower, q_upper - q); negative beyond a limit.
    A joint without limits (infinite bounds) gets +inf."""
    q = _check_q(model, q)
    with np.errstate(invalid="ignore"):
        return np.minimum(q - model.q_lower, model.q_upper - q)


def joint_limit_margin(model: dy.RobotModel, q) -> tuple[float, int]:
    """(distance [rad], joint index) of the joint nearest to one of its limits."""
    d = joint_limit_distance(model, q)
    j = int(np.argmin(d))
    return float(d[j]), j


def q_from_states(states: np.ndarray, n: int) -> np.ndarray:
    """The joint angles of Drake plant states x (layouts.plant_state: [quat_WB (wxyz); p_WB; q; w_WB_W; v_WB_W;
    qdot], Drake's velocities), one per row."""
    x, layout = np.atleast_2d(np.asarray(states, dtype=float)), plant_state(n)
    if x.shape[1] != layout.size:
        raise ValueError(f"plant states have {x.shape[1]} entries per row; a robot with {n} joints has {layout.size}.")
    return x[:, layout.slices["q"]]


@dataclass
class Margins:
    """Margins along a sequence of configurations. Args:
        sigma_min: sigma_min(Jhat_m) per sample; margin: sigma_min - sigma_0 (> 0 inside Q).
        joint_limit_distance: (samples x n) distance to the nearer limit per joint [rad];
        joint_limit_margin: its minimum over the joints per sample [rad]. sigma_0: the bound used.
    """

    sigma_min: np.ndarray
    margin: np.ndarray
    joint_limit_distance: np.ndarray
    joint_limit_margin: np.ndarray
    sigma_0: float

    def first_outside_Q(self) -> int | None:
        """Index of the first sample outside Q (None if every sample is inside)."""
        k = np.nonzero(self.margin <= 0)[0]
        return int(k[0]) if len(k) else None


def margins_along(model: dy.RobotModel, q_samples, sigma_0: float) -> Margins:
    """`Margins` for configurations q_samples (samples x n)."""
    sigma_0 = check_sigma_0(sigma_0)
    Q = np.atleast_2d(np.asarray(q_samples, dtype=float))
    if Q.ndim != 2 or Q.shape[1] != model.n:
        raise ValueError(f"q_samples has shape {Q.shape}; expected (samples, {model.n}).")
    if len(Q) == 0:
        raise ValueError("q_samples is empty; give at least one configuration.")
    s = np.array([sigma_min_at(model, q) for q in Q])
    d = np.array([joint_limit_distance(model, q) for q in Q])
    return Margins(sigma_min=s, margin=s - sigma_0, joint_limit_distance=d, joint_limit_margin=d.min(axis=1),
                   sigma_0=sigma_0)


def trace_margins(traces, model: dy.RobotModel, sigma_0: float, *, every: int = 1) -> tuple[np.ndarray, Margins]:
    """(t, Margins) along a simulated run (`ffdrake.traces.Traces`), from its plant states (every `every`-th)."""
    if every < 1:
        raise ValueError(f"every = {every}; give a positive sample stride.")
    sel = slice(None, None, int(every))
    return np.asarray(traces.t)[sel], margins_along(model, q_from_states(traces.state, model.n)[sel], sigma_0)


# ---------------------------------------------------------------------------------------------------------------
# 2. The steady drift (45a)-(45b).


@dataclass
class Drift:
    """The motion that holds the EE still with momentum h. Args:
        nu_b: base body twist [v_b; w_b] in B (45a). qdot: joint rates (45b). v = [nu_b; qdot].
        R_TE, p_TE: the EE pose in T that A of (6) is evaluated at. sigma_min: sigma_min(Jhat_m(q)).
    """

    nu_b: np.ndarray
    qdot: np.ndarray
    R_TE: np.ndarray
    p_TE: np.ndarray
    sigma_min: float

    @property
    def v(self) -> np.ndarray:
        return np.concatenate([self.nu_b, self.qdot])


def _drift_at(model: dy.RobotModel, q: np.ndarray, R_TE: np.ndarray, p_TE: np.ndarray,
              h: np.ndarray) -> Drift:
    """v = T^# [0; h] with T = [J; L] of (8), L = A^{-T} L_bar(q) evaluated at the EE pose (R_TE, p_TE)."""
    H, J = _H_J(model, q)
    T = dy.transformation(J, dy.momentum_matrix(R_TE, p_TE, J, H))
    v = dy.weighted_pseudoinverse(T, H) @ np.concatenate([np.zeros(6), h])
    return Drift(nu_b=v[:6], qdot=v[6:], R_TE=R_TE, p_TE=p_TE,
                 sigma_min=dy.sigma_min(dy.generalized_jacobian(J, H)))


def ee_pose(model: dy.RobotModel, q, R_TB, p_TB) -> tuple[np.ndarray, np.ndarray]:
    """(R_TE, p_TE): the EE pose in T from the base pose in T and q."""
    R_BE, p_BE = model.ee_pose_in_base(np.asarray(q, dtype=float))
    return R_TB @ R_BE, p_TB + R_TB @ p_BE


def steady_drift(model: dy.RobotModel, q, R_TB, p_TB, h) -> Drift:
    """The base twist and joint rates that hold the EE still (nu_e = 0) with null-space velocity v_n = 0 and
    momentum h: v = T_N^{-1} [0; h; 0] = T^# [0; h] (Appendix A). Equal to (45a)-(45b).

    Args: q [rad]; R_TB, p_TB: the base pose in T; h = [linear; angular about To] in T."""
    q = _check_q(model, q)
    R_TB, p_TB = _check_pose(R_TB, p_TB)
    h = _check_h(h)
    R_TE, p_TE = ee_pose(model, q, R_TB, p_TB)
    return _drift_at(model, q, R_TE, p_TE, h)


def steady_drift_formula(model: dy.RobotModel, q, R_TB, p_TB, h) -> Drift:
    """(45a)-(45b) as printed: with G = J_b H_b^{-1} J_b^T A^T,
    nu_b = J_b^{-1} J_m Jhat_m^# G h,  qdot = -Jhat_m^# G h,  Jhat_m^# = Hhat^{-1} Jhat^T (Jhat Hhat^{-1} Jhat^T)^{-1}.
    (An independent check of `steady_drift`.)"""
    q = _check_q(model, q)
    R_TB, p_TB = _check_pose(R_TB, p_TB)
    h = _check_h(h)
    R_TE, p_TE = ee_pose(model, q, R_TB, p_TB)
    H, J = _H_J(model, q)
    H_b = H[:6, :6]
    J_b, J_m = J[:, :6], J[:, 6:]
    Jh = dy.generalized_jacobian(J, H)
    Hh = dy.generalized_inertia(H)
    HhiJt = np.linalg.solve(Hh, Jh.T)
    Jh_pinv = HhiJt @ np.linalg.inv(Jh @ HhiJt)
    G = J_b @ np.linalg.solve(H_b, J_b.T) @ dy.adjoint(R_TE, p_TE).T
    qdot = -Jh_pinv @ G @ h
    nu_b = np.linalg.solve(J_b, J_m) @ Jh_pinv @ G @ h
    return Drift(nu_b=nu_b, qdot=qdot, R_TE=R_TE, p_TE=p_TE, sigma_min=dy.sigma_min(Jh))


# ---------------------------------------------------------------------------------------------------------------
# The drift integrated (scipy's solve_ivp) on y = [q; p_TB; vec(R_TB)].


@dataclass
class DriftPrediction:
    """The predicted drift from a converged state. Times are from the start of the prediction [s].

    Args:
        t: accepted integration points [s]; q (points x n); R_TB (points x 3 x 3), p_TB (points x 3): base pose
            in T; sigma_min: sigma_min(Jhat_m) per point.
        t_leave_Q, q_leave_Q: when sigma_min first falls to sigma_0, and q there (None: not within the horizon).
        t_joint_limit, joint_at_limit, q_joint_limit: when a joint first reaches one of its limits, which
            (0-based index), and q there (None: not before leaving Q or the horizon; the plant does not enforce
            joint limits, so the prediction carries on through a limit until it leaves Q).
        horizon_s, sigma_0, h: the prediction's inputs. stop_reason: "left Q", "horizon", "no drift" (h = 0) or
            "momentum dumped" (with a momentum rate). h_path: h per point (points x 6) with a momentum rate, else
            empty.
        ee_drift_m, ee_drift_rad: the largest deviation of the EE pose computed from the integrated base pose
            (45a) and q (45b) from the EE pose held; zero up to integration error.
        evaluations: number of drift evaluations (each one kinematics and T^#).
    """

    t: np.ndarray
    q: np.ndarray
    R_TB: np.ndarray
    p_TB: np.ndarray
    sigma_min: np.ndarray
    t_leave_Q: float | None
    q_leave_Q: np.ndarray | None
    t_joint_limit: float | None
    joint_at_limit: int | None
    q_joint_limit: np.ndarray | None
    horizon_s: float
    sigma_0: float
    h: np.ndarray
    stop_reason: str
    ee_drift_m: float = 0.0
    ee_drift_rad: float = 0.0
    evaluations: int = 0
    joint_names: list[str] = field(default_factory=list)
    h_path: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))

    def summary(self) -> dict:
        """The JSON-able numbers (None = not within the horizon; joint_at_limit counts joints from 1)."""
        name = (self.joint_names[self.joint_at_limit]
                if self.joint_at_limit is not None and self.joint_names else None)
        return {
            "t_leave_Q": self.t_leave_Q,
            "q_leave_Q_deg": None if self.q_leave_Q is None else np.rad2deg(self.q_leave_Q).tolist(),
            "t_joint_limit": self.t_joint_limit,
            "joint_at_limit": None if self.joint_at_limit is None else self.joint_at_limit + 1,
            "joint_at_limit_name": name,
            "q_joint_limit_deg": None if self.q_joint_limit is None else np.rad2deg(self.q_joint_limit).tolist(),
            "stop_reason": self.stop_reason,
            "horizon_s": self.horizon_s,
            "sigma_min_start": float(self.sigma_min[0]),
            "sigma_min_end": float(self.sigma_min[-1]),
            "ee_drift_m": self.ee_drift_m,
            "ee_drift_rad": self.ee_drift_rad,
        }


def rotation_angle(R: np.ndarray) -> float:
    """The angle [rad] of a rotation matrix (accurate for small angles too)."""
    w = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return float(math.atan2(np.linalg.norm(w), 0.5 * (np.trace(R) - 1.0)))


def predict_drift(model: dy.RobotModel, q0, R_TB0, p_TB0, h, sigma_0: float, *,
                  horizon_s: float = DEFAULT_HORIZON_S, method: str = "RK45", rtol: float = 1e-8,
                  atol: float = 1e-10,
                  momentum_rate: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None = None,
                  dumped_rel: float = 1e-6) -> DriftPrediction:
    """Integrate the steady drift (45a)-(45b) from (q0, X_TB0) with the EE held at its pose there and constant h.

    With `momentum_rate` (h, R_TB, p_TB) -> dh/dt (base thrusters dumping the momentum, e.g. the wrench of
    momentum_management.dumping_thrusts moved to To: momentum_management.momentum_rate), h is integrated with the
    rest: the compensated law keeps nu_e = 0 and v_n = 0 under thrust (controllers.thrust_compensation), so
    v = T^# [0; h(t)] still holds at every instant. The prediction then also stops ("momentum dumped") once
    |h| <= dumped_rel |h(0)|: the drift left is too slow to matter.

    The joints follow (45b), the base pose X_TB integrates the base body twist of (45a) (d/dt R_TB = R_TB [w_b]^,
    d/dt p_TB = R_TB v_b). Both depend on q and the (held) EE pose only. Integrator: `scipy.integrate.solve_ivp`
    (`method`, Dormand-Prince 5(4) by default) with error control (rtol, atol on every component); its events locate
    the crossings of sigma_min = sigma_0 (terminal) and of the joint limits on the dense output. Events are seen at
    the steps' ends, so a dip below sigma_0 and back within one step would be missed; the error control keeps the
    steps to at most 0.17 rad of joint motion on the paper's drifts. The integration stops on leaving Q or at the
    horizon; a joint limit reached on the way is recorded (the prediction goes on, as the plant does).

    Raises ValueError for a start outside Q (sigma_min(q0) <= sigma_0) and for malformed inputs."""
    from scipy.integrate import solve_ivp  # imported here: 0.3-0.5 s, paid by the commands that predict only

    q0 = _check_q(model, q0, "q0")
    R_TB0, p_TB0 = _check_pose(R_TB0, p_TB0)
    h = _check_h(h)
    sigma_0 = check_sigma_0(sigma_0)
    horizon_s = check_horizon(horizon_s)
    n = model.n
    R_TE, p_TE = ee_pose(model, q0, R_TB0, p_TB0)
    sigma_of: dict[bytes, float] = {}  # sigma_min at each q the rates saw: the events and the output reuse them
    nh = n + 12  # y = [q; p_TB; vec(R_TB)], and h with a momentum rate
    h_dumped = dumped_rel * float(np.linalg.norm(h))

    def rates(t: float, y: np.ndarray) -> np.ndarray:
        h_y = h if momentum_rate is None else y[nh:]
        d = _drift_at(model, y[:n], R_TE, p_TE, h_y)
        sigma_of[y[:n].tobytes()] = d.sigma_min
        R = y[n + 3:nh].reshape(3, 3)
        parts = [d.qdot, R @ d.nu_b[:3], (R @ dy.skew(d.nu_b[3:])).ravel()]
        if momentum_rate is not None:
            parts.append(momentum_rate(h_y, R, y[n:n + 3]))
        return np.concatenate(parts)

    def sigma(q: np.ndarray) -> float:
        s = sigma_of.get(q.tobytes())
        return sigma_min_at(model, q) if s is None else s

    def leaves_Q(t: float, y: np.ndarray) -> float:
        return sigma(y[:n]) - sigma_0

    def reaches_limit(t: float, y: np.ndarray) -> float:
        return float(np.min(np.minimum(y[:n] - model.q_lower, model.q_upper - y[:n])))

    def dumped(t: float, y: np.ndarray) -> float:
        return float(np.linalg.norm(y[nh:])) - h_dumped

    leaves_Q.terminal, leaves_Q.direction = True, -1.0
    reaches_limit.terminal, reaches_limit.direction = False, -1.0
    dumped.terminal, dumped.direction = True, -1.0

    y0 = np.concatenate([q0, p_TB0, R_TB0.ravel()] + ([] if momentum_rate is None else [h]))
    f0 = rates(0.0, y0)
    s0 = sigma(q0)
    if not s0 > sigma_0:
        raise ValueError(f"the prediction starts outside Q: sigma_min(Jhat_m(q0)) = {s0:.4g} <= sigma_0 = "
                         f"{sigma_0:g} at q0 = {np.round(np.rad2deg(q0), 3).tolist()} deg; nothing to predict "
                         "(start from a configuration inside Q, or lower sigma_0).")
    t_Q = q_Q = t_J = j_J = q_J = None
    lim_d0 = np.minimum(q0 - model.q_lower, model.q_upper - q0)
    if np.any(lim_d0 <= 0):  # already at or beyond a limit: reached at t = 0
        t_J, j_J, q_J = 0.0, int(np.argmin(lim_d0)), q0.copy()
    if not np.any(f0) and momentum_rate is None:  # h = 0: v = T^# 0 = 0 for every q, nothing changes
        stop, ts, Y, evals = "no drift", np.array([0.0, horizon_s]), np.array([y0, y0]), 1
    else:
        events = [leaves_Q] + ([reaches_limit] if t_J is None else []) + ([dumped] if momentum_rate else [])
        sol = solve_ivp(rates, (0.0, horizon_s), y0, method=method, rtol=rtol, atol=atol, events=events)
        if sol.status < 0:
            raise RuntimeError(f"predict_drift: {sol.message} (at t = {sol.t[-1]:.6g} s, sigma_min = "
                               f"{sigma(sol.y[:n, -1]):.3g}); the drift is not smooth here.")
        ts, Y, evals = sol.t, sol.y.T, sol.nfev + 1
        if len(sol.t_events[0]):
            stop, t_Q, q_Q = "left Q", float(sol.t_events[0][0]), sol.y_events[0][0][:n].copy()
        elif momentum_rate is not None and len(sol.t_events[-1]):
            stop = "momentum dumped"
        else:
            stop = "horizon"
        if t_J is None and len(sol.t_events[1]):
            q_J = sol.y_events[1][0][:n].copy()
            t_J, j_J = float(sol.t_events[1][0]), int(np.argmin(np.minimum(q_J - model.q_lower,
                                                                              model.q_upper - q_J)))
    Rs = Y[:, n + 3:nh].reshape(-1, 3, 3)
    ps = Y[:, n:n + 3]
    dev_p = dev_r = 0.0
    for qk, Rk, pk in zip(Y[:, :n], Rs, ps):
        R_e, p_e = ee_pose(model, qk, Rk, pk)
        dev_p = max(dev_p, float(np.linalg.norm(p_e - p_TE)))
        dev_r = max(dev_r, rotation_angle(R_TE.T @ R_e))
    return DriftPrediction(
        t=np.array(ts), q=Y[:, :n].copy(), R_TB=Rs.copy(), p_TB=ps.copy(),
        sigma_min=np.array([sigma(qk) for qk in Y[:, :n]]),
        t_leave_Q=t_Q, q_leave_Q=q_Q, t_joint_limit=t_J, joint_at_limit=j_J, q_joint_limit=q_J,
        horizon_s=horizon_s, sigma_0=sigma_0, h=h.copy(), stop_reason=stop, ee_drift_m=dev_p, ee_drift_rad=dev_r,
        evaluations=evals, joint_names=list(model.joint_names),
        h_path=Y[:, nh:].copy() if momentum_rate is not None else np.zeros((0, 6)))


# ---------------------------------------------------------------------------------------------------------------
# Momentum: its split into linear and angular parts, and the sweep.


def system_com(model: dy.RobotModel, q, R_TB, p_TB) -> np.ndarray:
    """The system's centre of mass in T [m]."""
    q = _check_q(model, q)
    R_TB, p_TB = _check_pose(R_TB, p_TB)
    kin = model.kinematics(R_TB, p_TB, q, np.zeros(6 + model.n))
    return kin.masses @ kin.c / kin.masses.sum()


def split_momentum(model: dy.RobotModel, q, R_TB, p_TB, h) -> dict[str, np.ndarray]:
    """h = [p; L_To] (about To, in T) split about the system's centre of mass c (in T):

    * "linear": [p; c x p], the momentum of the whole system translating without rotating (zero angular
      momentum about its CoM; c x p is constant, since the CoM moves along p);
    * "angular": [0; L_To - c x p], a pure angular momentum (the same about every point: no linear momentum);
    * "both": h = linear + angular.
    """
    h = _check_h(h)
    c = system_com(model, q, R_TB, p_TB)
    p = h[:3]
    cxp = np.cross(c, p)
    return {"linear": np.concatenate([p, cxp]), "angular": np.concatenate([np.zeros(3), h[3:] - cxp]),
            "both": h.copy()}


def check_scales(scales) -> np.ndarray:
    """Momentum scales: a non-empty sequence of finite numbers (ValueError otherwise)."""
    s = np.atleast_1d(np.asarray(scales, dtype=float))
    if s.ndim != 1 or s.size == 0:
        raise ValueError("the momentum sweep has no points; give at least one scale (e.g. 0, 0.5, 1, 1.5, 2).")
    if not np.all(np.isfinite(s)):
        raise ValueError(f"momentum scales {s.tolist()} hold a non-finite value.")
    return s


def _check_kinds(kinds) -> tuple[str, ...]:
    kinds = tuple(kinds)
    if not kinds:
        raise ValueError(f"the momentum sweep has no kinds; give some of {MOMENTUM_KINDS}.")
    bad = [k for k in kinds if k not in MOMENTUM_KINDS]
    if bad:
        raise ValueError(f"momentum kinds {bad} are unknown; choose from {MOMENTUM_KINDS}.")
    return kinds


def momentum_sweep(model: dy.RobotModel, q0, R_TB0, p_TB0, momenta, sigma_0: float, *,
                   kinds=MOMENTUM_KINDS, horizon_s: float = DEFAULT_HORIZON_S, **predict_kw) -> list[dict]:
    """Predicted times to leave Q (and to reach a joint limit) for each (scale, h) of `momenta` and each kind of
    `split_momentum` (h's parts about the system CoM at (q0, X_TB0)); the drift starts from (q0, X_TB0) with
    the EE held at its pose there.

    Args: momenta: a sequence of (scale, h) with h = [linear; angular about To] in T. Returns one dict per point:
    {scale, kind, h, t_leave_Q_predicted, t_joint_limit_predicted, joint_at_limit (1-based),
     sigma_min_end, stop_reason}; None = not within the horizon."""
    momenta = list(momenta)
    if not momenta:
        raise ValueError("the momentum sweep has no points; give at least one (scale, h).")
    kinds = _check_kinds(kinds)
    sigma_0 = check_sigma_0(sigma_0)
    out = []
    for scale, h in momenta:
        parts = split_momentum(model, q0, R_TB0, p_TB0, h)
        for kind in kinds:
            pr = predict_drift(model, q0, R_TB0, p_TB0, parts[kind], sigma_0, horizon_s=horizon_s, **predict_kw)
            out.append({
                "scale": float(scale), "kind": kind, "h": parts[kind].tolist(),
                "t_leave_Q_predicted": pr.t_leave_Q, "t_joint_limit_predicted": pr.t_joint_limit,
                "joint_at_limit": None if pr.joint_at_limit is None else pr.joint_at_limit + 1,
                "sigma_min_end": float(pr.sigma_min[-1]), "stop_reason": pr.stop_reason,
            })
    return out


# ---------------------------------------------------------------------------------------------------------------
# Maps.


def joint_grid(model: dy.RobotModel, joint: int, points: int = 61) -> np.ndarray:
    """`points` evenly spaced angles [rad] between the joint's limits (+-pi for an unlimited joint)."""
    _check_joint(model, joint)
    if points < 2:
        raise ValueError(f"points = {points}; a grid needs at least 2 points per joint.")
    lo, hi = model.q_lower[joint], model.q_upper[joint]
    if not (np.isfinite(lo) and np.isfinite(hi)):
        lo, hi = -math.pi, math.pi
    return np.linspace(lo, hi, int(points))


def _check_joint(model: dy.RobotModel, j) -> int:
    if not isinstance(j, (int, np.integer)) or not 0 <= j < model.n:
        raise ValueError(f"joint index {j!r}: give an integer in 0..{model.n - 1} (0-based; joint k is k - 1).")
    return int(j)


def sigma_min_slice(model: dy.RobotModel, q_ref, joints: tuple[int, int], values_i, values_j) -> np.ndarray:
    """sigma_min(Jhat_m) over a 2-D slice of joint space: S[a, b] at q = q_ref with q[i] = values_i[a] and
    q[j] = values_j[b] ((i, j) = joints, 0-based; the other joints stay at q_ref)."""
    q_ref = _check_q(model, q_ref, "q_ref")
    if len(joints) != 2:
        raise ValueError(f"joints = {joints}: give two joint indices.")
    i, j = (_check_joint(model, k) for k in joints)
    if i == j:
        raise ValueError(f"joints = {joints}: the two joints of a slice must differ.")
    vi = np.atleast_1d(np.asarray(values_i, dtype=float))
    vj = np.atleast_1d(np.asarray(values_j, dtype=float))
    if vi.size == 0 or vj.size == 0:
        raise ValueError("the slice has no points; give at least one value per joint.")
    if not (np.all(np.isfinite(vi)) and np.all(np.isfinite(vj))):
        raise ValueError("the slice's joint values hold a non-finite number.")
    S = np.empty((vi.size, vj.size))
    q = q_ref.copy()
    for a, x in enumerate(vi):
        q[i] = x
        for b, y in enumerate(vj):
            q[j] = y
            S[a, b] = sigma_min_at(model, q)
    return S


def sigma_min_gradient(model: dy.RobotModel, q, step: float = 1e-6) -> np.ndarray:
    """d sigma_min / dq [1/rad] by central differences (sigma_min is not differentiable where singular values
    cross; the difference is then a one-sided mean)."""
    q = _check_q(model, q)
    g = np.empty(model.n)
    for j in range(model.n):
        e = np.zeros(model.n)
        e[j] = step
        g[j] = (sigma_min_at(model, q + e) - sigma_min_at(model, q - e)) / (2 * step)
    return g


def slice_joints(model: dy.RobotModel, prediction: DriftPrediction) -> tuple[int, int]:
    """A default pair of joints (0-based, in index order) for the sigma_min slice of a prediction: the two that
    sigma_min is most sensitive to where the drift leaves Q (so that the slice shows the singularity it runs
    into); for a drift that does not leave Q, the two that move most."""
    if prediction.q_leave_Q is None:
        return most_moving_joints(prediction.q)
    g = np.abs(sigma_min_gradient(model, prediction.q_leave_Q))
    i, j = np.argsort(-g, kind="stable")[:2]
    return (int(min(i, j)), int(max(i, j)))


def most_moving_joints(q_path: np.ndarray) -> tuple[int, int]:
    """The two joints (0-based, in index order) with the largest excursion max - min along a path."""
    q_path = np.atleast_2d(np.asarray(q_path, dtype=float))
    span = q_path.max(axis=0) - q_path.min(axis=0)
    i, j = np.argsort(-span, kind="stable")[:2]
    return (int(min(i, j)), int(max(i, j)))


# ---------------------------------------------------------------------------------------------------------------
# 3. The check against a simulated run.


def state_in_target(x: np.ndarray, X_WT: np.ndarray, n: int):
    """(q, R_TB, p_TB, qdot) of a Drake plant state x = [quat_WB (wxyz); p_WB; q; w_WB_W; v_WB_W; qdot], with the
    target pose X_WT a 4x4 homogeneous matrix (as `Traces.X_WT`)."""
    x, layout = np.asarray(x, dtype=float), plant_state(n)
    if x.shape != (layout.size,):
        raise ValueError(f"plant state has shape {x.shape}; a robot with {n} joints has {layout.size} entries.")
    X_WT = np.asarray(X_WT, dtype=float)
    R_WT, p_WT = X_WT[:3, :3], X_WT[:3, 3]
    at = layout.slices
    R_WB = rotation_from_quaternion(x[at["base_quaternion"]])
    return x[at["q"]].copy(), R_WT.T @ R_WB, R_WT.T @ (x[at["base_position"]] - p_WT), x[at["qdot"]].copy()


def joint_rate_agreement(traces, model: dy.RobotModel, start: int, *, stride: int = 10) -> dict:
    """How well the simulated joint rates match (45b) from sample `start` on (every `stride`-th sample), with the
    run's true momentum (traces["h_true"]) and the simulated base pose. Per sample, the error is
    |qdot_sim - qdot_45b|_inf / |qdot_45b|_inf. Returns {max_rel_error, median_rel_error, t_max_rel_error,
    max_abs_error_rad_s, max_rate_rad_s, samples}."""
    n = model.n
    if not 0 <= start < len(traces.t):
        raise ValueError(f"no samples from index {start} on (the traces have {len(traces.t)}).")
    rel, err, rate, ts = [], [], [], []
    h_all = np.asarray(traces["h_true"])
    for k in range(start, len(traces.t), max(1, int(stride))):
        q, R_TB, p_TB, qdot = state_in_target(traces.state[k], traces.X_WT, n)
        d = steady_drift(model, q, R_TB, p_TB, h_all[k])
        e, r = float(np.abs(qdot - d.qdot).max()), float(np.abs(d.qdot).max())
        err.append(e), rate.append(r), ts.append(float(traces.t[k]))
        rel.append(e / r if r > 0 else (0.0 if e == 0 else math.inf))
    k = int(np.argmax(rel))
    return {"max_rel_error": rel[k], "median_rel_error": float(np.median(rel)), "t_max_rel_error": ts[k],
            "max_abs_error_rad_s": max(err), "max_rate_rad_s": max(rate), "samples": len(rel)}


def first_joint_limit(traces, model: dy.RobotModel) -> tuple[float | None, int | None]:
    """(time [s], 1-based joint) of the first sample of a run at or beyond a joint limit (the plant does not
    enforce them); (None, None) if no joint reaches one."""
    d = np.minimum(q_from_states(traces.state, model.n) - model.q_lower,
                   model.q_upper - q_from_states(traces.state, model.n))
    hit = np.nonzero((d <= 0).any(axis=1))[0]
    if not len(hit):
        return None, None
    k = int(hit[0])
    return float(traces.t[k]), int(np.argmin(d[k])) + 1


# ---------------------------------------------------------------------------------------------------------------
# Dumping the momentum with base thrusters: when to start so that the arm stays in Q.


@dataclass
class DumpOutcome:
    """The drift with a dump starting at start_s (from the prediction's start) [s]: left_Q, t_leave_Q (None: not
    within the horizon), sigma_min_min along the drift, stop_reason of the dumping phase ("left Q" if it left
    before the dump started); t [s] and sigma_min: the path, both phases."""

    start_s: float
    left_Q: bool
    t_leave_Q: float | None
    sigma_min_min: float
    stop_reason: str
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sigma_min: np.ndarray = field(default_factory=lambda: np.zeros(0))


def predict_with_dumping(model: dy.RobotModel, q0, R_TB0, p_TB0, h, sigma_0: float, start_s: float,
                         momentum_rate, *, horizon_s: float = DEFAULT_HORIZON_S) -> DumpOutcome:
    """`predict_drift` with constant h until start_s, then with `momentum_rate` (the thrusters dumping h) until
    the horizon, the momentum dumped or leaving Q. The EE stays held at its pose at the start."""
    t0, q, R, p, smin = 0.0, q0, R_TB0, p_TB0, np.inf
    ts, sigmas = [np.zeros(0)], [np.zeros(0)]
    if start_s > 0:
        pre = predict_drift(model, q0, R_TB0, p_TB0, h, sigma_0, horizon_s=min(start_s, horizon_s))
        smin = float(pre.sigma_min.min())
        if pre.t_leave_Q is not None:
            return DumpOutcome(start_s, True, pre.t_leave_Q, smin, "left Q", pre.t, pre.sigma_min)
        t0, q, R, p = float(pre.t[-1]), pre.q[-1], pre.R_TB[-1], pre.p_TB[-1]
        ts, sigmas = [pre.t[:-1]], [pre.sigma_min[:-1]]  # its last point starts the dumping phase
    if horizon_s - t0 <= 0:
        return DumpOutcome(start_s, False, None, smin, "horizon", pre.t, pre.sigma_min)
    post = predict_drift(model, q, R, p, h, sigma_0, horizon_s=horizon_s - t0, momentum_rate=momentum_rate)
    smin = min(smin, float(post.sigma_min.min()))
    t_leave = None if post.t_leave_Q is None else t0 + post.t_leave_Q
    return DumpOutcome(start_s, t_leave is not None, t_leave, smin, post.stop_reason,
                       np.concatenate(ts + [t0 + post.t]), np.concatenate(sigmas + [post.sigma_min]))


def latest_dump_start(model: dy.RobotModel, q0, R_TB0, p_TB0, h, sigma_0: float, momentum_rate, *,
                      horizon_s: float = DEFAULT_HORIZON_S, tol_s: float = 0.01) -> dict:
    """The latest start of the dump (from the prediction's start [s]) that keeps the arm in Q to the horizon, by
    bisection on `predict_with_dumping` between 0 and the time the drift leaves Q without thrusters (assumes that a
    later start never helps). Returns {"latest_start_s", "t_leave_Q_without_s", "note"}: latest_start_s None with
    a note when even a dump at once leaves Q, or when the drift never leaves Q (any start does)."""
    free = predict_drift(model, q0, R_TB0, p_TB0, h, sigma_0, horizon_s=horizon_s)
    out = {"latest_start_s": None, "t_leave_Q_without_s": free.t_leave_Q, "note": ""}
    if free.t_leave_Q is None:
        out["note"] = f"the drift stays in Q for {horizon_s:g} s without thrusters: any start keeps it there"
        return out
    lo, hi = 0.0, float(free.t_leave_Q)
    if predict_with_dumping(model, q0, R_TB0, p_TB0, h, sigma_0, lo, momentum_rate, horizon_s=horizon_s).left_Q:
        out["note"] = "even a dump at once does not keep the arm in Q"
        return out
    while hi - lo > tol_s:
        mid = 0.5 * (lo + hi)
        left = predict_with_dumping(model, q0, R_TB0, p_TB0, h, sigma_0, mid, momentum_rate,
                                    horizon_s=horizon_s).left_Q
        lo, hi = (lo, mid) if left else (mid, hi)
    out["latest_start_s"] = lo
    return out
