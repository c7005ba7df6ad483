"""The MultibodyPlant of a free-floating robot, and its state in the paper's terms.

The robot's Drake state is x = [quat_WB (w, x, y, z); p_WB; q; w_WB_W; v_WBo_W; qdot] (Drake's velocities: angular
first, in W). The paper's state is the base pose X_WB, the base body twist nu_b = [v_b; w_b] in B, q and qdot
(`PaperState`). The robot is one model (SDF, URDF) or several (Drake model directives: a base and an arm welded
to it), added before anything else, so its coordinates lead the plant's positions and velocities.
"""

from __future__ import annotations

import dataclasses
import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
from pydrake.geometry import Box, CollisionFilterDeclaration
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.parsing import LoadModelDirectivesFromString, Parser, ProcessModelDirectives
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import FixedOffsetFrame, Frame, JointActuatorIndex, ModelInstanceIndex, WeldJoint
from pydrake.systems.framework import Context, DiagramBuilder, OutputPort
from pydrake.systems.primitives import Selector, SelectorParams

from ffdrake import layouts
from ffdrake.conventions import (drake_to_paper_velocity, paper_to_drake_velocity, quaternion_wxyz_normalized,
                                 rotation_from_quaternion)
from ffdrake.dynamics import ChainBody, RobotModel
from ffdrake.errors import ModelError
from ffdrake.models import EE_FRAME, add_models_from_file, is_directives, model_path, target_path

DEFAULT_MODEL = "free_floating_7dof"
# Joint 3 (the roll joint between the two long links) as the redundant column of footnote 3 for the 7-DoF robot:
# with joints 2, 4 or 6 T_s is ill-conditioned at the paper's q(0) (cond 2e4-6e4 against 3e3 for joint 3).
DEFAULT_REDUNDANT = {7: (2,)}
DIRECTIVES = "dmd.yaml"  # Drake's file type of model directives
EE_OFFSET_SUFFIX = "_offset"  # the frame ee_offset adds on the named EE frame: <name>_offset


@dataclass(frozen=True)
class ModelOptions:
    """How a robot's model is added beyond its text, carried by its traces so that a replay adds it alike. Args:
        packages: the packages its `package://` URIs name, (name, folder) pairs (a model file's own package,
            found from its folder up, is added to them by add_free_floating_plant).
        drop_world_weld: remove the model's welds of its root links to the world (a ROS arm's `world` link), so that
            the root becomes the floating base or, in model directives, can be welded to the base (each model's
            welds to the world, as its file gives them; an `add_weld` to the world is removed too).
        ee_offset: the pose X_CE of the end-effector frame E in the named frame C (the model's ee_frame), as
            (x, y, z [m], roll, pitch, yaw [deg]) (Drake's RollPitchYaw: R = Rz(yaw) Ry(pitch) Rx(roll)); E is then
            the frame `<ee_frame>_offset` that add_free_floating_plant adds on C. None: E is C.
        weld_joints: joints of the model replaced by welds at their zero position (a gripper's prismatic
            fingers), by name.
    """

    packages: tuple[tuple[str, str], ...] = ()
    drop_world_weld: bool = False
    ee_offset: tuple[float, float, float, float, float, float] | None = None
    weld_joints: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "weld_joints", tuple(str(j) for j in self.weld_joints))
        if self.ee_offset is not None:
            offset = tuple(float(v) for v in self.ee_offset)
            if len(offset) != 6 or not np.all(np.isfinite(offset)):
                raise ValueError(f"ModelOptions: ee_offset = {self.ee_offset}; give six finite numbers (x, y, z [m], "
                                 "roll, pitch, yaw [deg]).")
            object.__setattr__(self, "ee_offset", offset)

    def X_CE(self) -> RigidTransform:
        """The pose of E in the named EE frame C (identity without ee_offset)."""
        if self.ee_offset is None:
            return RigidTransform()
        return RigidTransform(RollPitchYaw(np.radians(self.ee_offset[3:])), np.array(self.ee_offset[:3]))

    def to_json(self) -> str:
        return json.dumps({"packages": [list(p) for p in self.packages], "drop_world_weld": self.drop_world_weld,
                           "ee_offset": None if self.ee_offset is None else list(self.ee_offset),
                           "weld_joints": list(self.weld_joints)})

    @staticmethod
    def from_json(text: str) -> ModelOptions:
        """The options of to_json's text ("" = the defaults; a text without ee_offset or weld_joints: none)."""
        if not text:
            return ModelOptions()
        d = json.loads(text)
        return ModelOptions(packages=tuple((str(n), str(f)) for n, f in d["packages"]),
                            drop_world_weld=bool(d["drop_world_weld"]), ee_offset=d.get("ee_offset"),
                            weld_joints=tuple(d.get("weld_joints", ())))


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


