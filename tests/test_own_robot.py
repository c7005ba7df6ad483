"""A robot of one's own in the ROS style: a URDF in a package (package.xml, meshes named by package:// URIs) whose
root is welded to a `world` link and whose end-effector frame is `tool0`. Built here from the packaged 6-DoF model's
chain, so the plant it gives must move as the packaged model does."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from pydrake.geometry import Mesh, Role
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.framework import DiagramBuilder

from ffdrake.errors import ModelError, ScenarioError
from ffdrake.models import BASE_SIDE, model_path, paper_6dof
from ffdrake.plant import ModelOptions, add_free_floating_plant
from ffdrake.scenario import build_diagram, load_scenario, with_changes
from ffdrake.simulation import simulate
from ffdrake.traces import Traces
from ffdrake.visualize import _replay_plant

PACKAGE = "my_arm_description"
CUBE_OBJ = "\n".join(["# a unit cube"] + [f"v {x} {y} {z}" for x in (-.5, .5) for y in (-.5, .5) for z in (-.5, .5)]
                     + ["f 1 2 4 3", "f 5 7 8 6", "f 1 5 6 2", "f 3 4 8 7", "f 1 3 7 5", "f 2 6 8 4", ""])


def _inertial(mass, moments, xyz="0 0 0", rpy="0 0 0"):
    ixx, iyy, izz = moments
    return (f'<inertial><origin xyz="{xyz}" rpy="{rpy}"/><mass value="{mass!r}"/>'
            f'<inertia ixx="{ixx!r}" iyy="{iyy!r}" izz="{izz!r}" ixy="0" ixz="0" iyz="0"/></inertial>')


def ros_urdf(spec=None) -> str:
    """The chain of `spec` (default the packaged 6-DoF model's) as a ROS-style URDF: `world` welded to `base_link`,
    a mesh per link named by a package:// URI, the last link's end frame a link `tool0` on a fixed joint."""
    spec = spec or paper_6dof()
    mesh = (f'<visual><geometry><mesh filename="package://{PACKAGE}/meshes/link.obj" scale="0.1 0.1 0.1"/>'
            '</geometry></visual>')
    out = [f'<robot name="{spec.name}_ros">', '<link name="world"/>',
           f'<link name="base_link">{_inertial(spec.base_mass, spec.base_moments)}<visual><geometry><box size="'
           f'{BASE_SIDE} {BASE_SIDE} {BASE_SIDE}"/></geometry></visual></link>',
           '<joint name="world_joint" type="fixed"><parent link="world"/><child link="base_link"/></joint>']
    turn = math.radians(spec.mount_yaw_deg)
    rpy = RollPitchYaw(RotationMatrix.MakeXRotation(-math.pi / 2) @ RotationMatrix.MakeZRotation(turn)).vector()
    parent = "base_link"
    origin = (" ".join(repr(float(x)) for x in spec.mount_xyz), " ".join(repr(float(x)) for x in rpy))
    for i, (link, axis) in enumerate(zip(spec.links, spec.axes)):
        name = f"link{i + 1}"
        c = link.length * spec.com_fractions[i]
        out.append(f'<link name="{name}">{_inertial(link.mass, link.moments, f"0 0 {c!r}", f"{math.pi / 2!r} 0 0")}'
                   f'{mesh}</link>')
        kind = "fixed" if i in spec.welded else "revolute"
        limit = '<limit lower="-2.9" upper="2.9" effort="1e6" velocity="1e3"/>' if kind == "revolute" else ""
        ax = '<axis xyz="0 0 1"/>' if axis == "z" else '<axis xyz="0 1 0"/>'
        out.append(f'<joint name="joint{i + 1}" type="{kind}"><parent link="{parent}"/><child link="{name}"/>'
                   f'<origin xyz="{origin[0]}" rpy="{origin[1]}"/>{ax if kind == "revolute" else ""}{limit}</joint>')
        parent, origin = name, (f"0 0 {link.length!r}", "0 0 0")
    out += ['<link name="tool0"/>',
            f'<joint name="tool0_joint" type="fixed"><parent link="{parent}"/><child link="tool0"/>'
            f'<origin xyz="{origin[0]}" rpy="0 0 0"/></joint>', "</robot>", ""]
    return "\n".join(out)


@pytest.fixture
def ros_package(tmp_path) -> Path:
    """tmp/PACKAGE/{package.xml, meshes/link.obj, urdf/arm.urdf}; the URDF's path."""
    root = tmp_path / PACKAGE
    (root / "meshes").mkdir(parents=True)
    (root / "urdf").mkdir()
    (root / "package.xml").write_text(f'<?xml version="1.0"?><package format="2"><name>{PACKAGE}</name>'
                                      '<version>0.1.0</version><description>test arm</description>'
                                      '<maintainer email="a@b.c">a</maintainer><license>BSD</license></package>')
    (root / "meshes" / "link.obj").write_text(CUBE_OBJ)
    (root / "urdf" / "arm.urdf").write_text(ros_urdf())
    return root / "urdf" / "arm.urdf"


def _scenario(urdf: Path, **changes):
    return with_changes(load_scenario("paper_sec7_6dof"), model=str(urdf), **{"duration_s": 0.02, **changes})


def test_without_the_options_each_wall_is_one_line(ros_package, tmp_path):
    """The world weld and the EE frame's name each refuse the model in one line that names the option; a URDF moved
    out of its package (no package.xml above it) names its unknown package and how to give it."""
    with pytest.raises(ModelError, match="floating bodies") as err:
        build_diagram(_scenario(ros_package, ee_frame="tool0"))
    assert len(str(err.value).splitlines()) == 1
    with pytest.raises(ModelError, match="no frame named 'ee'.*ee_frame"), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the weld's removal, said before the frame is looked for
        build_diagram(_scenario(ros_package, drop_world_weld=True))
    alone = tmp_path / "alone.urdf"
    alone.write_text(ros_package.read_text())
    with pytest.raises(ModelError, match=f"{PACKAGE}.*packages:"):
        build_diagram(_scenario(alone, ee_frame="tool0", drop_world_weld=True))


def test_a_ros_arm_runs_as_the_packaged_model_does(ros_package, tmp_path):
    """With drop_world_weld (one warning line) and ee_frame: tool0, the URDF of the packaged 6-DoF chain gives the
    packaged model's motion: 20 ms of paper_sec7_6dof agree to 1e-9 in the state (the same bodies, poses and
    inertias written in another format: round-off of the URDF's rpy only). Its meshes resolve through its own
    package.xml, and through `packages:` when the file is outside the package."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ros = simulate(_scenario(ros_package, ee_frame="tool0", drop_world_weld=True), progress=False)
    dropped = [str(w.message) for w in caught if "drop_world_weld" in str(w.message)]
    assert len(dropped) >= 1 and "'world_joint'" in dropped[0] and "'base_link' floats" in dropped[0]
    packaged = simulate(with_changes(load_scenario("paper_sec7_6dof"), duration_s=0.02), progress=False)
    assert ros.stop_reason == packaged.stop_reason == "duration reached"
    np.testing.assert_allclose(ros.state, packaged.state, rtol=0, atol=1e-9)
    options = ModelOptions.from_json(ros.model_options)
    assert options.drop_world_weld and dict(options.packages) == {PACKAGE: str(ros_package.parent.parent)}
    alone = tmp_path / "elsewhere" / "arm.urdf"
    alone.parent.mkdir()
    alone.write_text(ros_package.read_text())
    s = _scenario(alone, ee_frame="tool0", drop_world_weld=True, packages={PACKAGE: str(ros_package.parent.parent)})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert build_diagram(s).ffp.n == 6


def test_the_replay_of_saved_traces_finds_the_meshes(ros_package, tmp_path):
    """Traces saved and loaded carry the model's options: the replay's plant has each link's mesh, its file the
    package's obj."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tr = simulate(_scenario(ros_package, ee_frame="tool0", drop_world_weld=True, duration_s=0.005),
                      progress=False)
        back = Traces.load(tr.save(tmp_path / "run.npz"))
        rp = _replay_plant(back.model_sdf, back.ee_frame, None, options=ModelOptions.from_json(back.model_options))
    inspector = rp.ffp.scene_graph.model_inspector()
    meshes = [inspector.GetShape(g) for g in inspector.GetAllGeometryIds(Role.kIllustration)
              if isinstance(inspector.GetShape(g), Mesh)]
    obj = ros_package.parent.parent / "meshes" / "link.obj"
    assert len(meshes) == len(paper_6dof().links) and all(Path(m.source().path()) == obj for m in meshes)


def test_drop_world_weld_on_a_model_without_one_is_refused():
    with pytest.raises(ModelError, match="drop_world_weld is set but no joint welds"):
        add_free_floating_plant(DiagramBuilder(), model_path("free_floating_6dof"),
                                options=ModelOptions(drop_world_weld=True))


def test_a_package_folder_that_does_not_exist_is_refused_naming_it(tmp_path):
    with pytest.raises(ScenarioError, match=f"'packages.{PACKAGE}'"):
        with_changes(load_scenario("paper_sec7_6dof"), packages={PACKAGE: str(tmp_path / "nowhere")})


def test_the_own_package_is_the_first_package_xml_with_a_name_above_the_file(ros_package):
    """A package.xml without a <name> (another tool's) between the file and its package is passed over."""
    from ffdrake.plant import own_package

    (ros_package.parent / "package.xml").write_text("<package><version>1</version></package>")
    assert own_package(ros_package) == (PACKAGE, str(ros_package.parent.parent))
    assert own_package(ros_package.parent.parent.parent / "x.urdf") is None  # outside the package: none above
