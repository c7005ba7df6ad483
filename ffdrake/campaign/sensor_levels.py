"""The sensor levels of the controller comparison (`ffdrake.campaign.compare`): one sensor condition (sampling,
transport delay, noise, and optionally detuned rotational gains) each; a case is one controller at one level
(`Case`), its members' sensor noise seeded by `noise_seed`.

The levels of `default_levels` (names are folder names):

* `ideal`: continuous, exact measurements (the paper's Sec. VII), with all the uncertain models.
* `sampled`: camera and joint sensors sampled at 2 kHz (zero-order holds) with no transport delay. A sensor
  hold and the 2 kHz torque hold update at the same instants, so the torque held over [t_k, t_k+1) is computed
  from the measurement of t_k-1: one sample (0.5 ms) of loop delay.
* `delay_0.5ms`, `delay_1ms`, `delay_2ms`: the same plus a transport delay.
* `noise_1e-05m`, `noise_1e-04m`, `noise_1e-03m`: continuous, undelayed sensors with white noise drawn at 2 kHz
  (held 0.5 ms), the levels of `noise_config`; this separates the noise from the sampling delay.
* `sampled_noise_1e-05m`, `sampled_noise_1e-04m`: noise on sensors sampled at 2 kHz (what a real loop has).
* `detuned_*`: the rotational gains K_r and D_r divided by 10 (K_r / D_r, the slow rotational time constant of
  ~1 s, unchanged), ideal, sampled and with transport delays up to 5 ms (see `ffdrake.campaign.roll_mode`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ffdrake.campaign import records
from ffdrake.errors import CampaignError
from ffdrake.scenario import GainsConfig

SENSOR_RATE_HZ = 2000.0  # Hz: the sensors' sample rate (the paper's control rate)
DETUNE = 0.1  # the detuned levels' factor on K_r and D_r

# Noise of a level, relative to its camera position noise sigma_p [m] (see `noise_config`).
ANGLE_PER_M = 10.0  # rad/m: angle noise = sigma_p / 0.1 m (target features 0.1 m apart)
RATE_PER_S = 30.0  # 1/s: velocity noise = 30 * position noise (a ~30 Hz second-order filtered derivative at 2 kHz)
JOINT_RAD_PER_M = 1.0  # rad/m: encoder noise = sigma_p / 1 m (the same EE error over a 1 m arm)
NOMINAL_NOISE_KEY = 2 ** 31  # the spawn key of the nominal response's noise seed


@dataclass(frozen=True)
class SensorLevel:
    """One sensor condition of the comparison. Args:
        name: folder name. family: the axis it belongs to (for the table and the findings), in order within it.
        camera, joint_sensors: overrides of the scenario's CameraConfig / JointSensorConfig fields.
        gains: overrides of GainsConfig fields ({} = the scenario's). members: uncertain models run at this level
            (None = all of the comparison's n; else at most this many). reference: the level whose nominal
            response this level's nominal is compared with (its "deviation from ideal").
        noise_m: the camera position noise [m]. delay_s: the transport delay [s]. sample_rate_hz: 0 = continuous.
    """

    name: str
    family: str
    camera: dict = field(default_factory=dict)
    joint_sensors: dict = field(default_factory=dict)
    gains: dict = field(default_factory=dict)
    members: int | None = None
    reference: str = "ideal"
    noise_m: float = 0.0
    delay_s: float = 0.0
    sample_rate_hz: float = 0.0

    def describe(self) -> str:
        parts = ["continuous sensors" if not self.sample_rate_hz else f"sensors at {self.sample_rate_hz:g} Hz"]
        if self.delay_s:
            parts.append(f"delay {self.delay_s * 1e3:g} ms")
        if self.noise_m:
            parts.append(f"noise {self.noise_m:g} m")
        if self.gains:
            parts.append(", ".join(f"{k} = {v:g}" for k, v in self.gains.items()))
        return ", ".join(parts)


def noise_config(sigma_p: float, *, rate_hz: float = 0.0, period_s: float = 1.0 / SENSOR_RATE_HZ,
                 delay_s: float = 0.0) -> tuple[dict, dict]:
    """(camera, joint_sensors) overrides for camera position noise sigma_p [m]: angle sigma_p * ANGLE_PER_M [rad],
    linear velocity sigma_p * RATE_PER_S [m/s], angular velocity (angle noise) * RATE_PER_S [rad/s]; encoders
    sigma_p * JOINT_RAD_PER_M [rad], joint rates that * RATE_PER_S [rad/s]. Sampled at rate_hz (0: continuous, the
    noise drawn every period_s), with a transport delay delay_s."""
    ang = sigma_p * ANGLE_PER_M
    q = sigma_p * JOINT_RAD_PER_M
    timing = {"sample_rate_hz": rate_hz, "delay_s": delay_s, "period": period_s}
    camera = {"position": sigma_p, "angle": ang, "linear_velocity": sigma_p * RATE_PER_S,
              "angular_velocity": ang * RATE_PER_S, **timing}
    joints = {"q": q, "qdot": q * RATE_PER_S, **timing}
    return camera, joints


def level(name: str, family: str, *, noise_m: float = 0.0, rate_hz: float = 0.0, delay_s: float = 0.0,
          gains: dict | None = None, members: int | None = None, reference: str = "ideal") -> SensorLevel:
    cam, js = noise_config(noise_m, rate_hz=rate_hz, delay_s=delay_s)
    return SensorLevel(name, family, cam, js, dict(gains or {}), members, reference, noise_m, delay_s, rate_hz)


def default_levels(*, noise_members: int = 2, sampled_members: int = 4, delay_members: int = 2,
                   gains=None) -> list[SensorLevel]:
    """The levels of the full comparison (see the module docstring). `gains` (a GainsConfig, default the
    paper's) sets the detuned levels' K_r, D_r (DETUNE times its own)."""
    g = gains or GainsConfig()
    detuned = {"K_r": g.K_r * DETUNE, "D_r": g.D_r * DETUNE}
    r = SENSOR_RATE_HZ
    out = [level("ideal", "uncertainty", members=None),
           level("sampled", "sampling and delay", rate_hz=r, members=sampled_members)]
    out += [level(f"delay_{d * 1e3:g}ms", "sampling and delay", rate_hz=r, delay_s=d, members=delay_members)
            for d in (0.5e-3, 1e-3, 2e-3)]
    out += [level(f"noise_{s:.0e}m", "noise", noise_m=s, members=noise_members) for s in (1e-5, 1e-4, 1e-3)]
    out += [level(f"sampled_noise_{s:.0e}m", "noise, sampled", noise_m=s, rate_hz=r, members=0)
            for s in (1e-5, 1e-4)]
    out += [level("detuned_ideal", "detuned: sampling and delay", gains=detuned, members=0,
                  reference="detuned_ideal"),
            level("detuned_sampled", "detuned: sampling and delay", rate_hz=r, gains=detuned, members=0,
                  reference="detuned_ideal")]
    out += [level(f"detuned_delay_{d * 1e3:g}ms", "detuned: sampling and delay", rate_hz=r, delay_s=d,
                  gains=detuned, members=0, reference="detuned_ideal") for d in (0.5e-3, 1e-3, 2e-3, 5e-3)]
    return out


def quick_levels() -> list[SensorLevel]:
    """A reduced set (`ffdrake compare --quick`, tests): ideal, sampled, one delay, one noise level."""
    r = SENSOR_RATE_HZ
    return [level("ideal", "uncertainty"), level("sampled", "sampling and delay", rate_hz=r),
            level("delay_1ms", "sampling and delay", rate_hz=r, delay_s=1e-3),
            level("noise_1e-04m", "noise", noise_m=1e-4)]


def select_levels(levels: Sequence[SensorLevel], names: Sequence[str] | None) -> list[SensorLevel]:
    """The levels named (all if None), refusing unknown names; a reference level is added when missing."""
    if not names:
        return list(levels)
    by = {lv.name: lv for lv in levels}
    bad = [x for x in names if x not in by]
    if bad:
        raise CampaignError(f"unknown level(s) {bad}; choose from {list(by)}.")
    keep = set(names) | {by[x].reference for x in names if by[x].reference in by}
    return [lv for lv in levels if lv.name in keep]


# ---------------------------------------------------------------------------------------------------------------
# A case of the comparison: one controller at one level, its members' noise seeds.


def noise_seed(campaign_seed: int, index: int) -> int:
    """The sensor-noise seed of member `index` (-1: the nominal response): 31 bits of
    SeedSequence(campaign_seed, spawn_key=(index, 1)), independent of member_seed's stream (spawn key (index,))."""
    if campaign_seed < 0:
        raise CampaignError(f"seed {campaign_seed}: give a seed >= 0.")
    key = int(index) if index >= 0 else NOMINAL_NOISE_KEY
    ss = np.random.SeedSequence(int(campaign_seed), spawn_key=(key, 1))
    return int(ss.generate_state(1, dtype=np.uint32)[0] >> 1)


@dataclass
class Case:
    """One controller at one level: a campaign in OUT/cases/LEVEL/CONTROLLER."""

    controller: str
    level: SensorLevel
    campaign: records.Campaign

    @property
    def key(self) -> tuple[str, str]:
        return self.level.name, self.controller

    def tasks(self) -> list[records.MemberTask]:
        """The campaign's tasks, each with its own noise seed in its scenario."""
        c = self.campaign
        return [dataclasses.replace(t, scenario=dataclasses.replace(t.scenario, seed=noise_seed(c.seed, t.index)))
                for t in c.tasks()]