def _drop_world_weld(plant: MultibodyPlant, instances, path) -> None:
    """Remove the welds of the models' roots to the world, with a warning line each; refuse models without one."""
    world = plant.world_body().index()
    welds = [plant.get_joint(ji) for i in instances for ji in plant.GetJointIndices(i)
             if plant.get_joint(ji).type_name() == "weld" and plant.get_joint(ji).parent_body().index() == world]
    if not welds:
        raise ModelError(f"model {path}: drop_world_weld is set but no joint welds the model to the world; remove "
                         "the option.")
    for joint in welds:
        child = joint.child_body().name()
        plant.RemoveJoint(joint)
        warnings.warn(f"model {path}: removed the weld '{joint.name()}' of '{child}' to the world "
                      f"(drop_world_weld); '{child}' floats.", stacklevel=3)


def _weld_joints(plant: MultibodyPlant, instances, names: tuple[str, ...], path) -> None:
    """Replace each joint named in `names` (of the robot's instances) by a weld of the same frames at its zero
    position (X_FM = I), its actuator removed; refuse a name that is no joint of the model. The plant's constraints
    (the couplers a URDF's <mimic> makes, e.g. between a gripper's fingers) are removed first, with a warning line:
    Drake removes no joint a constraint holds, and its Python API does not say which joints a constraint couples."""
    joints = {plant.get_joint(ji).name(): plant.get_joint(ji) for i in instances for ji in plant.GetJointIndices(i)}
    if names and plant.num_constraints():
        warnings.warn(f"model {path}: removed its {plant.num_constraints()} joint constraint(s) (a <mimic> coupling?) "
                      f"to weld {list(names)} (weld_joints).", stacklevel=3)
        for constraint in plant.GetConstraintIds():
            plant.RemoveConstraint(constraint)
    for name in names:
        if name not in joints:
            raise ModelError(f"model {path}: weld_joints names '{name}', which is no joint of the model (its joints: "
                             f"{sorted(joints)}); fix the name.")
        joint = joints[name]
        for k in plant.GetJointActuatorIndices():  # (per instance, Drake lists them only once finalized)
            if int(plant.get_joint_actuator(k).joint().index()) == int(joint.index()):
                plant.RemoveJointActuator(plant.get_joint_actuator(k))
        parent, child = joint.frame_on_parent(), joint.frame_on_child()
        plant.RemoveJoint(joint)
        plant.AddJoint(WeldJoint(name, parent, child, RigidTransform()))


