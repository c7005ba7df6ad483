"""The MultibodyPlant of a free-floating robot, and its state in the paper's terms.

Drake's plant state is x = [quat_WB (w, x, y, z); p_WB; q; w_WB_W; v_WBo_W; qdot]. The paper's state is the base
pose X_WB, the base body twist nu_b = [v_b; w_b] in B, q and qdot (`PaperState`).
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
from pydrake.geometry import Box
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import JointActuatorIndex, ModelInstanceIndex
from pydrake.systems.framework import Context, DiagramBuilder

from ffdrake import layouts
from ffdrake.conventions import (drake_to_paper_velocity, paper_to_drake_velocity, quaternion_wxyz_normalized,
                                 rotation_from_quaternion)
from ffdrake.dynamics import ChainBody, RobotModel
from ffdrake.errors import ModelError
from ffdrake.models import EE_FRAME, add_models_from_file, model_path, target_path

DEFAULT_MODEL = "free_floating_7dof"
# Joint 3 (the roll joint between the two long links) as the redundant column of footnote 3 for the 7-DoF robot:
# with joints 2, 4 or 6 T_s is ill-conditioned at the paper's q(0) (cond 2e4-6e4 against 3e3 for joint 3).
DEFAULT_REDUNDANT = {7: (2,)}


@dataclass(frozen=True)
class ModelOptions:
    """How a robot's model is added beyond its text, carried by its traces so that a replay adds it alike. Args:
        packages: the packages its `package://` URIs name, (name, folder) pairs (a model file's own package,
            found from its folder up, is added to them by add_free_floating_plant).
        drop_world_weld: remove the model's weld of its root link to the world (a ROS arm's `world` link), so that
            the root becomes the floating base.
    """

    packages: tuple[tuple[str, str], ...] = ()
    drop_world_weld: bool = False

    def to_json(self) -> str:
        return json.dumps({"packages": [list(p) for p in self.packages], "drop_world_weld": self.drop_world_weld})

    @staticmethod
    def from_json(text: str) -> ModelOptions:
        """The options of to_json's text ("" = the defaults)."""
        if not text:
            return ModelOptions()
        d = json.loads(text)
        return ModelOptions(packages=tuple((str(n), str(f)) for n, f in d["packages"]),
                            drop_world_weld=bool(d["drop_world_weld"]))


def own_package(path: Path) -> tuple[str, str] | None:
    """(name, folder) of the package holding the model file `path`: the first package.xml with a <name> from its
    folder up (one without, or that does not parse, is some other tool's file and passed over), or None."""
    for folder in Path(path).resolve().parents:
        xml = folder / "package.xml"
        if not xml.is_file():
            continue
        try:
            name = (ElementTree.parse(xml).getroot().findtext("name") or "").strip()
        except ElementTree.ParseError:
            continue
        if name:
            return name, str(folder)
    return None


def _drop_world_weld(plant: MultibodyPlant, instance, path) -> None:
    """Remove the weld of the model's root to the world, with a warning line; refuse a model without one."""
    world = plant.world_body().index()
    welds = [plant.get_joint(ji) for ji in plant.GetJointIndices(instance)
             if plant.get_joint(ji).type_name() == "weld" and plant.get_joint(ji).parent_body().index() == world]
    if not welds:
        raise ModelError(f"model {path}: drop_world_weld is set but no joint welds the model to the world; remove "
                         "the option.")
    for joint in welds:
        child = joint.child_body().name()
        plant.RemoveJoint(joint)
        warnings.warn(f"model {path}: removed the weld '{joint.name()}' of '{child}' to the world "
                      f"(drop_world_weld); '{child}' floats.", stacklevel=3)


