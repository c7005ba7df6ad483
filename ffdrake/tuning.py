"""Gains for a new robot: K, D and D_n of the momentum decoupling law (26), (29), (30) (and of the PD baseline (49),
which closes the same loop (31a) on the same M_e) from the robot's transformed inertia M_N (24a) at the start, a
closed-loop bandwidth w [rad/s] and a damping ratio zeta, within the sampling bound of the control rate; and a
bound sigma_0 of the region Q (32) from the sigma_min(Jhat_m) landscape near the start. Pure numeric functions,
numpy in, dataclasses out.

The rule (docs/tuning.md). Per group g (translation: M_e's 3x3 block on v_e [kg]; rotation: its 3x3 block on w_e
[kg m^2]), with m_g the largest eigenvalue of the block (its heaviest principal direction):

    K_g = w^2 m_g,    D_g = 2 zeta w m_g,    D_n = w lambda_max(M_n).

Along a principal direction of inertia m <= m_g the loop (31a) m x'' + D_g x' + K_g x = 0 has natural frequency
w sqrt(m_g / m) >= w and damping ratio zeta sqrt(m_g / m) >= zeta: no direction is softer or less damped than asked,
and every pole decays at least at the rate w min(zeta, 1 / (2 zeta)) (for zeta = 1: w in the heaviest direction,
between w / 2 and w in the others); the null-space loop (31b) m_n v_n' + D_n v_n = 0 decays at least at the rate w.
The price is the lightest direction's fast pole D_g / m_min, which is what the zero-order hold bounds:
sampled_loop.sampling_stability_ratio, dt * lambda_max(M_e^-1 D) (and of M_n^-1 D_n), is proportional to w, so a
bandwidth whose ratio at the control rate exceeds SAMPLING_RATIO_TARGET is lowered to the one that reaches it.

Velocity convention: the paper's (nu_e = [v_e; w_e], linear first, in E), as ffdrake.dynamics and Gains.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ffdrake import dynamics as dy
from ffdrake.analysis import sigma_min_at
from ffdrake.controllers import Gains
from ffdrake.sampled_loop import sampling_stability_ratio

# The paper's translational gains on its arm (K_t = 165 N/m on M_e's translational block at the start of Sec. VII)
# have sqrt(K_t / m) between the block's extreme eigenvalues' at this bandwidth: a servicing arm's pace.
DEFAULT_BANDWIDTH_RAD_S = 2.0  # rad/s
# Critical damping in the heaviest direction, overdamped in the others: no direction overshoots its target.
DEFAULT_DAMPING_RATIO = 1.0
# dt * lambda_max(M^-1 D) aimed at when the bandwidth must be lowered: the fastest damped mode behind the torque
# hold, w_k+1 = w_k - a w_k-d, stays stable with up to d = 2 samples of loop delay (sampled_loop.roll_loop_radius:
# the limit is a < 2 sin(pi / 10) = 0.62 there), half of the deadbeat a = 1 and below the scenario checks' warning.
SAMPLING_RATIO_TARGET = 0.5
# sigma_0 = SIGMA_0_FRACTION * min(sigma_min(q0), the SIGMA_PERCENTILE-th percentile of sigma_min over SIGMA_SAMPLES
# configurations drawn uniformly within +-SIGMA_SPREAD_DEG of q0 on every joint): the start and most of its
# neighbourhood, where the momentum's drift takes the arm, lie in Q with sigma_min ten times sigma_0 or more.
SIGMA_0_FRACTION = 0.1
SIGMA_PERCENTILE = 5.0  # %
SIGMA_SAMPLES = 128
SIGMA_SPREAD_DEG = 20.0  # deg


def check_bandwidth(bandwidth_rad_s: float) -> float:
    """A closed-loop bandwidth w [rad/s]: positive and finite (ValueError otherwise)."""
    w = float(bandwidth_rad_s)
    if not (math.isfinite(w) and w > 0):
        raise ValueError(f"bandwidth = {bandwidth_rad_s} rad/s: give a positive, finite closed-loop bandwidth.")
    return w


def check_damping_ratio(damping_ratio: float) -> float:
    """A damping ratio zeta: positive and finite (ValueError otherwise)."""
    z = float(damping_ratio)
    if not (math.isfinite(z) and z > 0):
        raise ValueError(f"damping ratio = {damping_ratio}: give a positive, finite damping ratio (1 = critical).")
    return z


def check_rate(rate_hz: float) -> float:
    """A control rate [Hz]: 0 (continuous, no sampling bound) or positive and finite (ValueError otherwise)."""
    f = float(rate_hz)
    if not (math.isfinite(f) and f >= 0):
        raise ValueError(f"control rate = {rate_hz} Hz: give 0 (continuous) or a positive rate.")
    return f


@dataclass(frozen=True)
class EffectiveInertia:
    """The eigenvalues (ascending) of M_e's translational block [kg], of its rotational block [kg m^2] and of M_n
    [kg m^2] (28): the effective inertias of the principal directions of each group."""

    translational: np.ndarray
    rotational: np.ndarray
    nullspace: np.ndarray

    @staticmethod
    def of(M_e: np.ndarray, M_n: np.ndarray) -> "EffectiveInertia":
        """From M_e (6x6, on nu_e = [v_e; w_e]) and M_n (r x r)."""
        M_e, M_n = np.asarray(M_e, dtype=float), np.asarray(M_n, dtype=float)
        if M_e.shape != (6, 6) or M_n.ndim != 2 or M_n.shape[0] != M_n.shape[1]:
            raise ValueError(f"M_e has shape {M_e.shape} and M_n {M_n.shape}; give M_e 6x6 and M_n square.")
        lam = [np.linalg.eigvalsh(0.5 * (B + B.T)) for B in (M_e[:3, :3], M_e[3:, 3:], M_n)]
        if min(x.min() for x in lam if x.size) <= 0:
            raise ValueError("M_e's blocks and M_n must be positive definite (Property 1); check the model.")
        return EffectiveInertia(*lam)


@dataclass(frozen=True)
class GroupGains:
    """Scalar gains per group, as a scenario's `gains:` holds them: K_t [N/m], K_r [N m/rad], D_t [N s/m],
    D_r [N m s/rad], D_n [N m s/rad]."""

    K_t: float
    K_r: float
    D_t: float
    D_r: float
    D_n: float

    def gains(self, r: int) -> Gains:
        """The 6x6 K, D and r x r D_n (Gains.diagonal)."""
        return Gains.diagonal(self.K_t, self.K_r, self.D_t, self.D_r, self.D_n, r)


def gains_for_bandwidth(inertia: EffectiveInertia, bandwidth_rad_s: float, damping_ratio: float) -> GroupGains:
    """K_g = w^2 m_g, D_g = 2 zeta w m_g with m_g the heaviest principal inertia of each group, D_n = w
    lambda_max(M_n) (1 N m s/rad times w when r = 0: unused)."""
    w, z = check_bandwidth(bandwidth_rad_s), check_damping_ratio(damping_ratio)
    m_t, m_r = inertia.translational.max(), inertia.rotational.max()
    m_n = inertia.nullspace.max() if inertia.nullspace.size else 1.0
    return GroupGains(K_t=float(w * w * m_t), K_r=float(w * w * m_r), D_t=float(2 * z * w * m_t),
                      D_r=float(2 * z * w * m_r), D_n=float(w * m_n))


@dataclass(frozen=True)
class GainProposal:
    """Gains proposed for a robot at q: `gains` at `bandwidth_rad_s` (the requested one, or lower to meet the
    sampling bound at `rate_hz`), `damping_ratio`, `inertia` at q, and dt * lambda_max(M^-1 D) (sampled_loop) at
    the requested bandwidth and at the one used (0 for continuous control)."""

    gains: GroupGains
    inertia: EffectiveInertia
    requested_bandwidth_rad_s: float
    bandwidth_rad_s: float
    damping_ratio: float
    rate_hz: float
    requested_sampling_ratio: float
    sampling_ratio: float

    @property
    def lowered(self) -> bool:
        """Whether the sampling bound lowered the bandwidth."""
        return self.bandwidth_rad_s < self.requested_bandwidth_rad_s


def propose_gains(model: dy.RobotModel, q: np.ndarray, bandwidth_rad_s: float = DEFAULT_BANDWIDTH_RAD_S,
                  damping_ratio: float = DEFAULT_DAMPING_RATIO, rate_hz: float = 0.0, *,
                  target_ratio: float = SAMPLING_RATIO_TARGET) -> GainProposal:
    """gains_for_bandwidth on M_e, M_n at q (zero velocity), with the bandwidth lowered, if the requested one gives
    dt * lambda_max(M^-1 D) above target_ratio at rate_hz, to the bandwidth that gives target_ratio (the ratio is
    proportional to the bandwidth). rate_hz = 0: continuous control, no bound."""
    w, z, f = check_bandwidth(bandwidth_rad_s), check_damping_ratio(damping_ratio), check_rate(rate_hz)
    if not 0 < target_ratio < 2:
        raise ValueError(f"target_ratio = {target_ratio}: give a ratio in (0, 2) (2: the hold diverges).")
    b = dy.evaluate(model, np.eye(3), np.zeros(3), np.asarray(q, dtype=float), np.zeros(6 + model.n)).blocks()
    inertia = EffectiveInertia.of(b["M_e"], b["M_n"])
    requested = gains_for_bandwidth(inertia, w, z)
    ratio = sampling_stability_ratio(model, q, requested.gains(model.r), f)
    used_w = w * target_ratio / ratio if ratio > target_ratio else w
    gains = gains_for_bandwidth(inertia, used_w, z) if used_w < w else requested
    return GainProposal(gains=gains, inertia=inertia, requested_bandwidth_rad_s=w, bandwidth_rad_s=used_w,
                        damping_ratio=z, rate_hz=f, requested_sampling_ratio=ratio,
                        sampling_ratio=sampling_stability_ratio(model, q, gains.gains(model.r), f))


@dataclass(frozen=True)
class Sigma0Proposal:
    """A bound sigma_0 of Q (32) for a start q0: sigma_min(Jhat_m(q0)), the `percentile`-th percentile of sigma_min
    over `samples` configurations within +-`spread_deg` of q0 (random generator seeded with `seed`), and sigma_0 =
    `fraction` times the smaller of the two."""

    sigma_min_q0: float
    sigma_min_percentile: float
    sigma_0: float
    percentile: float
    samples: int
    spread_deg: float
    fraction: float
    seed: int


def propose_sigma_0(model: dy.RobotModel, q0: np.ndarray, *, fraction: float = SIGMA_0_FRACTION,
                    percentile: float = SIGMA_PERCENTILE, samples: int = SIGMA_SAMPLES,
                    spread_deg: float = SIGMA_SPREAD_DEG, seed: int = 0) -> Sigma0Proposal:
    """sigma_0 from the sigma_min landscape near q0 [rad] (see Sigma0Proposal and SIGMA_0_FRACTION)."""
    if not (0 < fraction < 1 and 0 <= percentile <= 100 and samples >= 1 and spread_deg >= 0):
        raise ValueError(f"propose_sigma_0: give 0 < fraction < 1, 0 <= percentile <= 100, samples >= 1 and "
                         f"spread_deg >= 0 (got {fraction}, {percentile}, {samples}, {spread_deg}).")
    q0 = np.asarray(q0, dtype=float)
    s0 = sigma_min_at(model, q0)
    rng = np.random.default_rng(seed)
    dq = np.deg2rad(spread_deg) * rng.uniform(-1.0, 1.0, size=(samples, model.n))
    p = float(np.percentile([sigma_min_at(model, q0 + d) for d in dq], percentile))
    return Sigma0Proposal(sigma_min_q0=s0, sigma_min_percentile=p, sigma_0=fraction * min(s0, p),
                          percentile=percentile, samples=samples, spread_deg=spread_deg, fraction=fraction, seed=seed)