@dataclass
class FreeFloatingPlant:
    """A plant holding one free-floating robot. Args:
        plant: the MultibodyPlant (finalized, zero gravity).
        scene_graph: its SceneGraph (or None without geometry).
        instance: the model instance of the robot's floating base.
        model_file: the model file parsed, SDF, URDF or model directives (None for model text).
        ee_frame: the name of the end-effector frame as given (a scoped name `arm::tool0` picks the instance);
            with options.ee_offset, E is the frame `<name>_offset` on it (`ee()`).
        model_text: the model's text (SDF, URDF or model directives YAML): it rebuilds the plant with `options`.
        target: the target's model instance (a second free body, the tumbling target), or None.
        target_text: the target's SDF text ("" without a target).
        options: how the model was added (ModelOptions: its packages, with the model file's own, the world weld,
            the EE offset).
        instances: the robot's model instances in plant order (the base's and, from model directives, the others;
            () = (instance,)); the target's is not among them.
        state_selector: with a target and several robot instances, the Selector of the robot's part of the plant
            state (robot_state_port), else None.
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
    instances: tuple[ModelInstanceIndex, ...] = ()
    state_selector: Selector | None = None

    def __post_init__(self) -> None:
        self.instances = tuple(self.instances) or (self.instance,)
        # the robot's sizes, read once from the finalized plant (robot_state reads them at every stop check)
        self._nq = sum(self.plant.num_positions(i) for i in self.instances)
        self._nv = sum(self.plant.num_velocities(i) for i in self.instances)

    @property
    def n(self) -> int:
        return self._nq - 7

    def num_positions(self) -> int:
        """The robot's number of positions 7 + n (its positions lead the plant's)."""
        return self._nq

    def num_velocities(self) -> int:
        """The robot's number of velocities 6 + n (its velocities lead the plant's)."""
        return self._nv

    def robot_state(self, context: Context) -> np.ndarray:
        """The robot's Drake state x = [quat_WB; p_WB; q; w_WB_W; v_WBo_W; qdot] in the plant's `context` (Drake's
        velocities: angular first, in W)."""
        nq, nv = self._nq, self._nv
        return np.concatenate([self.plant.GetPositions(context)[:nq], self.plant.GetVelocities(context)[:nv]])

    def set_robot_state(self, context: Context, x: np.ndarray) -> None:
        """Write the robot's Drake state x (as robot_state gives it) into the plant's `context`; the target's state
        stays."""
        nq, nv = self._nq, self._nv
        if len(x) != nq + nv:
            raise ValueError(f"set_robot_state: x has {len(x)} entries; the robot's state has {nq + nv}.")
        q, v = self.plant.GetPositions(context), self.plant.GetVelocities(context)
        q[:nq], v[:nv] = x[:nq], x[nq:]
        self.plant.SetPositions(context, q)
        self.plant.SetVelocities(context, v)

    def robot_state_port(self) -> OutputPort:
        """The robot's own state output port (robot_state's vector): the plant's state port when the plant holds
        the robot alone; the robot instance's when it holds a target too; with a target and several robot
        instances, the output of the Selector of the robot's part of the plant state."""
        if self.target is None:
            return self.plant.get_state_output_port()
        if self.state_selector is not None:
            return self.state_selector.get_output_port()
        return self.plant.get_state_output_port(self.instance)

    def base_body(self):
        """The robot's floating base (the plant may hold a second floating body, the target)."""
        return self.plant.get_body(_floating_bodies(self.plant, self.instances)[0])

    def ee(self) -> Frame:
        """The end-effector frame E: the frame named ee_frame among the robot's instances, or with
        options.ee_offset the frame `<ee_frame>_offset` on it."""
        named = _find_frame(self.plant, self.instances, self.ee_frame, self.model_file or "<model text>")
        if self.options.ee_offset is None:
            return named
        return self.plant.GetFrameByName(named.name() + EE_OFFSET_SUFFIX, named.model_instance())


