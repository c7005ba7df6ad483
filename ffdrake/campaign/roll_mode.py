"""The roll mode of the comparison's loop: a first-order mode behind a torque hold with a loop delay.

With the paper's D_r = 20 N m s/rad on the last link's roll inertia (0.01 kg m^2) the fastest
closed-loop pole is at -D_r / I = -2000 1/s: the 2 kHz torque hold gives dt * lambda = 1.0 (deadbeat, stable,
`scenario.sampling_stability_ratio`). With d samples of loop delay, the roll rate follows w_k+1 = w_k - a w_k-d
(a = dt * lambda): stable for d = 0, marginal for d = 1 (|z| = sqrt(a) = 1) and unstable for d >= 2 (the largest
root of z^3 - z^2 + 1 has |z| = 1.15). So sensors sampled at the control rate already put the roll on the edge
and any transport delay makes every controller diverge within ~15 ms. The detuned levels move that pole to
-200 1/s (continuous-time delay margin pi / (2 * 200 1/s) = 7.9 ms).
"""

from __future__ import annotations

import numpy as np

from ffdrake.campaign.sensor_levels import SensorLevel


def roll_loop_radius(a: float, d: int) -> float:
    """The spectral radius of w_k+1 = w_k - a w_k-d: a first-order mode of the loop (the EE roll, a = dt * D_r / I)
    behind a torque hold of period dt with d samples of loop delay. < 1: stable; 1: marginal; > 1: diverges."""
    if d < 0 or not a >= 0:
        raise ValueError(f"roll_loop_radius: give a >= 0 and d >= 0 (got a = {a}, d = {d}).")
    c = np.zeros(d + 2)
    c[0], c[1] = 1.0, -1.0
    c[-1] += a
    return float(np.abs(np.roots(c)).max()) if len(c) > 1 else 0.0


def loop_delay_samples(lv: SensorLevel, control_rate_hz: float) -> int | None:
    """The loop delay of a level in torque-hold samples: 0 for continuous sensors; 1 + delay * rate for sensors
    sampled at the control rate (their hold and the torque hold update at the same instants, so the torque reads
    the previous sample); None otherwise (no such simple model)."""
    if not control_rate_hz:
        return None
    if not lv.sample_rate_hz:
        return 0 if not lv.delay_s else None
    if abs(lv.sample_rate_hz - control_rate_hz) > 1e-9 * control_rate_hz:
        return None
    return 1 + int(round(lv.delay_s * control_rate_hz))


def roll_prediction(scenario, lv: SensorLevel) -> dict:
    """{a, loop_delay_samples, radius}: a = dt * lambda_max(M_e^-1 D) of the scenario's gains at q(0) (the EE roll,
    scenario.sampling_stability_ratio) and `roll_loop_radius` for the level's loop delay (None if unknown)."""
    from ffdrake.scenario import initial_state, sampling_stability_ratio, scenario_gains, scenario_robot_model
    model = scenario_robot_model(scenario)
    a = sampling_stability_ratio(model, initial_state(scenario, model).q, scenario_gains(scenario, model.r),
                                 scenario.control_rate_hz)
    d = loop_delay_samples(lv, scenario.control_rate_hz)
    return {"a": a, "loop_delay_samples": d, "radius": None if d is None else roll_loop_radius(a, d)}

