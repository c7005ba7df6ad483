"""The roll mode of the comparison's loop: the loop delay of a sensor level in torque-hold samples, and the
prediction of ffdrake.sampled_loop (the EE roll behind a torque hold with a loop delay) for each level. The detuned
levels move the roll's pole to -200 1/s (continuous-time delay margin pi / (2 * 200 1/s) = 7.9 ms).
"""

from __future__ import annotations

from ffdrake.campaign.sensor_levels import SensorLevel
from ffdrake.sampled_loop import roll_loop_radius, sampling_stability_ratio
from ffdrake.scenario import initial_state, scenario_gains, scenario_robot_model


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
    sampled_loop.sampling_stability_ratio) and `roll_loop_radius` for the level's loop delay (None if unknown)."""
    model = scenario_robot_model(scenario)
    a = sampling_stability_ratio(model, initial_state(scenario, model).q, scenario_gains(scenario, model.r),
                                 scenario.control_rate_hz)
    d = loop_delay_samples(lv, scenario.control_rate_hz)
    return {"a": a, "loop_delay_samples": d, "radius": None if d is None else roll_loop_radius(a, d)}

