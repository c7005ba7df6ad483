"""The robot of Table I as SDFormat, and generated serial chains.

The paper gives lengths, masses and principal inertias (Table I) but no joint axes or mounting. The assumptions
made here, written into every generated SDF as comments:

* Link frames: link i's frame sits on joint i; the link extends along its local +z by its length l_i, so at
  q = 0 the arm is a straight line along the first link's z axis.
* Joints: a DLR-LWR-like alternating chain, odd joints about z (roll, along the link), even joints about y (pitch).
* Inertia: the CoM of each link is at mid-length on its z axis; Table I's principal moments (I_x, I_y, I_z) are
  taken in a principal frame whose y axis lies along the link (the table's smallest moment of the long links is
  I_y), i.e. the inertial frame is the link frame rotated by +90 deg about x.
* The base is a cube of side 1.17 m with its frame at its CoM (the paper's frame B).
* The mount: joint 1 sits on the base's +y face, offset along x and z (MOUNT below), its axis along base +y, turned
  about that axis by MOUNT_YAW. This mount was fitted so that the paper's initial base twist gives the paper's
  momentum (docs/robot-model.md, the momentum check).
* Joint limits as on the DLR LWR: +-170 deg for roll joints, +-120 deg for pitch joints (not enforced by the plant).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from ffdrake.errors import ModelError

# The packaged models live in models/sdf of the source tree, which pyproject.toml installs as the package
# ffdrake.sdf: every install (a wheel's, an editable one) finds them there through importlib.resources.
PACKAGED_MODELS = "ffdrake.sdf"
# Where write_models writes in a source checkout (the generator's output, committed); never read at run time.
MODELS_DIR = Path(__file__).resolve().parent.parent / "models" / "sdf"
# The model files Drake's parser reads, by suffix: SDFormat, URDF and model directives (.dmd.yaml, or any .yaml
# whose top level is `directives:`), with their names as said to the user.
MODEL_FORMATS = ((".sdf", "SDF (.sdf)"), (".urdf", "URDF (.urdf)"), (".yaml", "model directives (.dmd.yaml)"))
MODEL_SUFFIXES = tuple(suffix for suffix, _ in MODEL_FORMATS)


@dataclass(frozen=True)
class Link:
    """One row of Table I. Args: length [m], mass [kg], principal moments (I_x, I_y, I_z) [kg m^2]."""

    length: float
    mass: float
    moments: tuple[float, float, float]


BASE_SIDE = 1.17  # m
BASE_MASS = 375.0  # kg
BASE_MOMENTS = (165.0, 280.0, 250.0)  # kg m^2
TABLE_I_LINKS = (
    Link(0.17, 5.1, (0.03, 0.03, 0.03)),
    Link(1.3, 18.8, (1.65, 0.64, 1.65)),
    Link(0.17, 8.9, (0.15, 0.03, 0.14)),
    Link(1.3, 12.0, (0.25, 0.03, 0.25)),
    Link(0.17, 11.7, (0.26, 0.03, 0.26)),
    Link(0.1, 5.5, (0.02, 0.02, 0.03)),
    Link(0.0, 4.7, (0.02, 0.01, 0.01)),
)
ROLL_LIMIT_DEG = 170.0
PITCH_LIMIT_DEG = 120.0
# Mount of joint 1 on the base's +y face: offset [m] in base x and z, and the turn [deg] about the arm axis.
MOUNT_X = 0.5
MOUNT_Z = -0.35
MOUNT_YAW_DEG = 180.0
EE_FRAME = "ee"


@dataclass
class ChainSpec:
    """A free-floating serial chain. Args:
        links: the links, joint i driving link i.
        axes: "z" or "y" per joint.
        welded: indices of joints replaced by welds (the links stay, rigidly attached).
        mount_xyz: joint 1's position in the base frame [m].
        mount_yaw_deg: turn of joint 1's frame about the arm axis (base +y) [deg].
        name: the model name.
    """

    links: tuple[Link, ...] = TABLE_I_LINKS
    axes: tuple[str, ...] = ("z", "y", "z", "y", "z", "y", "z")
    welded: tuple[int, ...] = ()
    mount_xyz: tuple[float, float, float] = (MOUNT_X, BASE_SIDE / 2, MOUNT_Z)
    mount_yaw_deg: float = MOUNT_YAW_DEG
    name: str = "free_floating_7dof"
    base_mass: float = BASE_MASS
    base_moments: tuple[float, float, float] = BASE_MOMENTS
    base_com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    com_fractions: tuple[float, ...] = field(default=())

    def __post_init__(self) -> None:
        if len(self.axes) != len(self.links):
            raise ValueError(f"ChainSpec: {len(self.axes)} axes for {len(self.links)} links; give one per link.")
        if not self.com_fractions:
            self.com_fractions = tuple(0.5 for _ in self.links)


def _inertia_xml(mass: float, moments, pose: str, indent: str) -> str:
    ixx, iyy, izz = moments
    return (
        f"{indent}<inertial>\n"
        f"{indent}  <pose>{pose}</pose>\n"
        f"{indent}  <mass>{_f(mass)}</mass>\n"
        f"{indent}  <inertia><ixx>{_f(ixx)}</ixx><iyy>{_f(iyy)}</iyy><izz>{_f(izz)}</izz>"
        f"<ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>\n"
        f"{indent}</inertial>\n"
    )


def chain_sdf(spec: ChainSpec) -> str:
    """SDFormat 1.9 text of a free-floating chain (see the module docstring for the assumptions)."""
    s = BASE_SIDE
    out = [
        '<?xml version="1.0"?>',
        "<!-- Generated by ffdrake.models.chain_sdf: edit the generator, not this file. -->",
        "<!-- Assumptions (paper Table I gives no axes or mount):",
        "     link i's frame sits on joint i and the link extends along its +z by l_i;",
        "     joint axes: " + ", ".join(f"{i + 1}:{a}" for i, a in enumerate(spec.axes))
        + (f"; welded: {[w + 1 for w in spec.welded]}" if spec.welded else ""),
        "     CoM at mid-length; Table I moments (Ix, Iy, Iz) in a frame whose y lies along the link;",
        f"     base: cube of side {s} m, frame at its CoM; mount of joint 1 on the +y face at"
        f" {list(spec.mount_xyz)} m, axis along base +y, turned {spec.mount_yaw_deg} deg about it;",
        f"     joint limits: roll (z) +-{ROLL_LIMIT_DEG} deg, pitch (y) +-{PITCH_LIMIT_DEG} deg (not enforced). -->",
        '<sdf version="1.9">',
        f'  <model name="{spec.name}">',
        '    <link name="base">',
        _inertia_xml(spec.base_mass, spec.base_moments, " ".join(map(_f, spec.base_com)) + " 0 0 0", "      ")
        .rstrip("\n"),
        f'      <visual name="base_visual"><geometry><box><size>{s} {s} {s}</size></box></geometry>'
        "<material><diffuse>0.8 0.7 0.3 1</diffuse></material></visual>",
        "    </link>",
    ]
    yaw = math.radians(spec.mount_yaw_deg)
    parent, parent_len = "base", None
    for i, (link, axis) in enumerate(zip(spec.links, spec.axes)):
        name = f"link{i + 1}"
        if parent_len is None:
            x, y, z = spec.mount_xyz
            pose = f"{_f(x)} {_f(y)} {_f(z)} {-math.pi / 2!r} 0 {0.0!r}"
            # Turn about the arm axis: the mount frame is Rx(-90) * Rz(yaw).
            if yaw:
                R = _rx(-math.pi / 2) @ _rz(yaw)
                r, p, w = _rpy(R)
                pose = f"{_f(x)} {_f(y)} {_f(z)} {_f(r)} {_f(p)} {_f(w)}"
        else:
            pose = f"0 0 {_f(parent_len)} 0 0 0"
        c = link.length * spec.com_fractions[i]
        lim = ROLL_LIMIT_DEG if axis == "z" else PITCH_LIMIT_DEG
        radius = 0.07 if link.length > 0.5 else 0.09
        out.append(f'    <link name="{name}">')
        out.append(f'      <pose relative_to="{parent}">{pose}</pose>')
        out.append(_inertia_xml(link.mass, link.moments, f"0 0 {_f(c)} {_f(math.pi / 2)} 0 0", "      ").rstrip("\n"))
        if link.length > 0:
            out.append(
                f'      <visual name="{name}_visual"><pose>0 0 {_f(link.length / 2)} 0 0 0</pose><geometry><cylinder>'
                f"<radius>{radius}</radius><length>{_f(link.length)}</length></cylinder></geometry>"
                f"<material><diffuse>{0.3 + 0.1 * (i % 2)} 0.5 0.8 1</diffuse></material></visual>"
            )
        out.append(
            f'      <visual name="{name}_joint_visual"><geometry><sphere><radius>{radius + 0.02}</radius></sphere>'
            "</geometry><material><diffuse>0.2 0.2 0.2 1</diffuse></material></visual>"
        )
        out.append("    </link>")
        jname = f"joint{i + 1}"
        if i in spec.welded:
            out.append(f'    <joint name="{jname}" type="fixed"><parent>{parent}</parent><child>{name}</child></joint>')
        else:
            xyz = "0 0 1" if axis == "z" else "0 1 0"
            out.append(
                f'    <joint name="{jname}" type="revolute"><parent>{parent}</parent><child>{name}</child>'
                f"<axis><xyz>{xyz}</xyz><limit><lower>{-math.radians(lim)!r}</lower>"
                f"<upper>{_f(math.radians(lim))}</upper><effort>1e6</effort><velocity>1e3</velocity></limit>"
                "</axis></joint>"
            )
        parent, parent_len = name, link.length
    out.append(f'    <frame name="{EE_FRAME}" attached_to="{parent}"><pose>0 0 {_f(parent_len)} 0 0 0</pose></frame>')
    out += ["  </model>", "</sdf>", ""]
    return "\n".join(out)


def paper_7dof() -> ChainSpec:
    """The 7-DoF robot of Table I."""
    return ChainSpec()


def paper_6dof() -> ChainSpec:
    """Table I with joint 3 welded (roll between the two long links): the non-redundant case of Section III."""
    return ChainSpec(welded=(2,), name="free_floating_6dof")


def generated_chain(n: int) -> ChainSpec:
    """A serial chain of n >= 6 revolute joints for scaling studies: Table I's links, repeated, with the total
    arm mass and length of Table I spread over them."""
    if n < 6:
        raise ValueError(f"generated_chain: n = {n}; a free-floating arm needs at least 6 joints.")
    base = TABLE_I_LINKS
    reps = [base[i % len(base)] for i in range(n)]
    scale = len(base) / n
    links = tuple(
        Link(max(l.length * scale, 0.05), l.mass * scale, tuple(m * scale for m in l.moments)) for l in reps
    )
    return ChainSpec(links=links, axes=tuple("zy"[i % 2] for i in range(n)), name=f"chain_{n}dof")


# ---------------------------------------------------------------------------------------------------------------
# The tumbling target: a defunct-satellite-like free body with a grasp frame on a handle.

TARGET_PREFIX = "target_"  # packaged target models are named target_*: not robots (packaged_models leaves them out)
GRASP_FRAME = "grasp"


@dataclass(frozen=True)
class TargetSpec:
    """A defunct-satellite-like free body: a box bus (its frame C at the CoM, axes along the box edges, which are
    its principal axes), two solar panels (visual only: their mass is in the bus) and a handle on the bus's -z face
    whose tip carries the grasp frame G. G's axes are C's: its +z points from the handle tip into the bus, so an
    end effector whose +z points out of the gripper grasps the handle when E = G. Args:
        name: the model name. mass [kg]. size: the bus edges (x, y, z) [m].
        moments: the principal moments (I_x, I_y, I_z) about the CoM [kg m^2]; empty = the uniform box's.
        handle_length, handle_radius [m]. panel_span [m]: each panel's length along the bus's y.
    Only visual geometry: nothing collides with the servicer (no contact unless a model adds collision geometry).
    """

    name: str = "target_satellite"
    mass: float = 800.0
    size: tuple[float, float, float] = (1.6, 1.2, 1.0)
    moments: tuple[float, ...] = ()
    handle_length: float = 0.3
    handle_radius: float = 0.03
    panel_span: float = 2.0

    def principal_moments(self) -> tuple[float, float, float]:
        """The principal moments about the CoM: `moments`, or the uniform box's m (b^2 + c^2) / 12, ..."""
        if self.moments:
            return tuple(float(m) for m in self.moments)
        a, b, c = self.size
        return (self.mass * (b * b + c * c) / 12, self.mass * (a * a + c * c) / 12, self.mass * (a * a + b * b) / 12)

    def grasp_offset(self) -> float:
        """The distance [m] from the CoM to G along -z (G sits at [0, 0, -grasp_offset] in C)."""
        return self.size[2] / 2 + self.handle_length