def add_free_floating_plant(builder: DiagramBuilder, model_file: str | Path = DEFAULT_MODEL, *,
                            time_step: float = 0.0, ee_frame: str = EE_FRAME,
                            model_text: str | None = None, target: str | Path | None = None,
                            target_text: str | None = None, options: ModelOptions = ModelOptions()
                            ) -> FreeFloatingPlant:
    """Add a MultibodyPlant (continuous for time_step = 0, else discrete) and its SceneGraph to `builder`, add the
    robot, set gravity to zero and finalize. The robot: a packaged model name, or an SDF, URDF or Drake model
    directives file (see `ffdrake.models.model_path`), or `model_text`, SDF, URDF or model directives text (told
    apart by its first element: XML with a <robot> root is URDF, other XML SDF, else directives). Model directives
    (`add_model`, `add_weld`, `add_frame`, `add_directives`; Drake's ProcessModelDirectives) name their files by
    `package://` URIs (the directives file's own package, or `options.packages`) or absolute `file://` URIs, and
    may mount an arm on a base by an `add_weld`: the robot then spans several model instances
    (FreeFloatingPlant.instances). `target` (a packaged target name or an SDF file, see
    `ffdrake.models.target_path`) adds the target as a second free body after the robot (so the robot's coordinates
    come first; its state is `robot_state_port`); or `target_text`, the target's SDF text. `options`
    (ModelOptions): the packages the model's `package://` URIs name (a model file's own package, the first
    package.xml from its folder up, is added), the removal of the welds to the world (after all directives are
    processed, before Finalize), and the EE frame's offset (a FixedOffsetFrame `<ee_frame>_offset` on the named
    frame).

    Raises ModelError for a file that does not exist or does not parse, names an unknown package, has no single
    floating base (in directives: an arm not welded to the base), has joints other than revolute or fixed, fewer
    than 6 revolute joints or no frame `ee_frame` (in a URDF, Drake's `<frame name="ee" link="LAST_LINK" xyz="..."
    rpy="..."/>`; in directives, an `add_frame`)."""
    model_text_given = model_text is not None
    path = model_path(model_file) if model_text is None else None
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=time_step, discrete_contact_approximation="sap"), builder)
    packages = dict(options.packages)
    found = own_package(path) if path is not None else None
    if found is not None:
        packages.setdefault(*found)
    options = dataclasses.replace(options, packages=tuple(sorted(packages.items())))
    parser = Parser(plant)
    for name, folder in options.packages:
        if not parser.package_map().Contains(name):
            parser.package_map().Add(name, folder)
    where = path or "<model text>"
    model_text = path.read_text() if path is not None else model_text
    instances = _add_robot(parser, model_text, path)
    if options.drop_world_weld:
        _drop_world_weld(plant, instances, where)
    _weld_joints(plant, instances, options.weld_joints, where)
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
    actuated = {int(plant.get_joint_actuator(JointActuatorIndex(k)).joint().index())
                for k in range(plant.num_actuators())}
    for i in instances:
        for ji in plant.GetJointIndices(i):
            joint = plant.get_joint(ji)
            if joint.type_name() == "revolute" and int(ji) not in actuated:  # the SDF parser adds one per <effort>
                plant.AddJointActuator(f"{joint.name()}_motor", joint)
    if options.ee_offset is not None:
        C = _find_frame(plant, instances, ee_frame, where)
        try:
            plant.AddFrame(FixedOffsetFrame(C.name() + EE_OFFSET_SUFFIX, C, options.X_CE(), C.model_instance()))
        except RuntimeError as exc:
            raise ModelError(f"model {where}: cannot add the EE frame '{C.name()}{EE_OFFSET_SUFFIX}' (ee_offset): "
                             f"{_first_line(exc)}; rename the model's frame of that name.") from None
    target_instance = None
    if target is not None or target_text is not None:
        tpath = target_path(target) if target_text is None else "<target text>"
        target_text = tpath.read_text() if target_text is None else target_text
        try:
            (target_instance,) = Parser(plant).AddModelsFromString(target_text, "sdf")
        except Exception as exc:
            raise ModelError(f"could not add the target {tpath}: {_first_line(exc)}. It must hold one model, named "
                             "apart from the robot's.") from None
    plant.Finalize()
    _check_structure(plant, instances, where, ee_frame)
    _exclude_self_contact(plant, scene_graph, instances)
    B = plant.MakeActuationMatrix()
    if B.shape[1] and not np.array_equal(B[6:6 + B.shape[1], :], np.eye(B.shape[1])):
        raise ModelError(f"model {where}: actuator order differs from joint order; list the joints in chain order.")
    base = _floating_bodies(plant, instances)[0]
    ffp = FreeFloatingPlant(plant, scene_graph, plant.get_body(base).model_instance(),
                            None if model_text_given else path, ee_frame, model_text, target_instance,
                            target_text or "", options, instances)
    if target_instance is not None and len(instances) > 1:
        ffp.state_selector = builder.AddSystem(_state_selector(plant, ffp.num_positions(), ffp.num_velocities()))
        builder.Connect(plant.get_state_output_port(), ffp.state_selector.get_input_port())
    return ffp


def _add_robot(parser: Parser, text: str, path: Path | None) -> tuple[ModelInstanceIndex, ...]:
    """Parse the robot's model text (of the file `path`, or None) into the parser's plant: its model instances in
    plant order. Raises ModelError in one line for a model that does not parse or names an unknown package."""
    where = path or "<model text>"
    kind = _text_format(text)
    try:
        if kind == DIRECTIVES:
            infos = ProcessModelDirectives(LoadModelDirectivesFromString(text), parser.plant(), parser)
            instances = tuple(sorted({info.model_instance for info in infos}, key=int))
            if not instances:
                raise ModelError(f"model directives {where} add no model; give an add_model.")
            return instances
        if path is not None:  # the model's relative references resolve against its folder
            (instance,) = add_models_from_file(parser, path)
        else:
            (instance,) = parser.AddModelsFromString(text, kind)
        return (instance,)
    except ModelError:
        raise
    except Exception as exc:  # Drake raises RuntimeError / ValueError with a long message
        first = _first_line(exc).rstrip(".")
        if "unknown package" in first:
            raise ModelError(f"could not parse the model {where}: {first}. Give the package's folder (a "
                             "scenario's packages: {NAME: FOLDER}) or put a package.xml at its root above the "
                             "model file.") from None
        if kind == DIRECTIVES and "parsing a string" in first:  # Drake: "URI 'x.sdf' is invalid when parsing a ..."
            raise ModelError(f"could not process the model directives {where}: {first}: directives name their files "
                             "by package://PACKAGE/PATH (the directives file's own package is found from its folder "
                             "up) or by absolute file:// URIs, not by relative paths.") from None
        if kind == DIRECTIVES:
            raise ModelError(f"could not process the model directives {where}: {first}. Fix the directives "
                             "(add_model, add_weld, add_frame; files named by package:// or absolute file:// "
                             "URIs).") from None
        raise ModelError(f"could not parse the model {where}: {first}. Fix the SDF or URDF (it must hold one "
                         "model).") from None


