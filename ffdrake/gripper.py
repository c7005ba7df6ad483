"""The grasp: when the end effector E holds the target's grasp frame G closely enough to close the gripper, and the
spring-damper joint that then joins them (pure numeric functions, numpy in, numpy out).

Frames: W inertial; E the end-effector frame (on the robot's last link); G the grasp frame (on the target); G0 the
frame fixed on E's body where G should be once closed, X_WG0 = X_WE X_EG0, with X_EG0 the pose of G in E recorded
at closing (so the joint closes relaxed). Conventions: Drake's, angular first, all in W. A spatial velocity
V_WF = [w_WF; v_WFo] (of frame F's origin); a spatial force (wrench) F = [torque; force], the torque about the
point the force is applied at. These functions are the references of the compiled path the gripper system runs
(ffdrake.fast.grasp).

The relative motion of G in E (`relative_motion`): w_rel = w_WG - w_WE and v_rel, the velocity of Go minus that of
the point of E's body at Go. The joint (`grasp_wrench`) acts at P, the midpoint of Go and G0o, on G's body with
F_G = [t; f] and on E's body with -F_G: a pair with net wrench zero about every point.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, fields

import numpy as np
from pydrake.math import RotationMatrix

from ffdrake.conventions import cross
from ffdrake.errors import GripperError

# The largest |lambda| h an explicit 3-stage third-order Runge-Kutta step (Drake's RungeKutta3Integrator, at a fixed
# step h) is allowed for an eigenvalue lambda of the grasp's relative motion. The step's amplification is
# R(z) = 1 + z + z^2/2 + z^3/6 (z = lambda h), stable on the imaginary axis up to |z| = sqrt(3) and on the negative
# real axis to |z| ~ 2.51; at |z| <= 0.5 the step is well inside both (|R(z)| <= 1 on that left half-disc) and its
# local error |R(z) - exp(z)| <= exp(|z|) - R(|z|) < 3e-3: an oscillation is sampled by >= 12 steps per period.
RK3_MAX_RATE_STEP = 0.5


@dataclass(frozen=True)
class GripperSettings:
    """The gripper's closing tolerances and its joint, every value positive and finite. Defaults and why:

    position_m = 5 mm: inside the few-centimetre capture envelope of a gripper, well above the tracking's error.
    angle_rad = 2 deg: the angular counterpart of 5 mm at a 0.15 m jaw.
    linear_velocity_m_s = 5 mm/s: a closing speed the joint absorbs with loads of tens of N (`load_bound`).
    angular_velocity_rad_s = 1 deg/s: the angular counterpart of 5 mm/s at a 0.3 m lever.
    dwell_s = 0.2 s: longer than two time constants of the tracking laws (~0.08 s at the paper's gains).
    k_t = 1e5 N/m: a 20 N thrust deflects the joint by 0.2 mm; sqrt(k_t / 4.7 kg) h = 0.07 at h = 0.5 ms (4.7 kg,
        the conservative reduced mass of the packaged servicer and target, `reduced_mass_and_inertia`).
    k_r = 2e3 N m/rad: 20 N m turns it by 10 mrad; sqrt(k_r / 5e-3 kg m^2) h = 0.32 at h = 0.5 ms (5e-3 kg m^2,
        half the last link's inertia about its joint: `reduced_mass_and_inertia` for the packaged servicer).
    d_t = 1e3 N s/m, d_r = 5 N m s/rad: damping ratios ~0.7 at those conservative reduced mass and inertia.
    check_rate_hz = 100 Hz: the dwell and the peak loads resolved to 10 ms.
    """

    position_m: float = 0.005
    angle_rad: float = math.radians(2.0)
    linear_velocity_m_s: float = 0.005
    angular_velocity_rad_s: float = math.radians(1.0)
    dwell_s: float = 0.2
    k_t: float = 1e5
    k_r: float = 2e3
    d_t: float = 1e3
    d_r: float = 5.0
    check_rate_hz: float = 100.0

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, numbers.Real) or isinstance(v, bool) or not (math.isfinite(v) and v > 0):
                raise GripperError(f"gripper setting {f.name} = {v!r}: give a positive finite number.")


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """The rotation vector theta a of R = exp(theta [a]^) with 0 <= theta <= pi (the log map), from R's unit
    quaternion (Drake's ToQuaternion, w >= 0): 2 atan2(|xyz|, w) xyz / |xyz|."""
    q = RotationMatrix(np.asarray(R, dtype=float)).ToQuaternion().wxyz()
    w, xyz = (q[0], q[1:]) if q[0] >= 0.0 else (-q[0], -q[1:])
    s = math.sqrt(xyz @ xyz)
    return (2.0 * math.atan2(s, w) / s if s > 1e-12 else 2.0 / w) * xyz


def relative_motion(R_WE: np.ndarray, p_WE: np.ndarray, R_WG: np.ndarray, p_WG: np.ndarray, V_WE: np.ndarray,
                    V_WG: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(R_EG, p_EG, V_rel): G's pose in E and G's motion relative to E's body, V_rel = [w_WG - w_WE;
    v_WGo - v_WEo - w_WE x (p_WGo - p_WEo)] in W, from the poses in W and Drake's spatial velocities V_WE, V_WG
    ([w; v] of each frame's origin, in W)."""
    r = p_WG - p_WE
    V_rel = np.empty(6)
    V_rel[0:3] = V_WG[0:3] - V_WE[0:3]
    V_rel[3:6] = V_WG[3:6] - V_WE[3:6] - cross(V_WE[0:3], r)
    return R_WE.T @ R_WG, R_WE.T @ r, V_rel


def within_tolerances(settings: GripperSettings, R_EG: np.ndarray, p_EG: np.ndarray, V_rel: np.ndarray) -> bool:
    """Whether E holds G within the closing tolerances: |p_EG|, the angle of R_EG and the norms of the relative
    angular and linear velocity V_rel = [w; v] (as `relative_motion`, any frame) each at most its tolerance."""
    return bool(np.linalg.norm(p_EG) <= settings.position_m
                and np.linalg.norm(rotation_vector(R_EG)) <= settings.angle_rad
                and np.linalg.norm(V_rel[0:3]) <= settings.angular_velocity_rad_s
                and np.linalg.norm(V_rel[3:6]) <= settings.linear_velocity_m_s)


def grasp_wrench(settings: GripperSettings, R_WE: np.ndarray, p_WE: np.ndarray, R_WG: np.ndarray, p_WG: np.ndarray,
                 R_EG0: np.ndarray, p_EG0: np.ndarray, V_WE: np.ndarray,
                 V_WG: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F_G, p_WP): the closed joint's spatial force F_G = [t; f] on G's body, in W, applied at the point P (p_WP,
    in W); E's body gets -F_G at the same P. Inputs: the poses of E and G in W, X_EG0 recorded at closing, Drake's
    spatial velocities V_WE, V_WG ([w; v] of Eo and Go, in W).

    With G0 where G should be (X_WG0 = X_WE X_EG0), r = p_WGo - p_WG0o, theta the rotation vector of R_G0G (in W)
    and P = G0o + r / 2:  f = -k_t r - d_t u,  t = -k_r theta - d_r (w_WG - w_WE), where u is the velocity of G's
    body's point at P minus that of E's body's point at P. Both halves are exactly conservative or dissipative: the
    pair's power is -d(k_t |r|^2 / 2 + k_r |theta|^2 / 2)/dt - d_t |u|^2 - d_r |w_WG - w_WE|^2."""
    R_WG0 = R_WE @ R_EG0
    p_WG0 = p_WE + R_WE @ p_EG0
    r = p_WG - p_WG0
    p_WP = p_WG0 + 0.5 * r
    theta = R_WG0 @ rotation_vector(R_WG0.T @ R_WG)
    w_E, w_G = V_WE[0:3], V_WG[0:3]
    u = V_WG[3:6] + cross(w_G, p_WP - p_WG) - V_WE[3:6] - cross(w_E, p_WP - p_WE)
    F = np.empty(6)
    F[0:3] = -settings.k_r * theta - settings.d_r * (w_G - w_E)
    F[3:6] = -settings.k_t * r - settings.d_t * u
    return F, p_WP


def reduced_mass_and_inertia(mobility: np.ndarray) -> tuple[float, float]:
    """(mu, I): a conservative reduced mass [kg] and rotational inertia [kg m^2] of the grasp for `check_resolvable`
    and `load_bound`, from the 6x6 mobility of the relative motion at the joint, Mob = J_rel M^-1 J_rel^T (Drake
    order [angular; linear], in W; J_rel maps the generalized velocities to G's spatial velocity minus that of E's
    body's point at Go; systems.gripper.grasp_mobility computes it with Drake): mu = 1 / (2 lambda_max(Mob_vv)),
    I = 1 / (2 lambda_max(Mob_ww)). As Mob is positive semidefinite, Mob <= 2 blockdiag(Mob_ww, Mob_vv), so every
    undamped natural frequency of the linearized joint is at most max(sqrt(k_t / mu), sqrt(k_r / I)) however
    rotation and translation couple; and each of 1 / lambda_max is at least mu and I."""
    Mob = np.asarray(mobility, dtype=float)
    if Mob.shape != (6, 6) or not np.all(np.isfinite(Mob)):
        raise ValueError(f"mobility of shape {Mob.shape}: give the 6x6 matrix J_rel M^-1 J_rel^T (finite).")
    return (1.0 / (2.0 * np.linalg.eigvalsh(Mob[3:6, 3:6])[-1]), 1.0 / (2.0 * np.linalg.eigvalsh(Mob[0:3, 0:3])[-1]))


def largest_rate(stiffness: float, damping: float, mass: float) -> float:
    """The largest |lambda| [1/s] of mass s^2 + damping s + stiffness = 0: the natural frequency sqrt(k / m) up to
    critical damping, (d + sqrt(d^2 - 4 k m)) / (2 m) beyond it."""
    disc = damping * damping - 4.0 * stiffness * mass
    return (damping + math.sqrt(disc)) / (2.0 * mass) if disc > 0.0 else math.sqrt(stiffness / mass)


def check_resolvable(settings: GripperSettings, reduced_mass_kg: float, reduced_inertia_kg_m2: float,
                     step_s: float) -> None:
    """Raise GripperError unless the fixed step `step_s` resolves the joint: largest_rate(k, d, m) * step_s <=
    RK3_MAX_RATE_STEP for translation (k_t, d_t, reduced_mass_kg) and rotation (k_r, d_r, reduced_inertia_kg_m2),
    with conservative (small) reduced mass and inertia (`reduced_mass_and_inertia`)."""
    for name, k, d, m, unit in (("k_t", settings.k_t, settings.d_t, reduced_mass_kg, "N/m"),
                                ("k_r", settings.k_r, settings.d_r, reduced_inertia_kg_m2, "N m/rad")):
        if not (math.isfinite(m) and m > 0 and math.isfinite(step_s) and step_s > 0):
            raise ValueError(f"reduced mass/inertia {m!r} and step {step_s!r}: give positive finite numbers.")
        rate = largest_rate(k, d, m)
        if rate * step_s > RK3_MAX_RATE_STEP:
            raise GripperError(
                f"gripper {name} = {k:g} {unit} gives a rate of {rate:.4g} rad/s, which the {step_s * 1e3:g} ms step "
                f"cannot resolve (rate x step = {rate * step_s:.3g} > {RK3_MAX_RATE_STEP}); lower {name} (and its "
                f"damping) below {k * (RK3_MAX_RATE_STEP / (rate * step_s)) ** 2:.3g} {unit} or the step below "
                f"{RK3_MAX_RATE_STEP / rate * 1e3:.3g} ms.")


def load_bound(settings: GripperSettings, relative_energy_J: float, reduced_mass_kg: float,
               reduced_inertia_kg_m2: float) -> tuple[float, float]:
    """(|f| bound [N], |t| bound [N m]) of the closed joint while nothing else acts on the two bodies (no thrust,
    zero joint torques): |f| <= sqrt(2 T_rel (k_t + d_t^2 / mu)), |t| <= sqrt(2 T_rel (k_r + d_r^2 / I)).

    T_rel [J] is the kinetic energy at closing above the least the momentum allows, T - h^T M_sys^-1 h / 2 (M_sys
    the spatial inertia of all the bodies locked together, h their momentum, about one point): the least is that
    of the locked, rigid motion, which has no relative motion at the joint. The joint closes relaxed, so its
    potential U starts at 0; T + U never grows and the momentum is conserved, so U <= T_rel - T'_rel with
    T'_rel = T - T_min >= |u|^2 mu / 2 and |w_rel|^2 I / 2 (mu, I at most 1 / lambda_max of the mobility's blocks,
    `reduced_mass_and_inertia`). Then k_t |r| + d_t |u| <= sqrt(2 k_t U) + d_t sqrt(2 T'_rel / mu) and
    Cauchy-Schwarz gives the bound. For one reduced body closing at v0 (T_rel = mu v0^2 / 2) it is
    v0 sqrt(k_t mu + d_t^2): at the linear tolerance with the defaults and 300 kg, 28 N."""
    if not (math.isfinite(relative_energy_J) and relative_energy_J >= 0):
        raise ValueError(f"relative kinetic energy {relative_energy_J!r} J: give a finite number >= 0.")
    two_T = 2.0 * relative_energy_J
    return (math.sqrt(two_T * (settings.k_t + settings.d_t ** 2 / reduced_mass_kg)),
            math.sqrt(two_T * (settings.k_r + settings.d_r ** 2 / reduced_inertia_kg_m2)))