def target_sdf(spec: TargetSpec) -> str:
    """SDFormat 1.9 text of the tumbling target of `spec` (see TargetSpec): one link `body`, frame C at the CoM,
    and the frame `grasp` (G) at the handle's tip."""
    a, b, c = spec.size
    d = spec.grasp_offset()
    span = spec.panel_span
    return "\n".join([
        '<?xml version="1.0"?>',
        "<!-- Generated by ffdrake.models.target_sdf: edit the generator, not this file. -->",
        f"<!-- A defunct-satellite-like target: bus {a} x {b} x {c} m, {spec.mass} kg, principal moments "
        f"{list(spec.principal_moments())} kg m^2 about the CoM (the link frame, axes along the bus edges);",
        f"     solar panels of span {span} m along +-y (visual, their mass in the bus); a handle of length"
        f" {spec.handle_length} m on the -z face; frame '{GRASP_FRAME}' (G) at the handle's tip,",
        "     [0, 0, -grasp_offset] in the body frame with its axes: its +z points into the bus. Visual geometry only:",
        "     nothing collides with the servicer. -->",
        '<sdf version="1.9">',
        f'  <model name="{spec.name}">',
        '    <link name="body">',
        _inertia_xml(spec.mass, spec.principal_moments(), "0 0 0 0 0 0", "      ").rstrip("\n"),
        f'      <visual name="bus"><geometry><box><size>{_f(a)} {_f(b)} {_f(c)}</size></box></geometry>'
        "<material><diffuse>0.75 0.75 0.78 1</diffuse></material></visual>",
        *(f'      <visual name="panel_{side}"><pose>0 {_f(sign * (b / 2 + span / 2))} 0 0 0 0</pose><geometry><box>'
          f"<size>{_f(0.9 * a)} {_f(span)} 0.02</size></box></geometry><material><diffuse>0.1 0.15 0.5 1</diffuse>"
          "</material></visual>" for side, sign in (("left", 1.0), ("right", -1.0))),
        f'      <visual name="handle"><pose>0 0 {_f(-(c / 2 + spec.handle_length / 2))} 0 0 0</pose><geometry>'
        f"<cylinder><radius>{_f(spec.handle_radius)}</radius><length>{_f(spec.handle_length)}</length></cylinder>"
        "</geometry><material><diffuse>0.9 0.4 0.1 1</diffuse></material></visual>",
        "    </link>",
        f'    <frame name="{GRASP_FRAME}" attached_to="body"><pose>0 0 {_f(-d)} 0 0 0</pose></frame>',
        "  </model>",
        "</sdf>",
        "",
    ])