def _exclude_self_contact(plant: MultibodyPlant, scene_graph, instances) -> None:
    """No contact between the robot's own bodies: the dynamics of ffdrake.dynamics (and every law built on it) have
    none, while a description's collision shapes of non-adjacent links often overlap (Drake filters adjacent
    ones only), which would push the links apart with stiff penalty forces."""
    if scene_graph is None:
        return
    bodies = [plant.get_body(b) for i in instances for b in plant.GetBodyIndices(i)]
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(plant.CollectRegisteredGeometries(bodies)))


def _first_line(exc: BaseException) -> str:
    return str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__


def _state_selector(plant: MultibodyPlant, nq: int, nv: int) -> Selector:
    """The Selector of the robot's state [q (nq); v (nv)] out of the plant's state (the robot's lead both)."""
    n_q = plant.num_positions()
    rows = [*range(nq), *range(n_q, n_q + nv)]
    params = SelectorParams(
        inputs=[SelectorParams.InputPortParams(name="plant_state", size=plant.num_multibody_states())],
        outputs=[SelectorParams.OutputPortParams(
            name="robot_state", selections=[SelectorParams.OutputSelection(input_port_index=0, input_offset=k)
                                            for k in rows])])
    return Selector(params)


def _text_format(text: str) -> str:
    """Drake's file type of model text: "urdf" for XML with a <robot> root element, "sdf" for other XML (Drake
    reports bad XML), else model directives (DIRECTIVES)."""
    if not text.lstrip().startswith("<"):
        return DIRECTIVES if is_directives(text) else "sdf"
    try:
        return "urdf" if ElementTree.fromstring(text).tag == "robot" else "sdf"
    except ElementTree.ParseError:
        return "sdf"


def _floating_bodies(plant: MultibodyPlant, instances) -> list:
    """The floating bodies of the model instances `instances`, in plant order."""
    return [b for b in plant.GetFloatingBaseBodies() if plant.get_body(b).model_instance() in instances]


def _find_frame(plant: MultibodyPlant, instances, name: str, path) -> Frame:
    """The frame `name` among the model instances `instances` (a scoped name `arm::tool0` names its instance).
    Raises ModelError for none or several."""
    scope, _, local = name.rpartition("::")
    found = [i for i in instances if (not scope or plant.GetModelInstanceName(i) == scope)
             and plant.HasFrameNamed(local, i)]
    if len(found) > 1:
        scoped = [f"{plant.GetModelInstanceName(i)}::{local}" for i in found]
        raise ModelError(f"model {path} has frames named '{local}' in several models ({', '.join(scoped)}); give "
                         f"the scoped name (a scenario's ee_frame: {scoped[-1]}).")
    if not found:
        raise ModelError(f"model {path} has no frame named '{name}'; add <frame name=\"{local}\" "
                         "attached_to=\"LAST_LINK\"> (in model directives: an add_frame) or give the end-effector "
                         "frame's name (a scenario's ee_frame: NAME, e.g. tool0).")
    return plant.GetFrameByName(local, found[0])


