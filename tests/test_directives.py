"""A robot given as Drake model directives: a base (an SDF box with mass and inertia) and the ROS-style arm of
test_own_robot (a URDF in a package, welded to a `world` link, its EE frame `tool0`), the arm's root welded to the
base by an `add_weld` with X_PC. The processed plant must be the robot a single file with the same bodies and a
fixed joint at X_PC gives."""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.geometry import Mesh, Role
from pydrake.systems.framework import DiagramBuilder
from test_own_robot import PACKAGE, ros_package, ros_urdf  # noqa: F401 (ros_package: a fixture)

from ffdrake import dynamics as dy
from ffdrake.errors import ModelError
from ffdrake.models import BASE_MASS, BASE_MOMENTS, paper_6dof
from ffdrake.plant import ModelOptions, add_free_floating_plant, base_cube_side, robot_model
from ffdrake.scenario import load_scenario, with_changes
from ffdrake.simulation import simulate
from ffdrake.traces import Traces
from ffdrake.visualize import _replay_plant

DROP = ModelOptions(drop_world_weld=True)
# The mount of (b): the arm's root in the base's frame, X_PC (translation [m], roll-pitch-yaw [deg]).
MOUNT_XYZ = (0.1, -0.2, 0.35)
MOUNT_RPY_DEG = (20.0, -35.0, 80.0)
# The arm's own root link `base_link` in (b), (d)-(f): a few kg, so that the weld carries an inertia.
ARM = dataclasses.replace(paper_6dof(), base_mass=4.0, base_moments=(0.05, 0.07, 0.09))
# The arm of (c): its root massless, so that base + arm at X_PC = identity is the packaged 6-DoF model.
LIGHT_ARM = dataclasses.replace(paper_6dof(), base_mass=0.0, base_moments=(0.0, 0.0, 0.0))
BOX_SIDE = 1.25  # m: the base's cube (visual only), apart from the arm root's box of BASE_SIDE


def base_sdf(frames: str = "") -> str:
    """The base: one link `box`, a cube of side BOX_SIDE with Table I's mass and principal moments, its frame at the
    CoM."""
    ixx, iyy, izz = BASE_MOMENTS
    s = BOX_SIDE
    return (f'<?xml version="1.0"?><sdf version="1.9"><model name="base"><link name="box"><inertial>'
            f"<mass>{BASE_MASS!r}</mass><inertia><ixx>{ixx!r}</ixx><iyy>{iyy!r}</iyy><izz>{izz!r}</izz><ixy>0</ixy>"
            f"<ixz>0</ixz><iyz>0</iyz></inertia></inertial><visual name=\"v\"><geometry><box><size>{s} {s} {s}"
            f"</size></box></geometry></visual></link>{frames}</model></sdf>")


def directives(xyz=MOUNT_XYZ, rpy_deg=MOUNT_RPY_DEG, *, weld: bool = True, extra: str = "") -> str:
    """Directives adding the base and the arm (named `base` and `arm`) from the package, the arm's root welded to
    the base at X_PC = (xyz, rpy_deg)."""
    out = ["directives:",
           "- add_model: {name: base, file: package://%s/base.sdf}" % PACKAGE,
           "- add_model: {name: arm, file: package://%s/urdf/arm.urdf}" % PACKAGE]
    if weld:
        out.append("- add_weld: {parent: base::box, child: arm::base_link, X_PC: {translation: [%r, %r, %r], "
                   "rotation: !Rpy {deg: [%r, %r, %r]}}}" % (*xyz, *rpy_deg))
    return "\n".join(out) + "\n" + extra