@dataclass
class FreeFloatingPlant:
    """A plant holding one free-floating robot. Args:
        plant: the MultibodyPlant (finalized, zero gravity).
        scene_graph: its SceneGraph (or None without geometry).
        instance: the robot's model instance.
        model_file: the model file parsed, SDF or URDF (None for model text).
        ee_frame: the name of the end-effector frame.
        model_text: the model's text (SDF or URDF).
        target: the target's model instance (a second free body, the tumbling target), or None.
        target_text: the target's SDF text ("" without a target).
        options: how the model was added (ModelOptions: its packages, with the model file's own, and the world
            weld).
    """

    plant: MultibodyPlant
    scene_graph: object
    instance: ModelInstanceIndex
    model_file: Path | None
    ee_frame: str
    model_text: str
    target: ModelInstanceIndex | None = None
    target_text: str = ""
    options: ModelOptions = ModelOptions()

    @property
    def n(self) -> int:
        return self.plant.num_positions(self.instance) - 7

    def robot_state_port(self):
        """The robot's own state output port: Drake's state vector of the robot alone (the plant's state port when
        the plant holds the robot alone; the robot instance's when it holds a target too)."""
        if self.target is None:
            return self.plant.get_state_output_port()
        return self.plant.get_state_output_port(self.instance)

    def base_body(self):
        """The robot's floating base (the plant may hold a second floating body, the target)."""
        return self.plant.get_body(_floating_bodies(self.plant, self.instance)[0])


def add_free_floating_plant(builder: DiagramBuilder, model_file: str | Path = DEFAULT_MODEL, *,
                            time_step: float = 0.0, ee_frame: str = EE_FRAME,
                            model_text: str | None = None, target: str | Path | None = None,
                            target_text: str | None = None, options: ModelOptions = ModelOptions()
                            ) -> FreeFloatingPlant:
    """Add a MultibodyPlant (continuous for time_step = 0, else discrete) and its SceneGraph to `builder`, parse
    the robot (a packaged model name, or an SDF or URDF file, see `ffdrake.models.model_path`; or `model_text`, SDF
    or URDF text told apart by its root element), set gravity to zero and finalize. `target` (a packaged target
    name or an SDF file, see `ffdrake.models.target_path`) adds the target as a second free body after the robot
    (so the robot's coordinates come first; its state is the robot's own port, `robot_state_port`); or
    `target_text`, the target's SDF text. `options` (ModelOptions): the packages the model's `package://` URIs
    name (a model file's own package, the first package.xml from its folder up, is added) and the removal of a weld
    to the world.

    Raises ModelError for a file that does not exist or does not parse, has no single floating base, has joints
    other than revolute or fixed, fewer than 6 revolute joints or no frame `ee_frame` (in a URDF, Drake's
    `<frame name="ee" link="LAST_LINK" xyz="..." rpy="..."/>`)."""
    model_text_given = model_text is not None
    path = model_path(model_file) if model_text is None else None
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=time_step, discrete_contact_approximation="sap"), builder)
    packages = dict(options.packages)
    found = own_package(path) if path is not None else None
    if found is not None:
        packages.setdefault(*found)
    options = ModelOptions(tuple(sorted(packages.items())), options.drop_world_weld)
    parser = Parser(plant)
    for name, folder in options.packages:
        if not parser.package_map().Contains(name):
            parser.package_map().Add(name, folder)
    try:
        if path is not None:  # the model's relative references resolve against its folder
            model_text = path.read_text()
            (instance,) = add_models_from_file(parser, path)
        else:
            (instance,) = parser.AddModelsFromString(model_text, _text_format(model_text))
    except Exception as exc:  # Drake raises RuntimeError / ValueError with a long message
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if "unknown package" in first:
            raise ModelError(f"could not parse the model {path or '<model text>'}: {first}. Give the package's "
                             "folder (a scenario's packages: {NAME: FOLDER}) or put a package.xml at its root "
                             "above the model file.") from None
        raise ModelError(f"could not parse the model {path or '<model text>'}: {first}. Fix the SDF or URDF (it must "
                         "hold one model).") from None
    if options.drop_world_weld:
        _drop_world_weld(plant, instance, path or "<model text>")
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
    actuated = {int(plant.get_joint_actuator(JointActuatorIndex(k)).joint().index())
                for k in range(plant.num_actuators())}
    for ji in plant.GetJointIndices(instance):
        joint = plant.get_joint(ji)
        if joint.type_name() == "revolute" and int(ji) not in actuated:  # the SDF parser adds one per <effort> limit
            plant.AddJointActuator(f"{joint.name()}_motor", joint)
    target_instance = None
    if target is not None or target_text is not None:
        tpath = target_path(target) if target_text is None else "<target text>"
        target_text = tpath.read_text() if target_text is None else target_text
        try:
            (target_instance,) = Parser(plant).AddModelsFromString(target_text, "sdf")
        except Exception as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ModelError(f"could not add the target {tpath}: {first}. It must hold one model, named apart "
                             "from the robot's.") from None
    plant.Finalize()
    path = path or "<model text>"
    _check_structure(plant, instance, path, ee_frame)
    B = plant.MakeActuationMatrix()
    if B.shape[1] and not np.array_equal(B[6:6 + B.shape[1], :], np.eye(B.shape[1])):
        raise ModelError(f"model {path}: actuator order differs from joint order; list the joints in chain order.")
    return FreeFloatingPlant(plant, scene_graph, instance, None if model_text_given else path, ee_frame, model_text,
                             target_instance, target_text or "", options)