def _check_structure(plant: MultibodyPlant, instances, path, ee_frame: str) -> None:
    floating = _floating_bodies(plant, instances)
    if len(floating) != 1:
        several = len(instances) > 1 and len(floating) > 1
        names = f" ({', '.join(plant.get_body(b).scoped_name().get_full() for b in floating)})" if several else ""
        raise ModelError(f"model {path} has {len(floating)} floating bodies{names}; a free-floating robot needs "
                         "exactly one body not joined to the world (its base). "
                         + ("Weld each model to the base (a directive add_weld: {parent: BASE::LINK, child: "
                            "ARM::ROOT_LINK, X_PC: ...})." if several else
                            "Remove any joint from the world to the base (a ROS URDF's `world` link: "
                            "drop_world_weld)."))
    base = plant.get_body(floating[0])
    nq = sum(plant.num_positions(i) for i in instances)
    nv = sum(plant.num_velocities(i) for i in instances)
    joints = [plant.get_joint(ji) for i in instances for ji in plant.GetJointIndices(i)]
    if (nq < 7 or base.floating_positions_start() != 0
            or any(j.position_start() + j.num_positions() > nq or j.velocity_start() + j.num_velocities() > nv
                   for j in joints)):
        raise ModelError(f"model {path}: the floating base must come first in the state; use one serial chain.")
    kinds = {}
    for j in joints:
        kinds.setdefault(j.type_name(), []).append(j.name())
    if plant.num_constraints():
        raise ModelError(f"model {path} has {plant.num_constraints()} constraint(s) between its joints (a URDF "
                         "<mimic>?); the controllers drive independent revolute joints: weld the coupled joints "
                         "(a scenario's weld_joints: [NAMES]).")
    if "prismatic" in kinds:
        raise ModelError(f"model {path} has prismatic joints {kinds['prismatic']} (a gripper's fingers?); the "
                         "controllers drive a chain of revolute joints: weld them without editing the file (a "
                         f"scenario's weld_joints: {kinds['prismatic']}).")
    unsupported = {k: v for k, v in kinds.items() if k not in ("revolute", "weld", "quaternion_floating")}
    if unsupported:
        raise ModelError(f"model {path} has joints of unsupported types {unsupported}; only revolute and fixed "
                         "joints are supported.")
    n = len(kinds.get("revolute", []))
    if n < 6:
        raise ModelError(f"model {path} has {n} revolute joints; the controllers need at least 6 (the end effector "
                         "has 6 degrees of freedom).")
    _find_frame(plant, instances, ee_frame, path)


def base_cube_side(model_file: str | Path = DEFAULT_MODEL, *, model_text: str | None = None,
                   ee_frame: str = EE_FRAME, options: ModelOptions = ModelOptions()) -> float:
    """The side [m] of the robot's base, read from the model (a packaged model name or a file, or `model_text`, with
    its `ee_frame` and `options`, as add_free_floating_plant): the size of the box geometry (visual or collision,
    Drake's SceneGraph) of the floating base body, which must be a cube centred on the base frame Bo with its axes
    along B's. Raises ModelError otherwise (a base with no box, another shape, a box that is not a cube or not at
    Bo): then give thrusters.size_m in the scenario."""
    return cube_side(add_free_floating_plant(DiagramBuilder(), model_file, model_text=model_text, ee_frame=ee_frame,
                                             options=options))


def cube_side(ffp: FreeFloatingPlant) -> float:
    """base_cube_side of a plant already built."""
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
    joints = [plant.get_joint(ji) for i in ffp.instances for ji in plant.GetJointIndices(i)]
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
            X_PF = j.frame_on_parent().GetFixedPoseInBodyFrame()
            if j.type_name() == "weld":  # the weld's own X_FM (a directive's add_weld X_PC; a file's fixed joint: I)
                k, axis = None, np.zeros(3)
                X_PF = X_PF @ j.X_FM()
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
    ee = ffp.ee()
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
    return paper_state_from_vector(ffp.robot_state(context), ffp.n)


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
    ffp.set_robot_state(context, paper_state_to_vector(s))


def set_state_vector(ffp: FreeFloatingPlant, context: Context, x: np.ndarray, *, tol: float = 1e-6) -> None:
    """Write the robot's Drake state vector x; a base quaternion within `tol` of unit norm is normalised, others
    refused."""
    x = np.array(x, dtype=float)
    quat = layouts.BASE_POSE.slices["base_quaternion"]
    x[quat] = quaternion_wxyz_normalized(x[quat], tol=tol)
    ffp.set_robot_state(context, x)


def X_TB_from_world(X_WT: RigidTransform, R_WB: np.ndarray, p_WB: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The base pose in the target frame T: (R_TB, p_TB)."""
    R_WT = X_WT.rotation().matrix()
    return R_WT.T @ R_WB, R_WT.T @ (p_WB - X_WT.translation())