def write_models(directory: Path = MODELS_DIR) -> list[Path]:
    """Write the packaged models (the 7-DoF and 6-DoF robots and the target) into `directory` (default: models/sdf
    of the source checkout); returns their paths."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    texts = [(spec.name, chain_sdf(spec)) for spec in (paper_7dof(), paper_6dof())]
    texts.append((TargetSpec().name, target_sdf(TargetSpec())))
    for name, text in texts:
        path = directory / f"{name}.sdf"
        path.write_text(text)
        paths.append(path)
    return paths


def _packaged_sdf() -> dict[str, Path]:
    """Every packaged SDF by name, as files of the installed package ffdrake.sdf (importlib.resources; ffdrake is
    installed as files: numba caches its kernels beside them)."""
    try:
        folder = resources.files(PACKAGED_MODELS)
    except ModuleNotFoundError:
        raise ModelError(f"the packaged models (package {PACKAGED_MODELS}) are not installed; install ffdrake "
                         "(`pip install -e .` in a checkout).") from None
    return {p.name.removesuffix(".sdf"): Path(p) for p in sorted(folder.iterdir(), key=lambda p: p.name)
            if p.name.endswith(".sdf")}


def packaged_models() -> dict[str, Path]:
    """The packaged robot models by name (the packaged SDFs but the targets)."""
    return {k: v for k, v in _packaged_sdf().items() if not k.startswith(TARGET_PREFIX)}


def packaged_targets() -> dict[str, Path]:
    """The packaged target models (target_*) by name."""
    return {k: v for k, v in _packaged_sdf().items() if k.startswith(TARGET_PREFIX)}


def target_path(target: str | Path = "target_satellite") -> Path:
    """The file of a target model: a packaged target by name (`target_satellite`), or the path of an SDF file (as
    model_path). Raises ModelError for an unknown name, another format or a file that does not exist."""
    return _model_file(target, packaged_targets(), "target", MODEL_FORMATS[:1])


def is_model_name(model: str | Path) -> bool:
    """Whether `model` names a packaged model (a bare name: no folder, no suffix) rather than a file."""
    p = Path(model)
    return len(p.parts) == 1 and not p.suffix


def absolute_model(model: str, base: str | Path) -> str:
    """`model` with a relative file path made absolute against the folder `base` (a packaged name, an absolute
    path and "" stay as they are)."""
    if not model or is_model_name(model):
        return model
    return str((Path(base) / model).resolve())


def model_path(model: str | Path = "free_floating_7dof") -> Path:
    """The file of a model: a packaged model by name (`free_floating_7dof`, `free_floating_6dof`), or the path of
    an SDF, URDF or model directives file (a relative one is taken from the current directory; load_scenario has
    already made a scenario file's paths absolute against its folder). Raises ModelError for an unknown name,
    another format, a YAML file that is not model directives or a file that does not exist."""
    path = _model_file(model, packaged_models(), "model", MODEL_FORMATS)
    if path.suffix == ".yaml" and not is_directives(path.read_text()):
        raise ModelError(f"model file {path} is YAML without a top-level `directives:` list, so not Drake model "
                         "directives; give a model directives file (directives: [add_model: ..., add_weld: ...]) or "
                         "an SDF or URDF file.")
    return path


def is_directives(text: str) -> bool:
    """Whether model text is Drake model directives: YAML whose top level holds `directives:`."""
    return re.search(r"^directives\s*:", text, re.MULTILINE) is not None


# What in a model's text refers to another file (SDF <uri>, URDF filename="..."), resolved against the file's folder.
_FILE_REFERENCES = ("<uri", "filename=")


def add_models_from_file(parser, path: Path) -> list:
    """Drake's parser on the model file `path`: from its text when nothing in it refers to another file (the same
    plant; Drake's file parse costs ~35 ms against ~2 ms), else from the file so that the references resolve."""
    text = path.read_text()
    if any(ref in text for ref in _FILE_REFERENCES):
        return parser.AddModels(str(path))
    return parser.AddModelsFromString(text, path.suffix.lstrip("."))


def _model_file(model: str | Path, packaged: dict[str, Path], what: str, formats: tuple[tuple[str, str], ...]
                ) -> Path:
    """The file of a packaged `what` (model or target) named `model`, or the file at the path `model` whose suffix
    is one of `formats` ((suffix, name) pairs)."""
    suffixes = [suffix for suffix, _ in formats]
    named = [name for _, name in formats]
    is_not = f"neither {' nor '.join(named)}" if len(named) > 1 else f"not {named[0]}"
    if is_model_name(model):
        if str(model) not in packaged:
            raise ModelError(f"no packaged {what} named '{model}' (packaged: {', '.join(packaged)}); to load a file, "
                             f"give its path ending in {' or '.join(suffixes)}.")
        return packaged[str(model)]
    path = Path(absolute_model(str(model), Path.cwd()))
    if path.suffix not in suffixes:
        raise ModelError(f"{what} file {path} is {is_not}; give such a file or a packaged {what} name.")
    if not path.is_file():
        raise ModelError(f"{what} file {path} does not exist; give an existing {' or '.join(named)} file or a "
                         f"packaged {what} name ({', '.join(packaged)}).")
    return path


def _f(x: float) -> str:
    return repr(float(x))


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """Roll-pitch-yaw (SDF convention, R = Rz(y) Ry(p) Rx(r))."""
    p = math.asin(-max(-1.0, min(1.0, R[2, 0])))
    r = math.atan2(R[2, 1], R[2, 2])
    y = math.atan2(R[1, 0], R[0, 0])
    return r, p, y