def _text_format(text: str) -> str:
    """Drake's file type of model text: "urdf" for a <robot> root element, else "sdf" (Drake reports bad XML)."""
    try:
        return "urdf" if ElementTree.fromstring(text).tag == "robot" else "sdf"
    except ElementTree.ParseError:
        return "sdf"


def _floating_bodies(plant: MultibodyPlant, instance) -> list:
    """The floating bodies of one model instance."""
    return [b for b in plant.GetFloatingBaseBodies() if plant.get_body(b).model_instance() == instance]


def _check_structure(plant: MultibodyPlant, instance, path, ee_frame: str) -> None:
    floating = _floating_bodies(plant, instance)
    if len(floating) != 1:
        raise ModelError(f"model {path} has {len(floating)} floating bodies; a free-floating robot needs exactly one "
                         "body not joined to the world (its base). Remove any joint from the world to the base.")
    base = plant.get_body(floating[0])
    if plant.num_positions(instance) < 7 or base.floating_positions_start() != 0:
        raise ModelError(f"model {path}: the floating base must come first in the state; use one serial chain.")
    kinds = {}
    for ji in plant.GetJointIndices(instance):
        j = plant.get_joint(ji)
        kinds.setdefault(j.type_name(), []).append(j.name())
    if "prismatic" in kinds:
        raise ModelError(f"model {path} has prismatic joints {kinds['prismatic']} (a gripper's fingers?); the "
                         "controllers drive a chain of revolute joints: make each one fixed (URDF <joint "
                         "type=\"fixed\">, SDF <joint type=\"fixed\">) or remove its link.")
    unsupported = {k: v for k, v in kinds.items() if k not in ("revolute", "weld", "quaternion_floating")}
    if unsupported:
        raise ModelError(f"model {path} has joints of unsupported types {unsupported}; only revolute and fixed "
                         "joints are supported.")
    n = len(kinds.get("revolute", []))
    if n < 6:
        raise ModelError(f"model {path} has {n} revolute joints; the controllers need at least 6 (the end effector "
                         "has 6 degrees of freedom).")
    if not plant.HasFrameNamed(ee_frame, instance):
        raise ModelError(f"model {path} has no frame named '{ee_frame}'; add <frame name=\"{ee_frame}\" "
                         "attached_to=\"LAST_LINK\"> or give the end-effector frame's name (a scenario's ee_frame: "
                         "NAME, e.g. tool0).")