def one_file_urdf(arm=ARM, xyz=MOUNT_XYZ, rpy_deg=MOUNT_RPY_DEG) -> str:
    """The same robot as one URDF: the base link `box` (as base_sdf) as the root, the arm's `base_link` on a fixed
    joint at X_PC (its rpy in radians) instead of the weld to `world`."""
    ixx, iyy, izz = BASE_MOMENTS
    base = (f'<link name="box"><inertial><mass value="{BASE_MASS!r}"/><inertia ixx="{ixx!r}" iyy="{iyy!r}" '
            f'izz="{izz!r}" ixy="0" ixz="0" iyz="0"/></inertial></link>')
    rpy = " ".join(repr(math.radians(a)) for a in rpy_deg)
    mount = (f'<joint name="mount" type="fixed"><parent link="box"/><child link="base_link"/>'
             f'<origin xyz="{" ".join(map(repr, xyz))}" rpy="{rpy}"/></joint>')
    text = ros_urdf(arm)
    weld = '<joint name="world_joint" type="fixed"><parent link="world"/><child link="base_link"/></joint>'
    assert '<link name="world"/>' in text and weld in text
    return text.replace('<link name="world"/>', base).replace(weld, mount)


@pytest.fixture
def package(ros_package) -> SimpleNamespace:
    """test_own_robot's package (tmp/PACKAGE/{package.xml, meshes/link.obj, urdf/arm.urdf}) with the arm of ARM, the
    base (base.sdf) and robot.dmd.yaml: the directives file's path (`dmd`) and the package's folder (`root`);
    `write(name, text)` adds a file to the package."""
    root = ros_package.parent.parent

    def write(name: str, text: str) -> Path:
        (root / name).write_text(text)
        return root / name

    write("urdf/arm.urdf", ros_urdf(ARM))
    write("base.sdf", base_sdf())
    return SimpleNamespace(root=root, dmd=write("robot.dmd.yaml", directives()), write=write)


