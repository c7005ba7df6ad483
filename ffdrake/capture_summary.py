"""What a capture run did, from its traces: the phases and their start times, the grasp (its time, the relative
velocity at contact, the peak loads), the momentum across the grasp and after it (recomputed from the logged plant
states by Drake, so no check trusts the gripper's or the laws' own bookkeeping), the detumbling (its time, the
propellant, the joint torques, sigma_min) and the target filter's errors against the truth.

Phases, in order (each starts when the previous ends; a phase never reached has no start):

- approach: from t = 0, E closes on G;
- synchronize: from the first instant E is near G (its pose relative to G within SYNC_FACTOR times the gripper's
  position and angle tolerances) until the gripper's tolerances hold for good (its dwell starts);
- grasp: the dwell, until the gripper closes;
- detumble: from the closing, until the joined system is at rest (its linear momentum, and its angular momentum
  about the joined CoM, below DETUMBLED_REL of their values at the grasp from then on; the linear one, which may
  be nil at the grasp, also once below the joined mass times REST_SPEED_M_S: `rest_bounds`);
- at rest: from then on.

The detumbling's entry also gives the time at which each part came to rest for good (`time_to_rest_linear_s`,
`time_to_rest_angular_s`) and what was left of the estimate the thrusters drove to zero (`estimate_left_*_rel`,
the logged joined_momentum_est about To in T, relative to its value at the grasp): a run whose estimate is at rest
while the truth is not was ended by what the servicer knows, not by its thrust.

Frames: momenta about Wo in W unless named otherwise; the balance about To in T (the thrusters' integrated wrench).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.yaml import yaml_load_typed
from pydrake.systems.framework import DiagramBuilder

from ffdrake import layouts
from ffdrake.dynamics import world_to_frame
from ffdrake.metrics import error_norm
from ffdrake.observer import log_so3
from ffdrake.plant import ModelOptions, add_free_floating_plant
from ffdrake.errors import UsageError
from ffdrake.scenario.schema import GripperConfig, Scenario
from ffdrake.systems.common import pose_from_port
from ffdrake.target import grasp_motion, target_body
from ffdrake.thrusters import propellant_mass
from ffdrake.traces import Traces

PHASES = ("approach", "synchronize", "grasp", "detumble", "at rest")
DETUMBLED_REL = 0.01  # the joined momentum below 1 % of its value at the grasp: at rest
# The joined CoM slower than this is at rest whatever its momentum at the grasp (a servicer without momentum grasping
# a target whose CoM is still has none: 1 % of it is nothing); 0.1 mm/s is 1 % of the paper's case (21 kg m/s on
# 1242 kg: 0.17 mm/s), the scale of the relative bound where it is not nil.
REST_SPEED_M_S = 1e-4
SYNC_FACTOR = 2.0  # E within twice the gripper's tolerances of G: the approach is over
GRASP_WINDOW_S = 1.0  # s: the closing and the spring's first second, over which the grasp's balance is taken


def joined_momentum(traces: Traces) -> dict:
    """The momentum of servicer and target from the logged plant states by Drake
    (MultibodyPlant.CalcSpatialMomentumInWorldAboutPoint over the whole plant): `P` (N x 3, in W), `L_Wo` (about Wo
    in W), `L_cm` (about the joined CoM in W), `p_cm` (the joined CoM in W), `h_T` ([P; L] about To in T, the
    frame of the thrusters' integrated wrench), and `mass`, the two bodies' [kg]."""
    builder = DiagramBuilder()
    ffp = add_free_floating_plant(builder, model_text=traces.model_sdf, ee_frame=traces.ee_frame,
                                  target_text=traces.target_sdf or None,
                                  options=ModelOptions.from_json(traces.model_options))
    plant = ffp.plant
    context = plant.CreateDefaultContext()
    N = len(traces.t)
    P, L_Wo, L_cm, p_cm = (np.empty((N, 3)) for _ in range(4))
    origin = np.zeros(3)
    for k, x in enumerate(traces.state):
        plant.SetPositionsAndVelocities(context, x)
        p_cm[k] = plant.CalcCenterOfMassPositionInWorld(context)
        about_o = plant.CalcSpatialMomentumInWorldAboutPoint(context, origin)
        P[k], L_Wo[k] = about_o.translational(), about_o.rotational()
        L_cm[k] = plant.CalcSpatialMomentumInWorldAboutPoint(context, p_cm[k]).rotational()
    R_WT, p_WT = traces.X_WT[:3, :3], traces.X_WT[:3, 3]
    h_T = np.hstack([P, L_Wo]) @ world_to_frame(R_WT, p_WT).T
    return {"P": P, "L_Wo": L_Wo, "L_cm": L_cm, "p_cm": p_cm, "h_T": h_T,
            "mass": float(plant.CalcTotalMass(context))}


def _relative(value: float, reference: float) -> float:
    """value / reference, or value itself where the reference is nil."""
    return float(value / (reference or 1.0))


def _first_for_good(t: np.ndarray, ok: np.ndarray) -> float | None:
    """The first time from which `ok` holds at every later sample (None if it does not hold at the end)."""
    if not len(ok) or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(t[0] if not len(bad) else t[bad[-1] + 1])


def scenario_gripper(traces: Traces) -> GripperConfig:
    """The gripper block of the scenario the traces were run with (Traces.scenario_yaml)."""
    if not traces.scenario_yaml:
        raise UsageError("these traces carry no scenario (written before ffdrake recorded it); rerun the scenario.")
    return yaml_load_typed(schema=Scenario, data=traces.scenario_yaml).gripper


def rest_bounds(m: dict, k0: int) -> dict[str, float]:
    """The bounds below which each part of the joined momentum `m` (joined_momentum) is at rest, sample k0 the
    grasp: `P` max(DETUMBLED_REL |P(k0)|, mass REST_SPEED_M_S), `L_cm` DETUMBLED_REL |L_cm(k0)|."""
    return {"P": max(DETUMBLED_REL * np.linalg.norm(m["P"][k0]), m["mass"] * REST_SPEED_M_S),
            "L_cm": DETUMBLED_REL * np.linalg.norm(m["L_cm"][k0])}


def phase_times(traces: Traces, gripper: GripperConfig | None = None,
                momentum: dict | None = None) -> dict[str, float | None]:
    """The start of each phase of PHASES [s] (None if never reached). `gripper`: the scenario's, for its tolerances
    (None: the one the traces were run with); `momentum`: joined_momentum(traces) (computed if None)."""
    gripper = gripper or scenario_gripper(traces)
    t = np.asarray(traces.t, float)
    out: dict[str, float | None] = {name: None for name in PHASES}
    out["approach"] = float(t[0])
    near = ((np.asarray(traces["ee_position_error_norm"], float)[:, 0] <= SYNC_FACTOR * 1e-3 * gripper.position_mm)
            & (np.linalg.norm(np.asarray(traces["ee_orientation_error"], float), axis=1)
               <= SYNC_FACTOR * np.radians(gripper.angle_deg)))
    closed = np.asarray(traces["gripper_closed"], float)[:, 0] > 0.5
    k_close = int(np.argmax(closed)) if closed.any() else None
    if near.any():
        out["synchronize"] = float(t[np.argmax(near)])
    if k_close is None:
        since = np.asarray(traces["gripper_tolerance_since"], float)[-1, 0]
        out["grasp"] = None if np.isnan(since) else float(since)
        return out
    out["grasp"] = float(np.asarray(traces["gripper_tolerance_since"], float)[k_close - 1, 0]) if k_close else None
    t_close = float(np.asarray(traces["gripper_close_time"], float)[-1, 0])
    out["detumble"] = t_close
    m = momentum or joined_momentum(traces)
    after = t >= t_close
    k0 = int(np.argmax(after))
    rest = np.ones(len(t), bool)
    for part, bound in rest_bounds(m, k0).items():
        rest &= np.linalg.norm(m[part], axis=1) <= bound
    out["at rest"] = _first_for_good(t[after], rest[after])
    return out


def capture_summary(traces: Traces, gripper: GripperConfig, *, isp_s: float = 220.0,
                    momentum: dict | None = None) -> dict:
    """The capture entry of a run's summary (see the module docstring); times in s, loads in N and N m.
    `momentum`: joined_momentum(traces) (computed if None)."""
    t = np.asarray(traces.t, float)
    m = momentum or joined_momentum(traces)
    phases = phase_times(traces, gripper, m)
    out: dict = {"phases": phases, "captured": phases["detumble"] is not None,
                 "detumbled": phases["at rest"] is not None}
    sigma = np.asarray(traces["sigma_min"], float)[:, 0]
    out["sigma_min_min"] = float(sigma.min())
    out["final_relative_speed_mm_s"] = float(np.linalg.norm(np.asarray(traces["nu_e_true"], float)[-1, :3]) * 1e3)
    out["final_error_mm"] = float(error_norm(traces)[-1] * 1e3)
    if "thruster_impulse" in traces.signals:
        impulse = float(np.asarray(traces["thruster_impulse"], float)[-1].sum())
        out["total_impulse_Ns"], out["propellant_kg"] = impulse, propellant_mass(impulse, isp_s)
    t_close = phases["detumble"]
    if "target_w_B_est" in traces.signals:
        out["filter"] = filter_summary(traces, t_close)
    if t_close is None:
        return out
    k0 = int(np.argmax(t >= t_close))
    status = traces.at(t[-1])
    twist = status["gripper_twist_at_close"]  # G relative to E's body, [w; v] in W
    wrench = np.asarray(traces["grasp_wrench"], float)  # [t; f] on G in W
    out["grasp"] = {
        "t_grasp_s": t_close,
        "relative_speed_mm_s": float(np.linalg.norm(twist[3:]) * 1e3),
        "relative_rate_deg_s": float(np.degrees(np.linalg.norm(twist[:3]))),
        "peak_force_N": float(max(status["gripper_peak_force"][0], np.linalg.norm(wrench[:, 3:], axis=1).max())),
        "peak_torque_Nm": float(max(status["gripper_peak_torque"][0], np.linalg.norm(wrench[:, :3], axis=1).max())),
    }
    # across the closing and the spring's first second: the change of the joined momentum less the thrust's impulse
    # (zero without thrust), linear and angular apart, relative to the momentum at the sample before
    ka, kb = max(k0 - 1, 0), min(k0 + int(round(GRASP_WINDOW_S / np.diff(t[:2])[0])), len(t) - 1)
    thrust = np.asarray(traces["thrust_momentum"], float) if "thrust_momentum" in traces.signals \
        else np.zeros_like(m["h_T"])
    unexplained = (m["h_T"][kb] - m["h_T"][ka]) - (thrust[kb] - thrust[ka])
    for part, sl in (("linear", slice(0, 3)), ("angular", slice(3, 6))):
        out["grasp"][f"momentum_balance_{part}_rel"] = _relative(np.linalg.norm(unexplained[sl]),
                                                                 np.linalg.norm(m["h_T"][ka][sl]))
    detumble: dict = {"momentum_at_grasp_linear": float(np.linalg.norm(m["P"][k0])),
                      "momentum_at_grasp_angular_cm": float(np.linalg.norm(m["L_cm"][k0]))}
    if phases["at rest"] is not None:
        detumble["time_to_detumble_s"] = phases["at rest"] - t_close
    bounds = rest_bounds(m, k0)
    for part, key in (("linear", "P"), ("angular", "L_cm")):
        norm = np.linalg.norm(m[key][k0:], axis=1)
        since = _first_for_good(t[k0:], norm <= bounds[key])
        detumble[f"time_to_rest_{part}_s"] = None if since is None else since - t_close
        detumble[f"momentum_left_{part}_rel"] = _relative(norm[-1], norm[0])
    detumble["final_speed_mm_s"] = float(1e3 * np.linalg.norm(m["P"][-1]) / m["mass"])  # the joined CoM's
    if "joined_momentum_est" in traces.signals:  # what the thrusters drove to zero, about To in T
        est = np.asarray(traces["joined_momentum_est"], float)[k0:]
        for part, sl in (("linear", slice(0, 3)), ("angular", slice(3, 6))):
            norm = np.linalg.norm(est[:, sl], axis=1)
            detumble[f"estimate_left_{part}_rel"] = _relative(norm[-1], norm[0])
    tau = np.asarray(traces["tau"], float)[k0:]
    detumble["peak_joint_torque_Nm"] = [float(x) for x in np.abs(tau).max(axis=0)]
    q = np.asarray(traces["q"], float)
    detumble["max_joint_deviation_deg"] = float(np.degrees(np.abs(q[k0:] - q[k0]).max()))
    detumble["sigma_min_min"] = float(sigma[k0:].min())
    if "thrust_momentum" in traces.signals:
        thrust = np.asarray(traces["thrust_momentum"], float)
        impulse = np.asarray(traces["thruster_impulse"], float)
        change = m["h_T"][k0:] - m["h_T"][k0]
        given = thrust[k0:] - thrust[k0]
        detumble["momentum_balance_rel"] = _relative(np.linalg.norm(change - given, axis=1).max(),
                                                     np.linalg.norm(m["h_T"][k0]))
        after = float((impulse[-1] - impulse[k0]).sum())
        detumble["impulse_Ns"], detumble["propellant_kg"] = after, propellant_mass(after, isp_s)
    out["detumble"] = detumble
    return out


def filter_errors(traces: Traces) -> dict[str, np.ndarray]:
    """The target filter's errors against the truth per sample: `w` |w_B est - w_B| [rad/s] (in the target's body
    frame), `position` |p_WG est - p_WG| [m] and `angle` the angle of R_WG^T R_WG,est [rad] (G's pose as the laws
    read it, against the target's logged state)."""
    body = target_body(None, traces.grasp_frame, text=traces.target_sdf)
    xt = traces.target_state
    w_est, pose_est = np.asarray(traces["target_w_B_est"], float), np.asarray(traces["grasp_pose_est"], float)
    out = {name: np.empty(len(traces.t)) for name in ("w", "position", "angle")}
    for k, x in enumerate(xt):
        R_WG, p_WG, _, _ = grasp_motion(body, x)
        R_WB = R_WG @ body.R_BG.T
        w_B = R_WB.T @ x[layouts.TARGET_STATE.slice("target_angular_velocity")]
        R_est, p_est = pose_from_port(pose_est[k])
        out["w"][k] = np.linalg.norm(w_est[k] - w_B)
        out["position"][k] = np.linalg.norm(p_est - p_WG)
        out["angle"][k] = np.linalg.norm(log_so3(R_WG.T @ R_est))
    return out


def filter_summary(traces: Traces, t_end: float | None) -> dict:
    """The target filter's errors against the truth (filter_errors) until `t_end` (the grasp; None: the end):
    the angular velocity's [deg/s] and G's predicted pose's [mm; deg], at t_end and their largest from 1 s before
    it (the filter's first frames converge before)."""
    e = filter_errors(traces)
    t = np.asarray(traces.t, float)
    k = len(t) - 1 if t_end is None else max(int(np.searchsorted(t, t_end)) - 1, 0)
    late = slice(int(np.searchsorted(t, t[k] - 1.0)), k + 1)
    units = {"w": ("angular_velocity_deg_s", np.degrees), "position": ("position_mm", lambda x: 1e3 * x),
             "angle": ("angle_deg", np.degrees)}
    out = {}
    for name, (label, scale) in units.items():
        out[f"{label}_at_grasp"] = float(scale(e[name][k]))
        out[f"{label}_max_last_second"] = float(scale(e[name][late].max()))
    return out