def base_cube_side(model_file: str | Path = DEFAULT_MODEL, *, model_text: str | None = None) -> float:
    """The side [m] of the robot's base, read from the model (a packaged model name or a file, or `model_text`, as
    add_free_floating_plant): the size of the box geometry (visual or collision, Drake's SceneGraph) of the floating
    base body, which must be a cube centred on the base frame Bo with its axes along B's. Raises ModelError
    otherwise (a base with no box, another shape, a box that is not a cube or not at Bo): then give
    thrusters.size_m in the scenario."""
    ffp = add_free_floating_plant(DiagramBuilder(), model_file, model_text=model_text)
    plant, inspector, base = ffp.plant, ffp.scene_graph.model_inspector(), ffp.base_body()
    geometries = plant.GetCollisionGeometriesForBody(base) + plant.GetVisualGeometriesForBody(base)
    shapes = {inspector.GetShape(g).__class__.__name__ for g in geometries}
    boxes = [g for g in geometries if isinstance(inspector.GetShape(g), Box)]
    where = f"model {ffp.model_file or '<model text>'}: the base body '{base.name()}'"
    if not boxes:
        raise ModelError(f"{where} has no box geometry (it has {sorted(shapes) or 'none'}), so its size cannot be "
                         "read; give thrusters.size_m in the scenario.")
    sizes = sorted({tuple(float(v) for v in inspector.GetShape(g).size()) for g in boxes})
    centred = all(inspector.GetPoseInFrame(g).IsNearlyEqualTo(RigidTransform(), 1e-12) for g in boxes)
    if len(sizes) != 1 or len(set(sizes[0])) != 1 or not centred:
        raise ModelError(f"{where} is not one cube centred on its frame (boxes {sizes}); give thrusters.size_m in "
                         "the scenario.")
    return sizes[0][0]


def robot_model(ffp: FreeFloatingPlant, context: Context | None = None,
                redundant: tuple[int, ...] | None = None) -> RobotModel:
    """The numeric model (`ffdrake.dynamics.RobotModel`) of the plant's robot, with the inertias of `context`
    (default: the plant's default parameters). Joint order is Drake's order of q."""
    plant = ffp.plant
    ctx = context if context is not None else plant.CreateDefaultContext()
    base = ffp.base_body()
    order = {base.index(): 0}
    bodies: list[ChainBody] = []
    revolute = []
    joints = [plant.get_joint(ji) for ji in plant.GetJointIndices(ffp.instance)]
    joints = [j for j in joints if j.type_name() in ("revolute", "weld")]
    pending = list(joints)
    while pending:
        progressed = False
        for j in list(pending):
            if j.parent_body().index() not in order:
                continue
            if j.type_name() == "revolute":
                k = j.position_start() - 7
                revolute.append((k, j))
                axis = np.asarray(j.revolute_axis(), dtype=float)
            else:
                k, axis = None, np.zeros(3)
            X_PF = j.frame_on_parent().GetFixedPoseInBodyFrame()
            X_MC = j.frame_on_child().GetFixedPoseInBodyFrame().inverse()
            M = j.child_body().CalcSpatialInertiaInBodyFrame(ctx)
            com = np.asarray(M.get_com())
            bodies.append(ChainBody(
                parent=order[j.parent_body().index()], joint=k,
                R_PF=X_PF.rotation().matrix(), p_PF=X_PF.translation(), axis_F=axis,
                R_MC=X_MC.rotation().matrix(), p_MC=X_MC.translation(),
                mass=float(M.get_mass()), com_C=com,
                I_C=M.Shift(com).CalcRotationalInertia().CopyToFullMatrix3()))
            order[j.child_body().index()] = len(bodies)
            pending.remove(j)
            progressed = True
        if not progressed:
            raise ModelError(f"model {ffp.model_file}: bodies {[j.child_body().name() for j in pending]} are not "
                             "connected to the base.")
    revolute.sort(key=lambda t: t[0])
    if [k for k, _ in revolute] != list(range(len(revolute))):
        raise ModelError(f"model {ffp.model_file}: joint positions are not contiguous after the base.")
    n = len(revolute)
    M_base = base.CalcSpatialInertiaInBodyFrame(ctx)
    com_b = np.asarray(M_base.get_com())
    ee = plant.GetFrameByName(ffp.ee_frame, ffp.instance)
    X_CE = ee.GetFixedPoseInBodyFrame()
    if redundant is None:
        redundant = DEFAULT_REDUNDANT.get(n, tuple(range(2, 2 + (n - 6))))
    return RobotModel(
        base_mass=float(M_base.get_mass()), base_com_B=com_b,
        base_I_B=M_base.Shift(com_b).CalcRotationalInertia().CopyToFullMatrix3(),
        bodies=bodies, ee_body=order[ee.body().index()],
        R_CE=X_CE.rotation().matrix(), p_CE=X_CE.translation(),
        joint_names=[j.name() for _, j in revolute],
        q_lower=np.array([j.position_lower_limit() for _, j in revolute]),
        q_upper=np.array([j.position_upper_limit() for _, j in revolute]),
        redundant=tuple(redundant),
    )


