"""ffdrake.models and ffdrake.plant: the committed SDF files, how a model is named (packaged name, a path relative
to the scenario file, a user's SDF or URDF), Table I in the plant, the state helpers, and the ModelError messages for
models that cannot serve as a free-floating robot."""

from __future__ import annotations

import shutil
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix
from pydrake.systems.framework import DiagramBuilder

import ffdrake.models
from ffdrake import layouts
from ffdrake.models import MODELS_DIR, TABLE_I_LINKS, ChainSpec, chain_sdf, model_path, paper_6dof, paper_7dof
from ffdrake.plant import (
    ModelError,
    ModelOptions,
    PaperState,
    add_free_floating_plant,
    base_cube_side,
    get_paper_state,
    paper_state_from_vector,
    paper_state_to_vector,
    robot_model,
    set_paper_state,
    set_state_vector,
)
from ffdrake.campaign.perturbation import perturb_sdf, perturbed_robot_model
from ffdrake.errors import ScenarioError
from ffdrake.scenario import load_scenario, with_changes

# Table I of the paper, typed in from the paper (not from ffdrake.models): l [m], m [kg], (I_x, I_y, I_z) [kg m^2].
TABLE_I = {
    "base": (1.17, 375.0, (165.0, 280.0, 250.0)),
    "link1": (0.17, 5.1, (0.03, 0.03, 0.03)),
    "link2": (1.3, 18.8, (1.65, 0.64, 1.65)),
    "link3": (0.17, 8.9, (0.15, 0.03, 0.14)),
    "link4": (1.3, 12.0, (0.25, 0.03, 0.25)),
    "link5": (0.17, 11.7, (0.26, 0.03, 0.26)),
    "link6": (0.1, 5.5, (0.02, 0.02, 0.03)),
    "link7": (0.0, 4.7, (0.02, 0.01, 0.01)),
}
# The documented assumption (ffdrake.models docstring): Table I's moments are in a principal frame rotated by
# +90 deg about the link's x axis (so that the principal y axis lies along the link, the link's z).
R_LINK_PRINCIPAL = RotationMatrix.MakeXRotation(np.pi / 2).matrix()


# ---------------------------------------------------------------------------------------------------------------
# The model files.


@pytest.mark.parametrize("spec_fn", [paper_7dof, paper_6dof], ids=["7dof", "6dof"])
def test_committed_sdf_equals_generator_output(spec_fn):
    spec = spec_fn()
    path = MODELS_DIR / f"{spec.name}.sdf"
    assert path.is_file(), f"{path} is missing: run ffdrake.models.write_models()"
    assert path.read_text() == chain_sdf(spec), (
        f"{path} differs from chain_sdf({spec_fn.__name__}()): regenerate it with ffdrake.models.write_models()")
    assert model_path(spec.name).read_text() == path.read_text()  # the installed resource is that file


def urdf_of(sdf_text: str) -> str:
    """The robot of an ffdrake chain SDF as URDF, written from the SDF's XML (not from ffdrake.models): a link's
    pose relative to its parent link is the URDF joint's origin (the joint frame is the child link's frame in both,
    axes in that frame), the inertial pose is the inertial origin, the EE frame is Drake's URDF `<frame>`."""
    model = ElementTree.fromstring(sdf_text).find("model")

    def origin(pose) -> str:
        x = pose.text.split()
        return f'<origin xyz="{" ".join(x[:3])}" rpy="{" ".join(x[3:])}"/>'

    out = [f'<?xml version="1.0"?>\n<robot name="{model.get("name")}">']
    for link in model.findall("link"):
        inertial, inertia = link.find("inertial"), link.find("inertial/inertia")
        moments = " ".join(f'{e.tag}="{e.text}"' for e in inertia)
        out.append(f'<link name="{link.get("name")}"><inertial>{origin(inertial.find("pose"))}'
                   f'<mass value="{inertial.find("mass").text}"/><inertia {moments}/></inertial></link>')
    for joint in model.findall("joint"):
        child = joint.find("child").text
        pose = model.find(f"link[@name='{child}']/pose")
        assert pose.get("relative_to") == joint.find("parent").text  # the chain SDF's convention
        body = f'<parent link="{joint.find("parent").text}"/><child link="{child}"/>{origin(pose)}'
        if joint.get("type") == "revolute":
            lim = joint.find("axis/limit")
            body += (f'<axis xyz="{joint.find("axis/xyz").text}"/><limit lower="{lim.find("lower").text}" '
                     f'upper="{lim.find("upper").text}" effort="1e6" velocity="1e3"/>')
        out.append(f'<joint name="{joint.get("name")}" type="{joint.get("type")}">{body}</joint>')
    frame = model.find("frame")
    xyz_rpy = frame.find("pose").text.split()
    out.append(f'<frame name="{frame.get("name")}" link="{frame.get("attached_to")}" xyz="{" ".join(xyz_rpy[:3])}" '
               f'rpy="{" ".join(xyz_rpy[3:])}"/>\n</robot>\n')
    return "\n".join(out)


