"""Stability of a sampled control loop: the damping behind a zero-order hold, and a first-order mode (the end
effector's roll) behind a torque hold with a loop delay. Pure numeric functions, numpy in, numpy out.

With the paper's D_r = 20 N m s/rad on the last link's roll inertia (0.01 kg m^2) the fastest closed-loop pole is
at -D_r / I = -2000 1/s: the 2 kHz torque hold gives dt * lambda = 1.0 (deadbeat, stable). With d samples of loop
delay, the roll rate follows w_k+1 = w_k - a w_k-d (a = dt * lambda): stable for d = 0, marginal for d = 1
(|z| = sqrt(a) = 1) and unstable for d >= 2 (the largest root of z^3 - z^2 + 1 has |z| = 1.15).
"""

from __future__ import annotations

import numpy as np

from ffdrake import dynamics as dy
from ffdrake.controllers import Gains


def sampling_stability_ratio(model: dy.RobotModel, q: np.ndarray, gains: Gains, rate_hz: float) -> float:
    """dt * lambda_max(M_e^{-1} D) (and of M_n^{-1} D_n): a zero-order hold of the damping term is unstable when
    this reaches 2 (an explicit Euler step of the fastest damped mode). At q, zero velocity; 0 for continuous
    control (rate_hz = 0)."""
    if rate_hz <= 0:
        return 0.0
    t = dy.evaluate(model, np.eye(3), np.zeros(3), q, np.zeros(6 + model.n))
    b = t.blocks()
    lam = np.linalg.eigvals(np.linalg.solve(b["M_e"], gains.D)).real.max()
    if model.r:
        lam = max(lam, np.linalg.eigvals(np.linalg.solve(b["M_n"], gains.D_n)).real.max())
    return float(lam / rate_hz)


def roll_loop_radius(a: float, d: int) -> float:
    """The spectral radius of w_k+1 = w_k - a w_k-d: a first-order mode of the loop (the EE roll, a = dt * D_r / I)
    behind a torque hold of period dt with d samples of loop delay. < 1: stable; 1: marginal; > 1: diverges."""
    if d < 0 or not a >= 0:
        raise ValueError(f"roll_loop_radius: give a >= 0 and d >= 0 (got a = {a}, d = {d}).")
    c = np.zeros(d + 2)
    c[0], c[1] = 1.0, -1.0
    c[-1] += a
    return float(np.abs(np.roots(c)).max())
