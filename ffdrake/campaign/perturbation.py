"""Uncertain models for robustness campaigns (Section VII, Fig. 6): the controller and the estimator run on a
randomly perturbed model of the robot while the plant stays nominal.

`perturb_sdf`: from the nominal SDF text, for every body that has an <inertial> (the base included), in document
order, with u ~ U(-1, 1) drawn independently:

* mass: m' = m (1 + u_m U_mass)                                      (default U_mass = 0.10)
* principal moments: I_k' = I_k (1 + u_k U_inertia), k = 1, 2, 3    (default U_inertia = 0.40), about the
  nominal principal axes (for the diagonal inertias of the generated SDF: Table I's I_x, I_y, I_z as written in
  the SDF's <ixx>, <iyy>, <izz>). A draw of the three factors whose moments break the triangle inequality
  (I_a + I_b >= I_c for every ordering) is drawn again (all three), so every model is physically valid; this
  conditions the distribution of bodies near the limit: the rods of Table I (links 3-5) keep only 27-40 % of
  their draws (their two large factors come out correlated), link 7 (0.02 = 0.01 + 0.01, on the limit) about half.
* CoM ("40 % in the CoM"): the CoM offset is the position of the CoM in the body frame, i.e. from the body's
  inboard joint for a link (for Table I: along the link, at l_i / 2). It is scaled by one factor per body,
  c' = c (1 + u_c U_com) (default U_com = 0.40): each link's CoM moves along the link, between 0.3 l_i and 0.7 l_i.
  A scale factor does nothing for a body whose CoM is at its frame origin: the base (the paper's frame B is
  placed at the satellite's CoM, so the base CoM is the origin by definition) and link 7 (length 0). Those bodies
  get instead an additive offset with components U(-1, 1) * `com_abs_m`; `com_abs_m` = 0 by default (their CoM
  is then nominal, the literal reading of a relative uncertainty of a zero offset), a parameter for studies of
  an uncertain base CoM (`ffdrake montecarlo --com-abs-mm`).

The geometry (joint frames, axes, the EE frame) is not perturbed: only the inertial parameters the controller's
model is built from. Member k of a campaign draws from `member_seed(campaign seed, k)`.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Iterator, Sequence

import numpy as np

from ffdrake.errors import CampaignError
from ffdrake.models import model_path

# Bodies whose nominal CoM offset is below this are "at the frame origin" (a scale factor does nothing) [m].
ZERO_OFFSET_M = 1e-12


@dataclass(frozen=True)
class Uncertainty:
    """Relative uncertainty levels of a campaign (see the module docstring for what each means). Args:
        mass: half-width of the mass factor, m' = m (1 + mass * U(-1, 1)) [-], in [0, 1).
        inertia: half-width of the principal-moment factors [-], in [0, 1).
        com: half-width of the CoM-offset factor [-], in [0, 1].
        com_abs_m: half-width of the additive CoM offset of bodies whose nominal CoM is at their frame origin
            (the base, a zero-length link), per axis [m], >= 0.
        max_redraws: how many draws of a body's moment factors may break the triangle inequality before giving up.
    """

    mass: float = 0.10
    inertia: float = 0.40
    com: float = 0.40
    com_abs_m: float = 0.0
    max_redraws: int = 10_000

    def __post_init__(self) -> None:
        for key, hi, closed in (("mass", 1.0, False), ("inertia", 1.0, False), ("com", 1.0, True)):
            v = getattr(self, key)
            if not (math.isfinite(v) and v >= 0 and (v <= hi if closed else v < hi)):
                raise CampaignError(f"uncertainty '{key}' = {v}: give a fraction in [0, 1{']' if closed else ')'} "
                                    f"(0.4 = 40 %); a factor must stay positive.")
        if not (math.isfinite(self.com_abs_m) and self.com_abs_m >= 0):
            raise CampaignError(f"uncertainty 'com_abs_m' = {self.com_abs_m}: give a length >= 0 [m].")

    @staticmethod
    def zero() -> Uncertainty:
        """A perfect model (every factor exactly 1)."""
        return Uncertainty(0.0, 0.0, 0.0, 0.0)


@dataclass
class BodyFactors:
    """What one body of a perturbed model got. Args:
        mass: m' / m. moments: I_k' / I_k (principal, in the nominal principal order).
        com: c' / c of the CoM offset (1.0 for bodies with the CoM at the frame origin).
        com_shift_m: the additive CoM offset [m] (bodies with the CoM at the frame origin; else zeros).
        redraws: how many moment draws broke the triangle inequality and were drawn again.
    """

    mass: float
    moments: tuple[float, float, float]
    com: float
    com_shift_m: tuple[float, float, float]
    redraws: int = 0


@dataclass
class PerturbedModel:
    """A perturbed SDF and the factors it was made with (by body name, in document order)."""

    sdf: str
    factors: dict[str, BodyFactors]
    seed: int | None


@dataclass
class BodyInertial:
    """The inertial parameters of one body of an SDF, as written (CoM and inertia in the <inertial> frame)."""

    name: str
    mass: float
    com: np.ndarray  # the <inertial><pose> position in the body frame [m]
    inertia: np.ndarray  # 3x3 about the CoM, in the <inertial> frame [kg m^2]

    @property
    def principal_moments(self) -> np.ndarray:
        return principal_moments(self.inertia)


_INERTIA_KEYS = ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")


def _inertial_elements(root: ET.Element) -> Iterator[tuple[str, ET.Element]]:
    for link in root.iter("link"):
        inertial = link.find("inertial")
        if inertial is not None:
            yield link.get("name", "?"), inertial


def _read_inertial(name: str, inertial: ET.Element) -> BodyInertial:
    mass = float(inertial.findtext("mass", "1"))
    pose = inertial.findtext("pose", "0 0 0 0 0 0").split()
    com = np.array([float(x) for x in pose[:3]]) if pose else np.zeros(3)
    el = inertial.find("inertia")
    d = {k: float(el.findtext(k, "1" if k in ("ixx", "iyy", "izz") else "0")) if el is not None else
         (1.0 if k in ("ixx", "iyy", "izz") else 0.0) for k in _INERTIA_KEYS}
    inertia = np.array([[d["ixx"], d["ixy"], d["ixz"]], [d["ixy"], d["iyy"], d["iyz"]], [d["ixz"], d["iyz"], d["izz"]]])
    return BodyInertial(name, mass, com, inertia)


def read_inertials(sdf_text: str) -> list[BodyInertial]:
    """The inertial parameters of every body of an SDF with an <inertial> (document order)."""
    root = ET.fromstring(sdf_text)
    return [_read_inertial(name, el) for name, el in _inertial_elements(root)]


def principal_moments(inertia: np.ndarray) -> np.ndarray:
    """The principal moments of a 3x3 inertia: its diagonal if it is diagonal (in that order), else its
    eigenvalues (ascending)."""
    if not np.any(inertia - np.diag(np.diag(inertia))):
        return np.diag(inertia).copy()
    return np.linalg.eigvalsh(inertia)


def satisfies_triangle(moments: Sequence[float]) -> bool:
    """I_a + I_b >= I_c for every ordering, and all positive (a rigid body's principal moments)."""
    a, b, c = sorted(float(x) for x in moments)
    return a > 0 and a + b >= c


def _scaled_inertia(inertia: np.ndarray, f: np.ndarray) -> np.ndarray:
    if not np.any(inertia - np.diag(np.diag(inertia))):
        return np.diag(np.diag(inertia) * f)
    lam, R = np.linalg.eigh(inertia)
    return R @ np.diag(lam * f) @ R.T


def _f(x: float) -> str:
    return repr(float(x))


def member_seed(campaign_seed: int, index: int) -> int:
    """The seed of member `index` of a campaign: a 64-bit integer from SeedSequence(campaign_seed,
    spawn_key=(index,)) (independent streams, whatever the number of members or the order they run)."""
    if campaign_seed < 0 or index < 0:
        raise CampaignError(f"seeds and member indices must be >= 0 (got seed {campaign_seed}, member {index}).")
    ss = np.random.SeedSequence(int(campaign_seed), spawn_key=(int(index),))
    return int(ss.generate_state(1, dtype=np.uint64)[0])


def perturb_sdf(sdf_text: str, seed: int | np.random.Generator | None,
                uncertainty: Uncertainty = Uncertainty()) -> PerturbedModel:
    """A perturbed copy of an SDF model: every body's mass, principal moments and CoM offset scaled by random
    factors (see the module docstring), drawn from `seed` (an int, or a Generator to draw from). The draws are
    u ~ U(-1, 1) and factor = 1 + level * u, so a zero level gives exactly the nominal values, and two campaigns
    with the same seed and different levels draw the same u (common random numbers)."""
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    root = ET.fromstring(sdf_text)
    U = uncertainty
    factors: dict[str, BodyFactors] = {}
    for name, el in _inertial_elements(root):
        body = _read_inertial(name, el)
        fm = 1.0 + U.mass * rng.uniform(-1.0, 1.0)
        lam = principal_moments(body.inertia)
        for redraws in range(U.max_redraws + 1):
            fI = 1.0 + U.inertia * rng.uniform(-1.0, 1.0, size=3)
            if satisfies_triangle(lam * fI):
                break
        else:
            raise CampaignError(f"body {name}: {U.max_redraws} draws of its moment factors all broke the triangle "
                                f"inequality (moments {lam.tolist()}); lower the inertia uncertainty.")
        fc = 1.0 + U.com * rng.uniform(-1.0, 1.0)
        shift = U.com_abs_m * rng.uniform(-1.0, 1.0, size=3) + 0.0  # + 0.0: no -0.0 at zero level
        at_origin = float(np.linalg.norm(body.com)) < ZERO_OFFSET_M
        com = body.com + shift if at_origin else body.com * fc
        if at_origin:
            fc = 1.0
        else:
            shift = np.zeros(3)
        inertia = _scaled_inertia(body.inertia, fI)
        _write_inertial(el, body.mass * fm, com, inertia)
        factors[name] = BodyFactors(mass=float(fm), moments=tuple(float(x) for x in fI), com=float(fc),
                                    com_shift_m=tuple(float(x) for x in shift), redraws=redraws)
    header = ("<?xml version=\"1.0\"?>\n<!-- Perturbed by ffdrake.campaign.perturbation.perturb_sdf "
              f"(seed {seed if not isinstance(seed, np.random.Generator) else 'generator'}; uncertainty "
              f"mass {U.mass:g}, inertia {U.inertia:g}, com {U.com:g}, com_abs_m {U.com_abs_m:g}). -->\n")
    text = header + ET.tostring(root, encoding="unicode") + "\n"
    return PerturbedModel(sdf=text, factors=factors, seed=None if isinstance(seed, np.random.Generator) else seed)


def _write_inertial(el: ET.Element, mass: float, com: np.ndarray, inertia: np.ndarray) -> None:
    m = el.find("mass")
    if m is None:
        m = ET.SubElement(el, "mass")
    m.text = _f(mass)
    pose = el.find("pose")
    if pose is None:
        pose = ET.SubElement(el, "pose")
        pose.text = "0 0 0 0 0 0"
    rest = pose.text.split()[3:] or ["0", "0", "0"]
    pose.text = " ".join([_f(x) for x in com] + rest)
    ine = el.find("inertia")
    if ine is None:
        ine = ET.SubElement(el, "inertia")
    vals = dict(ixx=inertia[0, 0], iyy=inertia[1, 1], izz=inertia[2, 2], ixy=inertia[0, 1], ixz=inertia[0, 2],
                iyz=inertia[1, 2])
    for k in _INERTIA_KEYS:
        sub = ine.find(k)
        if sub is None:
            sub = ET.SubElement(ine, k)
        v = vals[k]
        sub.text = "0" if v == 0 and k in ("ixy", "ixz", "iyz") else _f(v)


def nominal_sdf(scenario) -> str:
    """The SDF text the campaign perturbs: the scenario's controller model if it names one, else its plant model."""
    path = model_path(scenario.controller_model or scenario.model)
    if path.suffix != ".sdf":
        raise CampaignError(f"model file {path}: the campaign perturbs SDF inertials; give the model as SDF.")
    return path.read_text()