def test_packaged_models_resolve_through_the_installed_package_not_the_source_tree(monkeypatch, tmp_path):
    """model_path finds a packaged model by name in the installed package ffdrake.sdf (importlib.resources), so
    that a wheel's install finds it too: pointing the generator's source folder MODELS_DIR elsewhere changes
    nothing, and the current directory plays no part."""
    expected = {name: model_path(name).read_text() for name in ("free_floating_7dof", "free_floating_6dof")}
    monkeypatch.setattr(ffdrake.models, "MODELS_DIR", tmp_path / "no_models_here")
    monkeypatch.chdir(tmp_path)
    for name, text in expected.items():
        path = model_path(name)
        assert path.is_absolute() and path.name == f"{name}.sdf" and path.read_text() == text
        assert Path(ffdrake.models.resources.files("ffdrake.sdf")) == path.parent
    assert add_free_floating_plant(DiagramBuilder(), "free_floating_6dof").n == 6


def test_bad_model_names_are_refused_in_one_line(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cases = [("no_such_robot", "no packaged model named 'no_such_robot'"),
             ("robots/nothing.sdf", f"model file {tmp_path / 'robots' / 'nothing.sdf'} does not exist"),
             (tmp_path / "arm.xml", f"model file {tmp_path / 'arm.xml'} is neither SDF (.sdf) nor URDF (.urdf)")]
    for model, message in cases:
        with pytest.raises(ModelError) as err:
            add_free_floating_plant(DiagramBuilder(), model)
        assert str(err.value).startswith(message) and "\n" not in str(err.value), err.value
        assert "free_floating_7dof" in str(err.value) or "neither" in str(err.value)  # says what would work


@pytest.mark.parametrize("spec_fn", [paper_7dof, paper_6dof], ids=["7dof", "6dof"])
def test_a_urdf_loads_as_the_same_robot_as_its_sdf(tmp_path, spec_fn):
    """The same robot written as SDF and as URDF (urdf_of): Drake's two parsers give the same plant. Compared at a
    random state: the mass matrix, the EE frame's pose and the joint limits. Both files hold the same decimal
    numbers and both formats compose poses as Rz(yaw) Ry(pitch) Rx(roll), so they agree to rounding (1e-12,
    relative to the largest entry); a swapped axis or a frame on the wrong side of a joint would be off by >0.01."""
    sdf_text = chain_sdf(spec_fn())
    (tmp_path / "arm.sdf").write_text(sdf_text)
    (tmp_path / "arm.urdf").write_text(urdf_of(sdf_text))
    a = add_free_floating_plant(DiagramBuilder(), tmp_path / "arm.sdf")
    b = add_free_floating_plant(DiagramBuilder(), tmp_path / "arm.urdf")
    assert a.model_file == tmp_path / "arm.sdf" and b.model_file == tmp_path / "arm.urdf"
    assert b.model_text == (tmp_path / "arm.urdf").read_text()
    c = add_free_floating_plant(DiagramBuilder(), model_text=b.model_text)  # URDF text, as replays load it
    assert a.n == b.n == c.n == len(spec_fn().axes) - len(spec_fn().welded)
    rng = np.random.default_rng(7)
    x = np.concatenate([[1.0, 0, 0, 0], rng.normal(size=3), rng.uniform(-1, 1, a.n), rng.normal(size=6 + a.n)])
    results = []
    for ffp in (a, b, c):
        ctx = ffp.plant.CreateDefaultContext()
        set_state_vector(ffp, ctx, x)
        X_WE = ffp.plant.GetFrameByName("ee", ffp.instance).CalcPoseInWorld(ctx).GetAsMatrix4()
        m = robot_model(ffp)
        results.append((ffp.plant.CalcMassMatrix(ctx), X_WE, m.q_lower, m.q_upper, m.joint_names))
    for other in results[1:]:
        np.testing.assert_allclose(other[0], results[0][0], rtol=0, atol=1e-12 * np.abs(results[0][0]).max())
        np.testing.assert_allclose(other[1], results[0][1], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(other[2], results[0][2])
        np.testing.assert_array_equal(other[3], results[0][3])
        assert other[4] == results[0][4]


def _scenario_with_models(folder: Path, **models: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "s.yaml"
    path.write_text("".join(f"{key}: {value}\n" for key, value in models.items()))
    return path


def test_scenario_model_paths_are_relative_to_the_scenario_file(tmp_path, monkeypatch):
    """A user's scenario names its own SDF and URDF relative to its folder, whatever the current directory; a
    packaged name stays a name; the Scenario holds the files' absolute paths, so the plant loads them from anywhere."""
    robots = tmp_path / "robots"
    robots.mkdir()
    shutil.copy(model_path("free_floating_7dof"), robots / "arm.sdf")
    (robots / "arm.urdf").write_text(urdf_of(model_path("free_floating_7dof").read_text()))
    path = _scenario_with_models(tmp_path / "scenarios", model="../robots/arm.sdf",
                                 controller_model="../robots/arm.urdf")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    s = load_scenario(path)
    assert s.model == str(robots / "arm.sdf") and s.controller_model == str(robots / "arm.urdf")
    assert add_free_floating_plant(DiagramBuilder(), s.controller_model).model_file == robots / "arm.urdf"
    # a campaign perturbs the URDF controller model as the SDF of the same robot: the same bodies, the same draws
    assert perturbed_robot_model(s, 1).factors == perturb_sdf((robots / "arm.sdf").read_text(), 1).factors
    packaged = load_scenario(_scenario_with_models(tmp_path / "p", model="free_floating_6dof",
                                                   q0_deg="[0, 60, -60, 0, 30, 0]"))
    assert packaged.model == "free_floating_6dof"
    # A scenario built in code resolves against the current directory.
    monkeypatch.chdir(robots)
    assert with_changes(s, controller_model="arm.sdf").controller_model == "arm.sdf"
    monkeypatch.chdir(elsewhere)
    with pytest.raises(ScenarioError, match=f"'controller_model': model file {elsewhere / 'arm.sdf'} does not exist"):
        with_changes(s, controller_model="arm.sdf")


@pytest.mark.parametrize("key", ["model", "controller_model"])
def test_a_missing_model_file_is_refused_naming_the_key_and_the_path(tmp_path, monkeypatch, key):
    monkeypatch.chdir(tmp_path)
    path = _scenario_with_models(tmp_path / "scenarios", **{key: "robots/missing.urdf"})
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    message = str(err.value)
    assert message.startswith(f"scenario {path}: '{key}': model file {tmp_path / 'scenarios' / 'robots' / 'missing.urdf'}"
                              " does not exist"), message
    assert "\n" not in message


def test_both_models_load(robot7, robot6):
    for r, n in ((robot7, 7), (robot6, 6)):
        plant = r.ffp.plant
        assert r.ffp.n == n and r.model.n == n
        state = layouts.plant_state(n)
        assert plant.num_positions() == state.span("base_quaternion", "q").stop
        assert plant.num_velocities() == state.size - plant.num_positions()
        assert plant.time_step() == 0.0  # continuous plant by default
        floating = list(plant.GetFloatingBaseBodies())
        assert len(floating) == 1 and plant.get_body(floating[0]).name() == "base"
        assert plant.HasFrameNamed("ee", r.ffp.instance)


def test_revolute_joint_counts(robot7, robot6):
    def kinds(r):
        out = {}
        for ji in r.ffp.plant.GetJointIndices(r.ffp.instance):
            j = r.ffp.plant.get_joint(ji)
            out.setdefault(j.type_name(), []).append(j.name())
        return out

    k7, k6 = kinds(robot7), kinds(robot6)
    assert k7["revolute"] == [f"joint{i}" for i in range(1, 8)]
    assert "weld" not in k7
    assert k6["revolute"] == ["joint1", "joint2", "joint4", "joint5", "joint6", "joint7"]
    assert k6["weld"] == ["joint3"]  # the 6-DoF variant welds joint 3 (Section III's non-redundant case)
    assert robot7.model.joint_names == k7["revolute"] and robot6.model.joint_names == k6["revolute"]


@pytest.mark.parametrize("strip_effort", [False, True], ids=["sdf", "sdf_without_effort"])
def test_every_revolute_joint_is_actuated_in_joint_order(strip_effort):
    """Each revolute joint has an actuator (the SDF parser adds one per <effort> limit; add_free_floating_plant
    adds the missing ones), in joint order: the actuation matrix is [0; I]. A passive simulation must therefore
    fix the actuation input port to zeros."""
    for spec in (paper_7dof(), paper_6dof()):
        text = chain_sdf(spec)
        if strip_effort:
            text = text.replace("<effort>1e6</effort>", "")
            assert "<effort>" not in text
        ffp = _load_text(text)
        B = ffp.plant.MakeActuationMatrix()
        np.testing.assert_array_equal(B, np.vstack([np.zeros((6, ffp.n)), np.eye(ffp.n)]))


@pytest.mark.parametrize("which", ["7dof", "6dof"])
def test_masses_and_inertias_equal_table_I(robot7, robot6, which):
    r = robot7 if which == "7dof" else robot6
    plant, ctx = r.ffp.plant, r.context
    total = 0.0
    for name, (length, mass, moments) in TABLE_I.items():
        body = plant.GetBodyByName(name, r.ffp.instance)
        M = body.CalcSpatialInertiaInBodyFrame(ctx)
        com = np.asarray(M.get_com())
        I_com = M.Shift(com).CalcRotationalInertia().CopyToFullMatrix3()
        # Masses are parsed from their decimal text: exact.
        assert M.get_mass() == mass, name
        total += mass
        if name == "base":
            I_principal = I_com  # the base frame is the principal frame at the CoM (frame B of the paper)
            np.testing.assert_allclose(com, 0.0, atol=0.0)
        else:
            I_principal = R_LINK_PRINCIPAL.T @ I_com @ R_LINK_PRINCIPAL
            # CoM at mid-length on the link's z axis (documented assumption).
            np.testing.assert_allclose(com, [0.0, 0.0, length / 2], atol=1e-15)
        # 1e-12 relative to the largest moment (280): the only arithmetic is Drake's unit-inertia storage and
        # the rotation by cos(pi/2) = 6e-17, both at the ulp level; a swapped axis would be off by >= 0.01.
        np.testing.assert_allclose(I_principal, np.diag(moments), atol=1e-12 * 280, err_msg=name)
    # The numeric model carries the same total mass (441.7 kg).
    assert total == pytest.approx(441.7, abs=1e-12)
    assert r.model.total_mass == pytest.approx(total, rel=1e-14)


@pytest.mark.parametrize("which", ["7dof", "6dof"])
def test_link_lengths_equal_table_I(robot7, robot6, which):
    """At q = 0, link i+1's frame (on joint i+1) sits at l_i along link i's z axis, the EE frame at l_7 = 0 on
    link 7, and joint 1 on the base's +y face (half the base side 1.17 m from its centre)."""
    r = robot7 if which == "7dof" else robot6
    plant = r.ffp.plant
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, np.concatenate([[1.0, 0, 0, 0], np.zeros(3), np.zeros(r.n)]))
    frames = [plant.GetBodyByName(f"link{i}", r.ffp.instance).body_frame() for i in range(1, 8)]
    frames.append(plant.GetFrameByName("ee", r.ffp.instance))
    lengths = [TABLE_I[f"link{i}"][0] for i in range(1, 8)]
    for i in range(7):
        p = plant.CalcRelativeTransform(ctx, frames[i], frames[i + 1]).translation()
        # 1e-14: sums of a few O(1) products of exact rotations.
        np.testing.assert_allclose(p, [0.0, 0.0, lengths[i]], atol=1e-14, err_msg=f"link{i + 1}")
    base = plant.GetBodyByName("base", r.ffp.instance).body_frame()
    p1 = plant.CalcRelativeTransform(ctx, base, frames[0]).translation()
    assert p1[1] == pytest.approx(TABLE_I["base"][0] / 2, abs=1e-15)


def test_gravity_is_zero(robot):
    plant = robot.ffp.plant
    np.testing.assert_array_equal(plant.gravity_field().gravity_vector(), np.zeros(3))
    # Functionally: at rest (any pose and q), the accelerations are exactly zero (no gravity, no actuation).
    ctx = plant.CreateDefaultContext()
    plant.get_actuation_input_port().FixValue(ctx, np.zeros(plant.num_actuators()))
    q = np.linspace(-1.0, 1.0, robot.n)
    plant.SetPositions(ctx, np.concatenate([[0.5, 0.5, -0.5, 0.5], [1.0, 2.0, 3.0], q]))
    xdot = plant.EvalTimeDerivatives(ctx).CopyToVector()
    np.testing.assert_array_equal(xdot, np.zeros_like(xdot))


# ---------------------------------------------------------------------------------------------------------------
# The state helpers.


def _random_paper_state(draw, model) -> PaperState:
    R, p, q, v = draw.state(model)
    return PaperState(R_WB=R, p_WB=p, nu_b=v[:6], q=q, qdot=v[6:])


def test_paper_state_round_trip(robot, draw):
    plant = robot.ffp.plant
    ctx = plant.CreateDefaultContext()
    for _ in range(3):
        s = _random_paper_state(draw, robot.model)
        set_paper_state(robot.ffp, ctx, s)
        t = get_paper_state(robot.ffp, ctx)
        # 1e-14: the only arithmetic is rotation <-> quaternion and R^T (R x) on O(1) numbers (few ulps).
        for name in ("R_WB", "p_WB", "nu_b", "q", "qdot"):
            np.testing.assert_allclose(getattr(t, name), getattr(s, name), atol=1e-14, err_msg=name)
        np.testing.assert_allclose(t.v, s.v, atol=1e-14)
        # The Drake state written is the declared layout [quat_WB; p_WB; q; w_WB_W; v_WBo_W; qdot].
        x = plant.GetPositionsAndVelocities(ctx)
        n = robot.n
        at = layouts.plant_state(n).slices
        assert layouts.plant_state(n).size == x.size
        np.testing.assert_allclose(RotationMatrix(Quaternion(x[at["base_quaternion"]])).matrix(), s.R_WB, atol=1e-14)
        np.testing.assert_allclose(x[at["base_position"]], s.p_WB, atol=0.0)
        np.testing.assert_allclose(x[at["q"]], s.q, atol=0.0)
        np.testing.assert_allclose(x[at["base_angular_velocity"]], s.R_WB @ s.nu_b[3:], atol=1e-14)
        np.testing.assert_allclose(x[at["base_linear_velocity"]], s.R_WB @ s.nu_b[:3], atol=1e-14)
        np.testing.assert_allclose(x[at["qdot"]], s.qdot, atol=0.0)
        np.testing.assert_allclose(paper_state_to_vector(paper_state_from_vector(x, n)), x, atol=1e-14)


def test_set_state_vector_normalises_nearly_unit_quaternion(robot7, rng):
    ffp, n = robot7.ffp, robot7.n
    ctx = ffp.plant.CreateDefaultContext()
    u = rng.normal(size=4)
    u /= np.linalg.norm(u)
    x = np.concatenate([u * (1.0 + 1e-9), rng.normal(size=3), rng.normal(size=n), rng.normal(size=6 + n)])
    set_state_vector(ffp, ctx, x)
    y = ffp.plant.GetPositionsAndVelocities(ctx)
    # 1e-15: normalisation by the computed norm leaves a unit quaternion along u to ~1 ulp.
    quat = layouts.BASE_POSE.slices["base_quaternion"]
    assert abs(np.linalg.norm(y[quat]) - 1.0) < 1e-15
    np.testing.assert_allclose(y[quat], u, atol=1e-15)
    np.testing.assert_array_equal(y[quat.stop:], x[quat.stop:])


def test_set_state_vector_refuses_non_unit_quaternion(robot7):
    ffp, n = robot7.ffp, robot7.n
    ctx = ffp.plant.CreateDefaultContext()
    before = ffp.plant.GetPositionsAndVelocities(ctx).copy()
    x = np.concatenate([[2.0, 0.0, 0.0, 0.0], np.zeros(3 + n + 6 + n)])
    with pytest.raises(ValueError, match="norm"):
        set_state_vector(ffp, ctx, x)
    np.testing.assert_array_equal(ffp.plant.GetPositionsAndVelocities(ctx), before)  # context untouched


# ---------------------------------------------------------------------------------------------------------------
# Bad models: ModelError with a helpful message.

SDF7 = chain_sdf(paper_7dof())


def _load_text(text: str, **kw):
    return add_free_floating_plant(DiagramBuilder(), model_text=text, **kw)


@pytest.mark.parametrize("text", [
    "<sdf version='1.9'><model name='broken'><link name='base'>",  # not XML
    SDF7.replace("<child>link2</child>", "<child>nolink</child>"),  # XML, but not valid SDF
], ids=["xml", "sdf"])
def test_unparseable_sdf_is_refused(text):
    with pytest.raises(ModelError, match="could not parse") as err:
        _load_text(text)
    assert "Fix the SDF" in str(err.value)


def test_base_welded_to_world_is_refused():
    text = SDF7.replace("  </model>", '    <joint name="to_world" type="fixed"><parent>world</parent>'
                                      "<child>base</child></joint>\n  </model>")
    with pytest.raises(ModelError, match="0 floating bodies") as err:
        _load_text(text)
    assert "Remove any joint from the world" in str(err.value)


def test_second_floating_body_is_refused():
    text = SDF7.replace("  </model>", '    <link name="debris"><inertial><mass>1</mass></inertial></link>\n'
                                      "  </model>")
    with pytest.raises(ModelError, match="2 floating bodies"):
        _load_text(text)


def test_five_revolute_joints_are_refused():
    spec = ChainSpec(links=TABLE_I_LINKS[:5], axes=("z", "y", "z", "y", "z"), name="five_dof")
    with pytest.raises(ModelError, match="5 revolute joints") as err:
        _load_text(chain_sdf(spec))
    assert "at least 6" in str(err.value)
    # Seven links with two welds: also 5 revolute joints.
    with pytest.raises(ModelError, match="5 revolute joints"):
        _load_text(chain_sdf(ChainSpec(welded=(2, 4), name="welded_twice")))


def test_missing_ee_frame_is_refused():
    text = "\n".join(line for line in SDF7.splitlines() if 'frame name="ee"' not in line)
    with pytest.raises(ModelError, match="no frame named 'ee'") as err:
        _load_text(text)
    assert "attached_to" in str(err.value)  # says how to add it
    with pytest.raises(ModelError, match="no frame named 'tool'"):
        add_free_floating_plant(DiagramBuilder(), "free_floating_7dof", ee_frame="tool")


def test_unsupported_joint_type_is_refused():
    text = SDF7.replace('name="joint2" type="revolute"', 'name="joint2" type="ball"')
    with pytest.raises(ModelError, match="unsupported types") as err:
        _load_text(text)
    assert "ball" in str(err.value) and "joint2" in str(err.value)


def test_a_prismatic_joint_is_refused_naming_it_and_how_to_weld_it():
    text = SDF7.replace('name="joint7" type="revolute"', 'name="joint7" type="prismatic"')
    with pytest.raises(ModelError, match=r"prismatic joints \['joint7'\]") as err:
        _load_text(text)
    assert "weld_joints: ['joint7']" in str(err.value) and len(str(err.value).splitlines()) == 1


def test_weld_joints_makes_a_prismatic_joint_the_weld_the_file_would_have():
    """weld_joints replaces the joint by a weld at its zero position: the robot equals the one whose file says
    type="fixed" (mass matrix and EE Jacobian at random states, to rounding: 1e-12 relative)."""
    from ffdrake import dynamics as dy
    prismatic = SDF7.replace('name="joint7" type="revolute"', 'name="joint7" type="prismatic"')
    welded = robot_model(_load_text(prismatic, options=ModelOptions(weld_joints=("joint7",))))
    fixed = robot_model(_load_text(SDF7.replace('name="joint7" type="revolute"', 'name="joint7" type="fixed"')))
    assert welded.n == fixed.n == 6
    rng = np.random.default_rng(7)
    for _ in range(3):
        q, v, wxyz = rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 12), rng.normal(size=4)
        R = RotationMatrix(Quaternion(wxyz / np.linalg.norm(wxyz))).matrix()
        kw, kf = welded.kinematics(R, np.zeros(3), q, v), fixed.kinematics(R, np.zeros(3), q, v)
        Hw, Hf = dy.mass_matrix(kw), dy.mass_matrix(kf)
        assert np.allclose(Hw, Hf, rtol=0, atol=1e-12 * np.abs(Hf).max())
        Jw, Jf = dy.ee_jacobian(kw), dy.ee_jacobian(kf)
        assert np.allclose(Jw, Jf, rtol=0, atol=1e-12 * np.abs(Jf).max())
    with pytest.raises(ModelError, match=r"weld_joints names 'fingers', which is no joint") as err:
        _load_text(prismatic, options=ModelOptions(weld_joints=("fingers",)))
    assert len(str(err.value).splitlines()) == 1


def test_error_for_model_text_does_not_blame_the_packaged_file():
    """With model_text, the message must not name a file that was not read: the error reads 'model
    .../models/sdf/free_floating_7dof.sdf has 5 revolute joints' although the packaged 7-DoF file has 7."""
    spec = ChainSpec(links=TABLE_I_LINKS[:5], axes=("z", "y", "z", "y", "z"), name="five_dof")
    with pytest.raises(ModelError) as err:
        _load_text(chain_sdf(spec))
    packaged = str(model_path("free_floating_7dof"))
    assert packaged not in str(err.value), (
        "BUG (ffdrake/plant.py add_free_floating_plant): with model_text the ModelError names the packaged file "
        f"{packaged} (the default model_file), which was not parsed: {err.value}")


def test_robot_model_refuses_bad_redundant_joints(robot7, robot6):
    assert robot7.model.redundant == (2,)  # joint 3 by default (footnote 3's T_r)
    assert robot6.model.redundant == ()
    for bad, words in [((), "need 1 distinct"), ((1, 2), "need 1 distinct"), ((7,), "must lie in 0..6"),
                       ((-1,), "must lie in 0..6")]:
        with pytest.raises(ValueError, match=words.replace(".", r"\.")):
            robot_model(robot7.ffp, redundant=bad)
    with pytest.raises(ValueError, match="need 0 distinct"):
        robot_model(robot6.ffp, redundant=(0,))
    assert robot_model(robot7.ffp, redundant=(4,)).redundant == (4,)


def _sdf_base_box(text: str) -> list[float]:
    """The <box><size> of the link named "base", read from the SDF's XML (independently of Drake)."""
    base = next(link for link in ElementTree.fromstring(text).iter("link") if link.get("name") == "base")
    return [float(v) for v in base.find(".//box/size").text.split()]


@pytest.mark.parametrize("name", ["free_floating_7dof", "free_floating_6dof"])
def test_base_cube_side_is_the_sdf_box(name):
    text = model_path(name).read_text()
    box = _sdf_base_box(text)
    assert len(set(box)) == 1  # the packaged bases are cubes
    assert base_cube_side(name) == box[0]  # the same decimal number parsed twice: equal exactly
    # Another side in the model text is read, not a constant.
    assert base_cube_side(model_text=text.replace("<size>1.17 1.17 1.17</size>", "<size>0.9 0.9 0.9</size>")) == 0.9


@pytest.mark.parametrize("shape", ["<sphere><radius>0.5</radius></sphere>",
                                   "<cylinder><radius>0.5</radius><length>1.0</length></cylinder>",
                                   "<box><size>1.0 1.2 1.0</size></box>"])
def test_base_cube_side_refuses_a_base_that_is_not_a_cube(shape):
    text = model_path("free_floating_7dof").read_text()
    box = "<box><size>1.17 1.17 1.17</size></box>"
    assert box in text
    with pytest.raises(ModelError, match="give thrusters.size_m in the scenario") as err:
        base_cube_side(model_text=text.replace(box, shape))
    assert "\n" not in str(err.value)


def test_the_robots_own_bodies_do_not_touch():
    """Collision shapes of non-adjacent links that overlap (a description's spheres and cylinders) give no contact:
    the dynamics of ffdrake.dynamics have none. A 1 m sphere on every link overlaps every other; Drake alone (the
    same text, Parser and Finalize, adjacent pairs filtered only) finds the overlaps."""
    import re

    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    text = re.sub(r'(<link name="[^"]+">)', r'\1<collision name="ball"><geometry><sphere><radius>1.0</radius>'
                  r'</sphere></geometry></collision>', SDF7)

    def penetrations(builder, plant, scene_graph):
        diagram = builder.Build()
        context = diagram.CreateDefaultContext()
        query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
        return query.ComputePointPairPenetration()

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.0), builder)
    Parser(plant).AddModelsFromString(text, "sdf")
    plant.Finalize()
    assert len(penetrations(builder, plant, scene_graph)) > 0  # the overlaps are there for Drake alone

    builder = DiagramBuilder()
    ffp = add_free_floating_plant(builder, model_text=text)
    assert penetrations(builder, ffp.plant, ffp.scene_graph) == []