def _plant(model, builder=None, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the world weld's removal
        return add_free_floating_plant(builder or DiagramBuilder(), model, **kw)


def test_the_directives_give_one_free_floating_robot_equal_to_its_one_file_model(package):
    """(a) base + arm welded is one free-floating robot with n = 6 spanning two instances, the base's first; (b) its
    RobotModel gives the mass matrix H and the EE Jacobian J of the hand-written one-file URDF at random
    configurations to 1e-12 relative (the same bodies and poses: Drake's weld at X_PC against the URDF's fixed
    joint, the rpy in degrees against radians: round-off only)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ffp = add_free_floating_plant(DiagramBuilder(), package.dmd, ee_frame="tool0", options=DROP)
    assert any("'world_joint'" in str(w.message) for w in caught)
    plant = ffp.plant
    assert ffp.n == 6 and len(ffp.instances) == 2 and ffp.instance == ffp.instances[0]
    assert plant.GetModelInstanceName(ffp.instance) == "base" and ffp.base_body().name() == "box"
    assert ffp.ee().scoped_name().get_full() == "arm::tool0"
    assert ffp.model_file == package.dmd and ffp.model_text == package.dmd.read_text()
    assert dict(ffp.options.packages) == {PACKAGE: str(package.root)}  # its own package, found from its folder up
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert base_cube_side(package.dmd, ee_frame="tool0", options=DROP) == BOX_SIDE  # not the arm root's box
    one = package.write("urdf/one.urdf", one_file_urdf())
    single = add_free_floating_plant(DiagramBuilder(), one, ee_frame="tool0")
    assert single.instances == (single.instance,)
    ours, theirs = robot_model(ffp), robot_model(single)
    assert ours.n == theirs.n == 6 and ours.joint_names == theirs.joint_names
    draw = np.random.default_rng(23)
    for _ in range(5):
        R_RB = RollPitchYaw(draw.uniform(-np.pi, np.pi, 3)).ToRotationMatrix().matrix()
        p_RB, q, v = draw.normal(size=3), draw.uniform(-2.5, 2.5, 6), draw.normal(size=12)
        a, b = ours.kinematics(R_RB, p_RB, q, v), theirs.kinematics(R_RB, p_RB, q, v)
        H, J = dy.mass_matrix(a), dy.ee_jacobian(a)
        np.testing.assert_allclose(H, dy.mass_matrix(b), rtol=0, atol=1e-12 * np.abs(H).max())
        np.testing.assert_allclose(J, dy.ee_jacobian(b), rtol=0, atol=1e-12 * np.abs(J).max())


def test_the_robot_is_rebuilt_from_its_text_and_options(package):
    """A trace's model text (the directives YAML) and options (the package) rebuild the same plant: the EE pose at
    a random state agrees exactly (the same directives, the same files)."""
    ffp = _plant(package.dmd, ee_frame="tool0", options=DROP)
    back = _plant(None, model_text=ffp.model_text, ee_frame="tool0",
                  options=ModelOptions.from_json(ffp.options.to_json()))
    assert back.model_file is None and back.n == 6 and len(back.instances) == 2
    draw = np.random.default_rng(5)
    x = np.concatenate([RollPitchYaw(draw.normal(size=3)).ToQuaternion().wxyz(), draw.normal(size=3 + 6 + 12)])
    poses = []
    for p in (ffp, back):
        ctx = p.plant.CreateDefaultContext()
        p.set_robot_state(ctx, x)
        np.testing.assert_array_equal(p.robot_state(ctx), x)
        poses.append(p.ee().CalcPoseInWorld(ctx).GetAsMatrix4())
    np.testing.assert_array_equal(poses[0], poses[1])


def test_the_ee_offset_composes_with_the_named_frame(package):
    """(d) With ee_offset, E = the named frame C composed with X_CE: Drake's X_WE of the offset frame equals
    X_WC X_CE built here from the degrees (1e-12 m / rad), RobotModel's R_CE, p_CE include X_CE and its EE pose in B
    agrees with Drake's; a directive's add_frame works as ee_frame; the options' JSON carries the offset and old
    JSON without it reads as none."""
    offset = (0.02, -0.01, 0.12, 15.0, -30.0, 45.0)
    X_CE = RigidTransform(RollPitchYaw(np.radians(offset[3:])), np.array(offset[:3]))
    plain = _plant(package.dmd, ee_frame="tool0", options=DROP)
    ffp = _plant(package.dmd, ee_frame="arm::tool0", options=dataclasses.replace(DROP, ee_offset=offset))
    assert ffp.ee().name() == "tool0_offset"
    plant, ctx = ffp.plant, ffp.plant.CreateDefaultContext()
    draw = np.random.default_rng(7)
    q = draw.uniform(-2.5, 2.5, 6)
    x = np.concatenate([RollPitchYaw(draw.normal(size=3)).ToQuaternion().wxyz(), draw.normal(size=3), q,
                        np.zeros(12)])
    ffp.set_robot_state(ctx, x)
    world = plant.world_frame()
    X_WC = plant.CalcRelativeTransform(ctx, world, plant.GetFrameByName("tool0", ffp.instances[1]))
    X_WE = plant.CalcRelativeTransform(ctx, world, ffp.ee())
    np.testing.assert_allclose(X_WE.GetAsMatrix4(), (X_WC @ X_CE).GetAsMatrix4(), rtol=0, atol=1e-12)
    with_offset, without = robot_model(ffp), robot_model(plain)
    np.testing.assert_allclose(with_offset.R_CE, without.R_CE @ X_CE.rotation().matrix(), rtol=0, atol=1e-15)
    np.testing.assert_allclose(with_offset.p_CE, without.p_CE + without.R_CE @ X_CE.translation(), rtol=0, atol=1e-15)
    R_BE, p_BE = with_offset.ee_pose_in_base(q)
    X_BE = plant.CalcRelativeTransform(ctx, ffp.base_body().body_frame(), ffp.ee())
    np.testing.assert_allclose(R_BE, X_BE.rotation().matrix(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(p_BE, X_BE.translation(), rtol=0, atol=1e-12)
    # A frame of the directives (add_frame on tool0 at the same offset) is the same E.
    frame = ("- add_frame: {name: arm::grip, X_PF: {base_frame: arm::tool0, translation: [%r, %r, %r], "
             "rotation: !Rpy {deg: [%r, %r, %r]}}}\n" % offset)
    added = _plant(package.write("framed.dmd.yaml", directives(extra=frame)), ee_frame="grip", options=DROP)
    ctx2 = added.plant.CreateDefaultContext()
    added.set_robot_state(ctx2, x)
    np.testing.assert_allclose(added.ee().CalcPoseInWorld(ctx2).GetAsMatrix4(), X_WE.GetAsMatrix4(), rtol=0,
                               atol=1e-12)
    assert ModelOptions.from_json(ffp.options.to_json()) == ffp.options
    old = json.dumps({"packages": [[PACKAGE, str(package.root)]], "drop_world_weld": True})
    assert ModelOptions.from_json(old).ee_offset is None


def test_each_bad_directives_input_is_refused_in_one_line(package):
    """(e) Directives that do not parse, that name an unknown package or a file by a relative path, that leave the
    arm unwelded (two floating bodies), that keep the arm's world weld, without the EE frame, or with two frames of
    its name: one line each, naming what is wrong and what to do."""
    cases = [
        (package.write("bad.dmd.yaml", "directives:\n- add_model: {name: x\n"), ModelOptions(),
         "could not process the model directives .*Fix the directives"),
        (package.write("unknown.dmd.yaml", directives().replace(f"{PACKAGE}/base.sdf", "nowhere/base.sdf")), DROP,
         "unknown package 'nowhere'.*packages:"),
        (package.write("relative.dmd.yaml", directives().replace(f"package://{PACKAGE}/base.sdf", "base.sdf")), DROP,
         "'base.sdf'.*package://PACKAGE/PATH"),
        (package.write("unwelded.dmd.yaml", directives(weld=False)), DROP,
         r"2 floating bodies \(base::box, arm::base_link\).*add_weld"),
        (package.dmd, ModelOptions(), "0 floating bodies.*drop_world_weld"),
        (package.write("other.yaml", "model: free_floating_6dof\n"), ModelOptions(),
         "without a top-level `directives:`"),
    ]
    for model, options, match in cases:
        with pytest.raises(ModelError, match=match) as err:
            _plant(model, ee_frame="tool0", options=options)
        assert "\n" not in str(err.value), err.value
    with pytest.raises(ModelError, match="no frame named 'tool9'.*add_frame"):
        _plant(package.dmd, ee_frame="tool9", options=DROP)
    package.write("base.sdf", base_sdf('<frame name="tool0" attached_to="box"/>'))
    with pytest.raises(ModelError, match=r"frames named 'tool0' in several models \(base::tool0, arm::tool0\)"):
        _plant(package.dmd, ee_frame="tool0", options=DROP)
    scoped = _plant(package.dmd, ee_frame="arm::tool0", options=DROP)
    assert scoped.plant.GetModelInstanceName(scoped.ee().model_instance()) == "arm"


def test_with_a_target_the_robot_state_port_is_the_robots_part_of_the_plant_state(package):
    """(f) Base and arm beside the tumbling target: robot_state_port (a Selector) gives the plant state's entries
    named after the robot's instances, in order, at a random state; set_robot_state leaves the target's state."""
    builder = DiagramBuilder()
    ffp = _plant(package.dmd, builder, ee_frame="tool0", target="target_satellite", options=DROP)
    assert ffp.state_selector is not None and ffp.target not in ffp.instances
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant = ffp.plant
    pc = plant.GetMyMutableContextFromRoot(context)
    draw = np.random.default_rng(11)
    x = draw.normal(size=plant.num_multibody_states())
    for i in (ffp.instance, ffp.target):  # unit quaternions
        body = ffp.base_body() if i == ffp.instance else plant.get_body(plant.GetBodyIndices(i)[0])
        at = body.floating_positions_start()
        x[at:at + 4] /= np.linalg.norm(x[at:at + 4])
    plant.SetPositionsAndVelocities(pc, x)
    names = plant.GetStateNames(add_model_instance_prefix=True)
    robot = [k for k, name in enumerate(names) if name.split("_")[0] in ("base", "arm")]
    assert len(robot) == 2 * (7 + 6) - 1 and all(not names[k].startswith("target") for k in robot)
    out = ffp.robot_state_port().Eval(ffp.state_selector.GetMyContextFromRoot(context))
    np.testing.assert_array_equal(out, x[robot])
    np.testing.assert_array_equal(ffp.robot_state(pc), x[robot])
    target = plant.GetPositionsAndVelocities(pc, ffp.target)
    ffp.set_robot_state(pc, -x[robot])
    np.testing.assert_array_equal(ffp.robot_state(pc), -x[robot])
    np.testing.assert_array_equal(plant.GetPositionsAndVelocities(pc, ffp.target), target)


def test_a_directives_scenario_runs_as_the_packaged_model(package):
    """(c) paper_sec7_6dof with `model:` the directives file (the Table I base as an SDF box, the ROS arm with a
    massless root welded at X_PC = identity: the packaged 6-DoF model in two files) gives the packaged model's
    motion: after 20 ms of the closed loop (simulate) the states agree to 1e-9 (round-off of the URDF's rpy only, as
    in test_own_robot). Its traces, saved and loaded, rebuild its replay's plant with the arm's meshes."""
    package.write("urdf/arm.urdf", ros_urdf(LIGHT_ARM))
    dmd = package.write("light.dmd.yaml", directives((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    s = with_changes(load_scenario("paper_sec7_6dof"), model=str(dmd), ee_frame="tool0", drop_world_weld=True,
                     duration_s=0.02)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ours = simulate(s, progress=False)
        back = Traces.load(ours.save(package.root / "run.npz"))
        rp = _replay_plant(back.model_sdf, back.ee_frame, None, options=ModelOptions.from_json(back.model_options))
    packaged = simulate(with_changes(load_scenario("paper_sec7_6dof"), duration_s=0.02), progress=False)
    x0, x_ours, x_packaged = ours.robot_state[0], ours.robot_state[-1], packaged.robot_state[-1]
    assert ours.model_sdf == dmd.read_text() and np.abs(x_packaged - x0).max() > 1e-5  # moved far more than 1e-9
    np.testing.assert_allclose(x_ours, x_packaged, rtol=0, atol=1e-9)
    inspector = rp.ffp.scene_graph.model_inspector()
    meshes = [inspector.GetShape(g) for g in inspector.GetAllGeometryIds(Role.kIllustration)
              if isinstance(inspector.GetShape(g), Mesh)]
    assert len(rp.ffp.instances) == 2 and len(meshes) == len(LIGHT_ARM.links)
    assert all(Path(m.source().path()) == package.root / "meshes" / "link.obj" for m in meshes)


def test_a_campaign_perturbs_the_base_and_the_arm_of_a_directives_robot(package):
    """A campaign member's model (perturbation.perturbed_robot_model) draws factors for the base's body and every
    massive link of the arm, over both model instances; at zero uncertainty it is the nominal model exactly, at the
    default levels every body's mass moves (by at most its 10 %)."""
    from ffdrake.campaign.perturbation import Uncertainty, perturbed_robot_model
    from ffdrake.scenario import scenario_robot_model
    s = with_changes(load_scenario("paper_sec7_6dof"), model=str(package.dmd), ee_frame="tool0",
                     drop_world_weld=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        nominal = scenario_robot_model(s, "controller")
        same = perturbed_robot_model(s, 3, Uncertainty.zero())
        drawn = perturbed_robot_model(s, 3)
    masses = lambda m: np.array([m.base_mass] + [b.mass for b in m.bodies])  # noqa: E731
    massive = masses(nominal) > 0
    arm_links = [link.get("name") for link in ET.fromstring(ros_urdf(ARM)).iter("link")
                 if float(link.find("inertial/mass").get("value") if link.find("inertial/mass") is not None else 0)]
    assert list(drawn.factors) == ["box", *arm_links] and len(drawn.factors) == int(massive.sum())
    np.testing.assert_array_equal(masses(same.model), masses(nominal))
    ratio = masses(drawn.model)[massive] / masses(nominal)[massive]
    assert np.all(ratio != 1.0) and np.all(np.abs(ratio - 1.0) <= 0.10 + 1e-12)