@dataclass
class PaperState:
    """The robot's state in the paper's terms. Args:
        R_WB, p_WB: base pose in the world [-, m].
        nu_b: base body twist [v_b; w_b] in B [m/s, rad/s].
        q, qdot: joint angles and rates [rad, rad/s].
    """

    R_WB: np.ndarray
    p_WB: np.ndarray
    nu_b: np.ndarray
    q: np.ndarray
    qdot: np.ndarray

    @property
    def v(self) -> np.ndarray:
        """v = [nu_b; qdot] (paper order)."""
        return np.concatenate([self.nu_b, self.qdot])


def get_paper_state(ffp: FreeFloatingPlant, context: Context) -> PaperState:
    """Read the robot's state of `context` (the plant's own context) in the paper's terms."""
    x = ffp.plant.GetPositionsAndVelocities(context, ffp.instance)
    return paper_state_from_vector(x, ffp.n)


def paper_state_from_vector(x: np.ndarray, n: int) -> PaperState:
    """Drake's state vector x -> PaperState (the quaternion is normalised)."""
    layout = layouts.plant_state(n)
    at = layout.slices
    R = rotation_from_quaternion(x[at["base_quaternion"]])
    v = drake_to_paper_velocity(R, x[layout.span("base_angular_velocity", "qdot")])
    return PaperState(R_WB=R, p_WB=np.array(x[at["base_position"]]), nu_b=v[:6], q=np.array(x[at["q"]]), qdot=v[6:])


def paper_state_to_vector(s: PaperState) -> np.ndarray:
    """PaperState -> Drake's state vector x."""
    quat = RotationMatrix(s.R_WB).ToQuaternion().wxyz()
    v = paper_to_drake_velocity(s.R_WB, s.v)
    return np.concatenate([quat, s.p_WB, s.q, v])


def set_paper_state(ffp: FreeFloatingPlant, context: Context, s: PaperState) -> None:
    """Write `s` into the plant's context (the robot's state)."""
    ffp.plant.SetPositionsAndVelocities(context, ffp.instance, paper_state_to_vector(s))


def set_state_vector(ffp: FreeFloatingPlant, context: Context, x: np.ndarray, *, tol: float = 1e-6) -> None:
    """Write the robot's Drake state vector x; a base quaternion within `tol` of unit norm is normalised, others
    refused."""
    x = np.array(x, dtype=float)
    quat = layouts.BASE_POSE.slices["base_quaternion"]
    x[quat] = quaternion_wxyz_normalized(x[quat], tol=tol)
    ffp.plant.SetPositionsAndVelocities(context, ffp.instance, x)


def X_TB_from_world(X_WT: RigidTransform, R_WB: np.ndarray, p_WB: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The base pose in the target frame T: (R_TB, p_TB)."""
    R_WT = X_WT.rotation().matrix()
    return R_WT.T @ R_WB, R_WT.T @ (p_WB - X_WT.translation())
