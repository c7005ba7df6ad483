"""Uncertain models for robustness campaigns (Section VII, Fig. 6): the controller and the estimator run on a
randomly perturbed model of the robot while the plant stays nominal.

A campaign member's model (`perturbed_robot_model`): the controller's plant with the inertia parameters of its
bodies of nonzero mass (the base included; `robot_bodies`) perturbed in a context (`perturb_inertias`), in plant
body order, whatever the model's format (SDF, URDF with package:// meshes). `perturb_sdf` draws the same from an
SDF text, for every link that has an <inertial>, in document order (the capture campaign's plant target). Per body
(`perturb_body`), with u ~ U(-1, 1) drawn independently:

* mass: m' = m (1 + u_m U_mass)                                      (default U_mass = 0.10)
* principal moments: I_k' = I_k (1 + u_k U_inertia), k = 1, 2, 3    (default U_inertia = 0.40), about the
  nominal principal axes, in the order of the frame the model writes the inertia in (`inertia_frames`; for the
  diagonal inertias of the generated SDF: Table I's I_x, I_y, I_z as written in the SDF's <ixx>, <iyy>, <izz>).
  A draw of the three factors whose moments break the triangle inequality (I_a + I_b >= I_c for every ordering)
  is drawn again (all three), so every model is physically valid; this conditions the distribution of bodies near
  the limit: the rods of Table I (links 3-5) keep only 27-40 % of their draws (their two large factors come out
  correlated), link 7 (0.02 = 0.01 + 0.01, on the limit) about half.
* CoM ("40 % in the CoM"): the CoM offset is the position of the CoM in the body frame, i.e. from the body's
  inboard joint for a link (for Table I: along the link, at l_i / 2). It is scaled by one factor per body,
  c' = c (1 + u_c U_com) (default U_com = 0.40): each link's CoM moves along the link, between 0.3 l_i and 0.7 l_i.
  A scale factor does nothing for a body whose CoM is at its frame origin: the base (the paper's frame B is
  placed at the satellite's CoM, so the base CoM is the origin by definition) and link 7 (length 0). Those bodies
  get instead an additive offset with components U(-1, 1) * `com_abs_m`; `com_abs_m` = 0 by default (their CoM
  is then nominal, the literal reading of a relative uncertainty of a zero offset), a parameter for studies of
  an uncertain base CoM (`ffdrake montecarlo --com-abs-mm`).

The geometry (joint frames, axes, the EE frame, the meshes) is not perturbed: only the inertial parameters the
controller's model is built from; the plant and its model stay nominal. Member k of a campaign draws from
`member_seed(campaign seed, k)`.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Iterator, Mapping, Sequence

import numpy as np
from pydrake.math import RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RigidBody, RotationalInertia, SpatialInertia
from pydrake.systems.framework import Context

from ffdrake.dynamics import RobotModel
from ffdrake.errors import CampaignError
from ffdrake.plant import FreeFloatingPlant
from ffdrake.scenario.schema import Scenario
from ffdrake.scenario.start import scenario_plant, scenario_robot_model

# Bodies whose nominal CoM offset is below this are "at the frame origin" (a scale factor does nothing) [m].
ZERO_OFFSET_M = 1e-12
# Round-off allowed in an inertia read back from the plant (rotated into B and back: 1e-16) [-]: an inertia is
# diagonal when its off-diagonal entries are within this fraction of its largest moment, and moments within it of
# the triangle inequality's limit satisfy it.
ROUND_OFF_REL = 1e-12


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
class PerturbedSdf:
    """A perturbed SDF text and the factors it was made with (by body name, in document order)."""

    sdf: str
    factors: dict[str, BodyFactors]
    seed: int | None


@dataclass
class PerturbedModel:
    """A perturbed numeric model of a robot (ffdrake.dynamics.RobotModel) and the factors it was made with (by body
    name, in plant body order)."""

    model: RobotModel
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


def _is_diagonal(inertia: np.ndarray) -> bool:
    off = np.abs(inertia - np.diag(np.diag(inertia)))
    return bool(np.all(off <= ROUND_OFF_REL * np.abs(np.diag(inertia)).max()))


def principal_moments(inertia: np.ndarray) -> np.ndarray:
    """The principal moments of a 3x3 inertia: its diagonal if it is diagonal (off-diagonal entries within
    ROUND_OFF_REL of the largest moment; in that order), else its eigenvalues (ascending)."""
    if _is_diagonal(inertia):
        return np.diag(inertia).copy()
    return np.linalg.eigvalsh(inertia)


def satisfies_triangle(moments: Sequence[float]) -> bool:
    """I_a + I_b >= I_c for every ordering (to ROUND_OFF_REL of I_c: a body on the limit, a rod or a flat plate,
    stays valid through round-off), and all positive (a rigid body's principal moments)."""
    a, b, c = sorted(float(x) for x in moments)
    return a > 0 and a + b >= c * (1.0 - ROUND_OFF_REL)


def _scaled_inertia(inertia: np.ndarray, f: np.ndarray) -> np.ndarray:
    if _is_diagonal(inertia):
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


def _generator(seed: int | np.random.Generator | None) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


def perturb_body(rng: np.random.Generator, name: str, mass: float, com: np.ndarray, inertia: np.ndarray,
                 uncertainty: Uncertainty) -> tuple[BodyFactors, float, np.ndarray, np.ndarray]:
    """One body's draw (module docstring), in this order from `rng`: the mass factor, the three moment factors
    (again while they break the triangle inequality), the CoM factor, the additive CoM offset (3). `com`: the CoM
    in the body frame [m]; `inertia`: about the CoM in the frame the moments are taken in [kg m^2]. Returns the
    factors and the perturbed (mass, com, inertia), the inertia in the same frame."""
    U = uncertainty
    fm = 1.0 + U.mass * rng.uniform(-1.0, 1.0)
    lam = principal_moments(inertia)
    for redraws in range(U.max_redraws + 1):
        fI = 1.0 + U.inertia * rng.uniform(-1.0, 1.0, size=3)
        if satisfies_triangle(lam * fI):
            break
    else:
        raise CampaignError(f"body {name}: {U.max_redraws} draws of its moment factors all broke the triangle "
                            f"inequality (moments {lam.tolist()}); lower the inertia uncertainty.")
    fc = 1.0 + U.com * rng.uniform(-1.0, 1.0)
    shift = U.com_abs_m * rng.uniform(-1.0, 1.0, size=3) + 0.0  # + 0.0: no -0.0 at zero level
    at_origin = float(np.linalg.norm(com)) < ZERO_OFFSET_M
    new_com = com + shift if at_origin else com * fc
    if at_origin:
        fc = 1.0
    else:
        shift = np.zeros(3)
    factors = BodyFactors(mass=float(fm), moments=tuple(float(x) for x in fI), com=float(fc),
                          com_shift_m=tuple(float(x) for x in shift), redraws=redraws)
    return factors, mass * fm, new_com, _scaled_inertia(inertia, fI)


def perturb_sdf(sdf_text: str, seed: int | np.random.Generator | None,
                uncertainty: Uncertainty = Uncertainty()) -> PerturbedSdf:
    """A perturbed copy of an SDF model: every body's mass, principal moments and CoM offset scaled by random
    factors (`perturb_body`, see the module docstring), drawn from `seed` (an int, or a Generator to draw from).
    The draws are u ~ U(-1, 1) and factor = 1 + level * u, so a zero level gives exactly the nominal values, and two
    campaigns with the same seed and different levels draw the same u (common random numbers)."""
    rng = _generator(seed)
    root = ET.fromstring(sdf_text)
    U = uncertainty
    factors: dict[str, BodyFactors] = {}
    for name, el in _inertial_elements(root):
        body = _read_inertial(name, el)
        factors[name], mass, com, inertia = perturb_body(rng, name, body.mass, body.com, body.inertia, U)
        _write_inertial(el, mass, com, inertia)
    header = ("<?xml version=\"1.0\"?>\n<!-- Perturbed by ffdrake.campaign.perturbation.perturb_sdf "
              f"(seed {seed if not isinstance(seed, np.random.Generator) else 'generator'}; uncertainty "
              f"mass {U.mass:g}, inertia {U.inertia:g}, com {U.com:g}, com_abs_m {U.com_abs_m:g}). -->\n")
    text = header + ET.tostring(root, encoding="unicode") + "\n"
    return PerturbedSdf(sdf=text, factors=factors, seed=None if isinstance(seed, np.random.Generator) else seed)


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


def robot_bodies(ffp: FreeFloatingPlant) -> list[RigidBody]:
    """The robot's bodies a campaign perturbs: its bodies of nonzero mass, in plant body order (for an SDF or a
    URDF, the document order of its links). A URDF's massless links (frames written as links: `tool0`, `flange`)
    have no inertia to perturb and are left out."""
    plant = ffp.plant
    return [b for b in (plant.get_body(bi) for i in ffp.instances for bi in plant.GetBodyIndices(i))
            if b.default_mass() > 0]


def inertia_frames(model_text: str) -> dict[str, np.ndarray]:
    """R_BI by link name: the orientation in its body frame B of the frame I in which a model's text writes a body's
    inertia (SDF: the <inertial><pose> roll, pitch, yaw; URDF: the <inertial><origin rpy>). The plant keeps only the
    inertia in B; the principal moments' order, to which the draws are assigned (module docstring), is I's. Links
    without an inertial frame, or whose frame is not given as roll, pitch, yaw in the link's frame, are left out
    (their moments are taken in B), and so is all of a text that is neither SDF nor URDF."""
    try:
        root = ET.fromstring(model_text)
    except ET.ParseError:
        return {}
    urdf = root.tag == "robot"
    out = {}
    for link in root.iter("link"):
        inertial = link.find("inertial")
        pose = None if inertial is None else inertial.find("origin" if urdf else "pose")
        if pose is None:
            continue
        if urdf:
            rpy = [float(x) for x in pose.get("rpy", "0 0 0").split()]
        else:
            if pose.get("relative_to", link.get("name")) != link.get("name") or \
                    pose.get("rotation_format", "euler_rpy") != "euler_rpy":
                continue
            rpy = [float(x) for x in (pose.text or "").split()[3:6]] or [0.0, 0.0, 0.0]
            if pose.get("degrees", "false").strip().lower() in ("true", "1"):
                rpy = list(np.deg2rad(rpy))
        if len(rpy) == 3:
            out[link.get("name", "?")] = RollPitchYaw(rpy).ToRotationMatrix().matrix()
    return out


def perturb_inertias(plant: MultibodyPlant, context: Context, bodies: Sequence[RigidBody],
                     seed: int | np.random.Generator | None, uncertainty: Uncertainty = Uncertainty(), *,
                     frames: Mapping[str, np.ndarray] | None = None) -> dict[str, BodyFactors]:
    """Perturb the inertia parameters of `bodies` in `context` (a context of `plant`), in their order, as
    `perturb_sdf` perturbs an SDF's <inertial>s (`perturb_body`, the same draws from the same seed): each body's
    SpatialInertia is read from the context (mass, CoM p_BoBcm_B, rotational inertia about the CoM in B, taken in
    the frame I of `frames[name]`, R_BI, default B, so that its moments come in the order the model wrote them),
    perturbed, and written back (RigidBody.SetSpatialInertiaInBodyFrame). The plant is not changed. Returns the
    factors by body name; a name given twice is refused."""
    rng = _generator(seed)
    frames = frames or {}
    factors: dict[str, BodyFactors] = {}
    for body in bodies:
        name = body.name()
        if name in factors:
            raise CampaignError(f"two bodies are named '{name}': the factors are kept by body name; rename one.")
        M = body.CalcSpatialInertiaInBodyFrame(context)
        com = np.asarray(M.get_com())
        I_B = M.Shift(com).CalcRotationalInertia().CopyToFullMatrix3()
        R_BI = frames.get(name, np.eye(3))
        I_I = R_BI.T @ I_B @ R_BI
        factors[name], mass, new_com, new_I_I = perturb_body(rng, name, float(M.get_mass()), com,
                                                             0.5 * (I_I + I_I.T), uncertainty)
        I_B = R_BI @ new_I_I @ R_BI.T
        body.SetSpatialInertiaInBodyFrame(context, SpatialInertia.MakeFromCentralInertia(
            mass, new_com, RotationalInertia(*np.diag(I_B), I_B[0, 1], I_B[0, 2], I_B[1, 2])))
    return factors


def perturbed_robot_model(scenario: Scenario, seed: int | np.random.Generator | None,
                          uncertainty: Uncertainty = Uncertainty()) -> PerturbedModel:
    """The controller's and estimator's numeric model of a campaign member: the scenario's controller model (its
    controller_model, else its model; scenario.start.scenario_plant, shared and not changed) with the inertias of
    its `robot_bodies` perturbed in a context of its own (`perturb_inertias`, from `seed`). Geometry, meshes and
    the EE frame are the model's."""
    ffp = scenario_plant(scenario, "controller")
    context = ffp.plant.CreateDefaultContext()
    factors = perturb_inertias(ffp.plant, context, robot_bodies(ffp), seed, uncertainty,
                               frames=inertia_frames(ffp.model_text))
    return PerturbedModel(model=scenario_robot_model(scenario, "controller", context=context), factors=factors,
                          seed=None if isinstance(seed, np.random.Generator) else seed)
