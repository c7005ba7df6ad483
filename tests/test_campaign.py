"""ffdrake.campaign and `ffdrake montecarlo`: uncertain models, campaigns through executors, resume, failures,
sweeps.

Campaigns here are reduced (a few members, a fraction of a second of simulated time): what is tested is the
machinery (seeding, executors, files, resume, failure handling), which does not depend on the length of a run.
The paper-sized campaign (20 members, full step response) is in docs/campaigns.md (its committed results: docs/measurements/campaign).

Tolerances:
* Same seed, same results across executors: exact equality of the member records (JSON floats round-trip
  exactly). Each member is a deterministic function of (scenario, member seed): the same Drake build on the same
  machine computes the same floating-point operations whichever process runs it.
* Zero uncertainty: the controller's model is the regenerated SDF with every factor exactly 1.0, so it holds the
  same doubles as the nominal one and the run is the same computation; we still allow 1e-6 mm (1 nm), far below
  the error-controlled integrator's accuracy (1e-8 relative on a state whose positions are ~1 m, i.e. ~10 nm),
  so that the test states "zero to integrator tolerance" and not "bitwise".
* Perturbed inertias against ChainSpec: 1e-12 relative (Drake reads the same decimal text; the differences come
  from its rotation of the inertia into the body frame only).
* The plant-parameter perturbation (perturbed_robot_model) against the SDF text's (perturb_sdf): 1e-12 relative
  (the same draws applied to the same doubles; the inertia's rotation between B and its SDF frame rounds at 1e-16).
  Of a ROS-style URDF of the 6-DoF chain against the packaged SDF: 1e-9 relative (the URDF's rpy written with repr
  go through Drake's URDF parser instead of the SDF one, as in tests/test_own_robot.py).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

from ffdrake import dynamics as dy
from ffdrake.campaign import executors, perturbation, records, runner, sweeps
from ffdrake.cli import main as cli_main
from ffdrake.errors import CampaignError, SingularConfigurationError
from ffdrake.models import Link, chain_sdf, model_path, paper_7dof
from ffdrake.plant import add_free_floating_plant, robot_model
from ffdrake.scenario import build_diagram, load_scenario, scenario_robot_model, with_changes
from ffdrake.scenario.start import scenario_plant
from ffdrake.traces import Traces
from test_own_robot import ros_package  # noqa: F401 (a fixture: a ROS-style URDF with package:// meshes)

DURATION_S = 0.5  # s: 51 logged samples of the arm moving towards the step (the machinery does not depend on it)
N_MEMBERS = 3
SEED = 7


@pytest.fixture(scope="module")
def scenario():
    return with_changes(load_scenario("paper_sec7"), duration_s=DURATION_S)


@pytest.fixture(scope="module")
def reference(tmp_path_factory, scenario):
    """A serial campaign every other executor and the resume tests are compared with."""
    out = tmp_path_factory.mktemp("reference")
    summary = runner.run_campaign(scenario, out, n=N_MEMBERS, seed=SEED, executor=executors.SerialExecutor(),
                                  progress=False)
    return out, summary


def member_records(out: Path) -> dict[str, dict]:
    return {p.stem: records.comparable(json.loads(p.read_text())) for p in sorted((out / "members").glob("*.json"))}


def table(out: Path, drop=("wall_s",)) -> list[dict]:
    with open(out / "members.csv") as fh:
        return [{k: v for k, v in row.items() if k not in drop} for row in csv.DictReader(fh)]


def load_model(text: str):
    builder = DiagramBuilder()
    ffp = add_free_floating_plant(builder, model_text=text)
    return builder, ffp, robot_model(ffp)


# ---------------------------------------------------------------------------------------------------------------
# Uncertain models.


@pytest.mark.parametrize("model, count", [  # members 0..count-1: the slow case extends the fast one's draws
    ("free_floating_7dof", 20), ("free_floating_6dof", 20),
    pytest.param("free_floating_7dof", 60, marks=(pytest.mark.slow, pytest.mark.timeout(120)))])
def test_generated_models_are_valid_and_within_bounds(model, count, caplog):
    nominal_text = model_path(model).read_text()
    nominal = {b.name: b for b in perturbation.read_inertials(nominal_text)}
    U = perturbation.Uncertainty()
    redraws = 0
    for k in range(count):
        pm = perturbation.perturb_sdf(nominal_text, perturbation.member_seed(SEED, k), U)
        assert list(pm.factors) == list(nominal), "every body, the base included, is perturbed"
        bodies = {b.name: b for b in perturbation.read_inertials(pm.sdf)}
        for name, f in pm.factors.items():
            nom, new = nominal[name], bodies[name]
            assert 1 - U.mass <= f.mass <= 1 + U.mass
            assert all(1 - U.inertia <= x <= 1 + U.inertia for x in f.moments)
            assert 1 - U.com <= f.com <= 1 + U.com
            assert new.mass == pytest.approx(nom.mass * f.mass, rel=1e-15)
            np.testing.assert_allclose(new.principal_moments, nom.principal_moments * np.array(f.moments),
                                       rtol=1e-15)
            assert perturbation.satisfies_triangle(new.principal_moments), \
                f"{name}: moments break the triangle inequality"
            if np.linalg.norm(nom.com) > 0:
                np.testing.assert_allclose(new.com, nom.com * f.com, rtol=1e-15)
            else:  # the base (frame B at its CoM) and link 7 (length 0): no additive offset by default
                assert f.com == 1.0 and not any(f.com_shift_m)
                np.testing.assert_array_equal(new.com, nom.com)
            redraws += f.redraws
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="drake"):
            builder, ffp, m = load_model(pm.sdf)
        assert not [r for r in caplog.records if "inertia" in r.getMessage()], caplog.text
        plant = ffp.plant
        for bi in plant.GetBodyIndices(ffp.instance):
            body = plant.get_body(bi)
            assert body.default_spatial_inertia().IsPhysicallyValid(), body.name()
        assert m.base_mass == pytest.approx(nominal["base"].mass * pm.factors["base"].mass, rel=1e-15)
    assert redraws > 0, "the long links' draws do break the triangle inequality sometimes: redraws are exercised"


def test_drake_warnings_about_invalid_inertia_are_seen(caplog):
    """The control of the test above: a model breaking the triangle inequality does make Drake warn."""
    text = chain_sdf(paper_7dof())
    bad = text.replace("<ixx>0.02</ixx><iyy>0.01</iyy><izz>0.01</izz>", "<ixx>0.05</ixx><iyy>0.01</iyy><izz>0.01</izz>")
    assert bad != text
    with caplog.at_level(logging.WARNING, logger="drake"):
        load_model(bad)
    assert [r for r in caplog.records if "inertia" in r.getMessage()]


def test_perturbation_means_what_the_docs_say():
    """The SDF perturbation equals the ChainSpec with the same factors applied: masses and Table I moments scaled,
    each link's CoM fraction along the link scaled (so it stays on the link axis, 0.5 l -> 0.5 l f_com)."""
    spec = paper_7dof()
    pm = perturbation.perturb_sdf(chain_sdf(spec), 12345)
    f = pm.factors
    links = tuple(Link(l.length, l.mass * f[f"link{i + 1}"].mass,
                       tuple(I * x for I, x in zip(l.moments, f[f"link{i + 1}"].moments)))
                  for i, l in enumerate(spec.links))
    fractions = tuple(c * f[f"link{i + 1}"].com for i, c in enumerate(spec.com_fractions))
    expected = dataclasses.replace(
        spec, links=links, com_fractions=fractions, base_mass=spec.base_mass * f["base"].mass,
        base_moments=tuple(I * x for I, x in zip(spec.base_moments, f["base"].moments)))
    _, _, a = load_model(pm.sdf)
    _, _, b = load_model(chain_sdf(expected))
    assert a.base_mass == pytest.approx(b.base_mass, rel=1e-15)
    np.testing.assert_allclose(a.base_I_B, b.base_I_B, rtol=1e-12, atol=1e-15)
    for x, y in zip(a.bodies, b.bodies):
        assert x.mass == pytest.approx(y.mass, rel=1e-15)
        np.testing.assert_allclose(x.com_C, y.com_C, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(x.I_C, y.I_C, rtol=1e-12, atol=1e-15)
    for i, l in enumerate(spec.links):
        if l.length:
            assert 0.3 * l.length - 1e-12 <= a.bodies[i].com_C[2] <= 0.7 * l.length + 1e-12


def test_zero_uncertainty_reproduces_the_nominal_model_exactly():
    text = chain_sdf(paper_7dof())
    pm = perturbation.perturb_sdf(text, 99, perturbation.Uncertainty.zero())
    assert all(f.mass == 1.0 and f.moments == (1.0, 1.0, 1.0) and f.com == 1.0 for f in pm.factors.values())
    _, _, a = load_model(text)
    _, _, b = load_model(pm.sdf)
    assert a.base_mass == b.base_mass
    np.testing.assert_array_equal(a.base_I_B, b.base_I_B)
    for x, y in zip(a.bodies, b.bodies):
        assert x.mass == y.mass
        np.testing.assert_array_equal(x.com_C, y.com_C)
        np.testing.assert_array_equal(x.I_C, y.I_C)


def test_additive_com_offset_for_bodies_at_their_origin():
    text = chain_sdf(paper_7dof())
    U = perturbation.Uncertainty(com_abs_m=0.05)
    pm = perturbation.perturb_sdf(text, 3, U)
    for name in ("base", "link7"):  # CoM at the frame origin
        shift = np.array(pm.factors[name].com_shift_m)
        assert np.all(np.abs(shift) <= 0.05) and np.any(shift)
        b = next(x for x in perturbation.read_inertials(pm.sdf) if x.name == name)
        np.testing.assert_array_equal(b.com, shift)
    assert not any(pm.factors["link2"].com_shift_m)
    load_model(pm.sdf)


def test_member_seeds_depend_on_campaign_seed_and_index_only():
    s = [perturbation.member_seed(5, k) for k in range(10)]
    assert len(set(s)) == 10
    assert [perturbation.member_seed(5, k) for k in reversed(range(10))] == s[::-1]
    assert s[3] == int(np.random.SeedSequence(5, spawn_key=(3,)).generate_state(1, dtype=np.uint64)[0])
    assert perturbation.member_seed(6, 3) != s[3]
    text = chain_sdf(paper_7dof())
    assert perturbation.perturb_sdf(text, s[3]).sdf == perturbation.perturb_sdf(text, s[3]).sdf
    with pytest.raises(CampaignError):
        perturbation.member_seed(-1, 0)


def test_bad_levels_and_impossible_redraws_are_refused():
    with pytest.raises(CampaignError, match="mass"):
        perturbation.Uncertainty(mass=1.0)
    with pytest.raises(CampaignError, match="inertia"):
        perturbation.Uncertainty(inertia=-0.1)
    # link 4 of Table I (0.25, 0.03, 0.25) is a thin rod: most independent draws of I_x, I_z break the triangle
    # inequality; allowing no redraw makes some draw fail with a message.
    text = chain_sdf(paper_7dof())
    with pytest.raises(CampaignError, match="triangle"):
        for k in range(50):
            perturbation.perturb_sdf(text, k, perturbation.Uncertainty(max_redraws=0))


def test_inertia_frames_read_as_drake_reads_the_inertial_pose():
    """The frame a model writes a body's inertia in, as Drake's parser turns it into the inertia in B: the
    perturbation's frames rotate the plant's I_B back to the text's diagonal (1e-15 relative: one rotation each
    way), in radians or in SDF's degrees; a text that is neither SDF nor URDF gives none."""
    text = model_path("free_floating_6dof").read_text()
    frames = perturbation.inertia_frames(text)
    ffp = add_free_floating_plant(DiagramBuilder(), model_text=text)
    ctx = ffp.plant.CreateDefaultContext()
    for b in perturbation.read_inertials(text):
        M = ffp.plant.GetBodyByName(b.name).CalcSpatialInertiaInBodyFrame(ctx)
        I_B = M.Shift(M.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
        np.testing.assert_allclose(frames[b.name].T @ I_B @ frames[b.name], b.inertia, rtol=0,
                                   atol=1e-15 * np.abs(b.inertia).max())
    pose = "<pose>0 0 0.65 1.5707963267948966 0 0</pose>"
    assert pose in text
    in_degrees = perturbation.inertia_frames(text.replace(pose, '<pose degrees="true">0 0 0.65 90 0 0</pose>'))
    np.testing.assert_allclose(in_degrees["link2"], frames["link2"], atol=1e-15)
    assert perturbation.inertia_frames("directives:\n- add_model: {name: arm}\n") == {}


def _models_agree(a: dy.RobotModel, b: dy.RobotModel, rtol: float, q: np.ndarray) -> None:
    """Masses, CoMs and inertias of every massive body to rtol relative to the largest entry of each (a zero CoM
    exactly), and the mass matrix at q (a massless body, a URDF's frame written as a link, adds nothing to it)."""
    def close(x, y):
        x, y = np.asarray(x, float), np.asarray(y, float)
        np.testing.assert_allclose(x, y, rtol=0, atol=rtol * np.abs(y).max())

    close(a.base_mass, b.base_mass)
    close(a.base_com_B, b.base_com_B)
    close(a.base_I_B, b.base_I_B)
    massive = [[x for x in m.bodies if x.mass > 0] for m in (a, b)]
    assert len(massive[0]) == len(massive[1])
    for x, y in zip(*massive):
        close(x.mass, y.mass)
        close(x.com_C, y.com_C)
        close(x.I_C, y.I_C)
    H = [dy.mass_matrix(m.kinematics(np.eye(3), np.zeros(3), q, np.zeros(6 + m.n))) for m in (a, b)]
    close(*H)


@pytest.mark.parametrize("name", ["paper_sec7", "paper_sec7_6dof"])  # free_floating_7dof, free_floating_6dof
def test_the_plant_parameter_perturbation_is_the_sdf_texts(name):
    """A member's model perturbed through the plant's parameters (perturbed_robot_model) is the model Drake builds
    from perturb_sdf's text (what campaigns ran on before): the same factors by body, and the same masses, CoMs,
    inertias and mass matrix at a random q, for 5 members. The existing campaigns' numbers do not change."""
    s = load_scenario(name)
    text = model_path(s.model).read_text()
    rng = np.random.default_rng(SEED)
    for k in range(5):
        seed = perturbation.member_seed(SEED, k)
        pm, ps = perturbation.perturbed_robot_model(s, seed), perturbation.perturb_sdf(text, seed)
        assert pm.factors == ps.factors and list(pm.factors) == list(ps.factors)
        ffp = add_free_floating_plant(DiagramBuilder(), model_text=ps.sdf)
        from_text = robot_model(ffp, redundant=pm.model.redundant)
        _models_agree(pm.model, from_text, 1e-12, rng.uniform(-np.pi, np.pi, pm.model.n))
        assert not np.isclose(pm.model.base_mass, scenario_robot_model(s).base_mass, rtol=1e-6)


def test_the_perturbed_model_is_the_controllers_only():
    """The plant's numeric model (Setup.plant_model) and the shared nominal plant stay nominal; the controller's is
    the member's."""
    s = load_scenario("paper_sec7")
    nominal = scenario_robot_model(s)
    masses = [nominal.base_mass] + [b.mass for b in nominal.bodies]
    pm = perturbation.perturbed_robot_model(s, 11)
    st = build_diagram(s, controller_model=pm.model)
    assert st.controller_model is pm.model and st.plant_model is nominal
    assert [nominal.base_mass] + [b.mass for b in nominal.bodies] == masses
    assert robot_model(scenario_plant(s, "controller")).base_mass == nominal.base_mass  # its default parameters
    assert st.ffp.plant.GetBodyByName("base").default_mass() == nominal.base_mass
    assert pm.model.base_mass != nominal.base_mass


def _ros_scenario(urdf: Path):
    return with_changes(load_scenario("paper_sec7_6dof"), model=str(urdf), ee_frame="tool0", drop_world_weld=True,
                        duration_s=0.02)


def test_a_member_of_a_ros_urdf_perturbs_its_massive_links(ros_package):
    """A campaign member of a scenario whose model is a ROS-style URDF (package:// meshes, a world weld dropped,
    massless links `world` and `tool0`) runs, and its factors cover the massive links (base and arm) and only those.
    The URDF writes the 6-DoF chain's inertias in the same frames as the packaged SDF, so its perturbed model is the
    SDF's of the same seed (1e-9)."""
    s = _ros_scenario(ros_package)
    with pytest.warns(UserWarning, match="drop_world_weld"):
        ffp = scenario_plant(s, "controller")
    plant = ffp.plant
    massive = [plant.get_body(bi).name() for bi in plant.GetBodyIndices(ffp.instance)
               if plant.get_body(bi).default_mass() > 0]
    assert massive == ["base_link"] + [f"link{i}" for i in range(1, 8)]
    assert plant.GetBodyByName("tool0").default_mass() == 0  # skipped
    task = records.Campaign(s, ros_package.parent.parent / "campaign", n=1, seed=SEED).tasks()[1]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the weld's removal, said when the plant is built
        rec = records.execute_member(task)
    assert rec["status"] == "ok", rec["reason"]
    assert list(rec["factors"]) == massive
    packaged = load_scenario("paper_sec7_6dof")
    pm, ref = (perturbation.perturbed_robot_model(x, task.seed) for x in (s, packaged))
    assert list(pm.factors.values()) == list(ref.factors.values())
    _models_agree(pm.model, ref.model, 1e-9, np.deg2rad(np.asarray(packaged.q0_deg, float)))


# ---------------------------------------------------------------------------------------------------------------
# Campaigns.


@pytest.mark.slow
def test_reference_campaign_writes_its_files(reference):
    out, summary = reference
    for name in ("campaign.json", "scenario.yaml", "members.csv", "summary.json", "envelope.png"):
        assert (out / name).is_file(), name
    assert sorted(p.name for p in (out / "members").iterdir()) == \
        ["member_0000.json", "member_0001.json", "member_0002.json", "nominal.json"]
    rows = table(out)
    assert [int(r["member"]) for r in rows] == list(range(N_MEMBERS))
    assert [int(r["seed"]) for r in rows] == [perturbation.member_seed(SEED, k) for k in range(N_MEMBERS)]
    for col in ("deviation_mm", "final_error_mm", "stop_reason", "base_mass", "link7_I3", "link2_com"):
        assert col in rows[0]
    assert all(r["status"] == "ok" and r["stop_reason"] == "duration reached" for r in rows)
    s = json.loads((out / "summary.json").read_text())
    for key in ("n", "worst_deviation_mm", "worst_member", "median_deviation_mm", "failed", "wall_s"):
        assert key in s
    devs = [float(r["deviation_mm"]) for r in rows]
    assert s["n"] == N_MEMBERS and s["failed"] == 0 and s["missing"] == []
    assert s["worst_deviation_mm"] == max(devs) and s["worst_member"] == int(np.argmax(devs))
    assert s["median_deviation_mm"] == pytest.approx(float(np.median(devs)))
    assert all(d > 0 for d in devs), "a perturbed controller model changes the response"
    assert s["nominal"]["status"] == "ok"


@pytest.mark.slow
def test_same_seed_same_results_serial_pool_dask(tmp_path, scenario, reference):
    pytest.importorskip("distributed")
    ref_out, _ = reference
    ref = member_records(ref_out)
    pool_out = tmp_path / "pool"
    with executors.process_pool(2) as ex:
        runner.run_campaign(scenario, pool_out, n=N_MEMBERS, seed=SEED, executor=ex, progress=False)
    assert member_records(pool_out) == ref
    dask_out = tmp_path / "dask"
    with executors.dask_executor(local_workers=2) as ex:
        runner.run_campaign(scenario, dask_out, n=N_MEMBERS, seed=SEED, executor=ex, progress=False)
    assert member_records(dask_out) == ref
    assert table(pool_out) == table(dask_out) == table(ref_out)


@pytest.mark.slow
def test_zero_uncertainty_gives_zero_deviation(tmp_path, scenario):
    """2 s: most of the step (46 mm -> 5.5 mm), through the peak of the members' deviation (~0.6 s)."""
    s = runner.run_campaign(with_changes(scenario, duration_s=2.0), tmp_path, n=1, seed=SEED,
                            uncertainty=perturbation.Uncertainty.zero(), executor=executors.SerialExecutor(),
                            progress=False)
    assert s["failed"] == 0
    assert s["worst_deviation_mm"] <= 1e-6
    # and the same member with the default levels does deviate, by far more than the tolerance
    s = runner.run_campaign(with_changes(scenario, duration_s=2.0), tmp_path / "perturbed", n=1, seed=SEED,
                        executor=executors.SerialExecutor(), progress=False)
    assert s["worst_deviation_mm"] > 1e-3


def _kill_after_first_member(out: Path, extra: list[str]) -> None:
    """Start the CLI campaign in its own process group and SIGKILL it once a member file is on disk."""
    cmd = [sys.executable, "-m", "ffdrake.cli", "montecarlo", "--n", str(N_MEMBERS), "--seed", str(SEED),
           "--duration", str(DURATION_S), "--out", str(out), "--quiet", *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not list((out / "members").glob("member_*.json")):
            if proc.poll() is not None:
                pytest.fail(f"campaign ended before it could be killed: {proc.stderr.read().decode()}")
            if time.monotonic() > deadline:
                pytest.fail("no member finished within 120 s")
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        proc.stderr.close()


@pytest.mark.slow
def test_resume_after_kill_reproduces_the_uninterrupted_table(tmp_path, reference):
    ref_out, _ = reference
    out = tmp_path / "killed"
    _kill_after_first_member(out, ["--workers", "0"])
    done = {p.name for p in (out / "members").glob("*.json")}
    assert "member_0002.json" not in done, "killed before the end"
    rc = cli_main(["montecarlo", "--n", str(N_MEMBERS), "--seed", str(SEED), "--duration", str(DURATION_S),
                   "--out", str(out), "--workers", "0", "--resume", "--quiet"])
    assert rc == 0
    assert member_records(out) == member_records(ref_out)
    assert table(out) == table(ref_out)


@pytest.mark.slow
def test_resume_recomputes_only_missing_or_broken_members(tmp_path, scenario, reference):
    ref_out, _ = reference
    out = tmp_path / "partial"
    shutil.copytree(ref_out, out)
    (out / "members" / "member_0001.json").unlink()
    (out / "members" / "member_0002.json").write_text('{"member": 2, "se')  # a torn write (not atomic)
    (out / "members" / ".member_0000.json.123.tmp").write_text("{")  # left by a killed write
    untouched = (out / "members" / "member_0000.json").read_bytes()
    ran = []

    def counting(task, model):
        ran.append(task.index)
        return records.simulate_member(task, model)

    runner.run_campaign(scenario, out, n=N_MEMBERS, seed=SEED, executor=executors.SerialExecutor(), resume=True,
                    progress=False, member_fn=counting)
    assert sorted(ran) == [1, 2]
    assert (out / "members" / "member_0000.json").read_bytes() == untouched
    assert not list((out / "members").glob(".*.tmp"))
    assert member_records(out) == member_records(ref_out)
    assert table(out) == table(ref_out)
    # a resume with another seed is another campaign: refused
    with pytest.raises(CampaignError, match="different campaign"):
        runner.run_campaign(scenario, out, n=N_MEMBERS, seed=SEED + 1, executor=executors.SerialExecutor(), resume=True,
                        progress=False)


def fake_traces(t_end: float = 0.1, e0: float = 0.05, stop: str = "duration reached", nan_at: int | None = None):
    t = np.linspace(0.0, t_end, 11)
    e = (e0 * np.exp(-t))[:, None]
    if nan_at is not None:
        e[nan_at:] = np.nan
    return Traces(t=t, state=np.zeros((11, 1)), state_names=["x"], X_WT=np.eye(4), model_sdf="", ee_frame="ee",
                  controller="decoupling", stop_reason=stop, t_stop=t_end, signals={"ee_position_error_norm": e})


def failing_member_fn(task, model):
    """Member 1 raises, member 2 turns non-finite, member 3 stops early; the rest are fine (no simulation)."""
    if task.index == 1:
        raise SingularConfigurationError("forced failure for the test")
    if task.index == 2:
        return fake_traces(nan_at=5)
    if task.index == 3:
        return fake_traces(t_end=0.05, e0=0.053,
                           stop="left Q: sigma_min(Jhat_m) = 0.01 < sigma_0 = 0.02 at t = 0.0500 s")
    return fake_traces(e0=0.05 + 1e-3 * max(task.index, 0))


@pytest.mark.slow
def test_failing_members_are_recorded_and_the_campaign_completes(tmp_path, scenario):
    s = runner.run_campaign(scenario, tmp_path, n=5, seed=SEED, executor=executors.SerialExecutor(), progress=False,
                        member_fn=failing_member_fn)
    rows = {int(r["member"]): r for r in table(tmp_path)}
    assert sorted(rows) == [0, 1, 2, 3, 4]
    assert rows[1]["status"] == "failed" and "SingularConfigurationError: forced failure" in rows[1]["reason"]
    assert rows[2]["status"] == "failed" and "non-finite" in rows[2]["reason"]
    assert rows[3]["status"] == "failed" and rows[3]["reason"].startswith("left Q")
    assert rows[0]["status"] == rows[4]["status"] == "ok"
    assert s["failed"] == 3 and set(s["failed_members"]) == {"1", "2", "3"}
    assert s["worst_member"] == 4 and s["worst_deviation_mm"] == pytest.approx(4 * 1e-3 * 1e3, rel=1e-9)
    assert float(rows[3]["deviation_mm"]) == pytest.approx(3.0, rel=1e-9)  # over the time it ran (0-0.05 s)
    assert rows[2]["deviation_mm"] == ""  # non-finite
    assert s["worst_member_all"] == 4 and s["median_deviation_mm_all"] == pytest.approx(3.0, rel=1e-9)
    assert "traceback" in json.loads((tmp_path / "members" / "member_0001.json").read_text())
    assert (tmp_path / "envelope.png").is_file()


def buggy_member_fn(task, model):
    """Member 1 hits a bug (an exception that is not an FfdrakeError); the rest are fine."""
    if task.index == 1:
        raise np.linalg.LinAlgError("a bug, not a member failure")
    return fake_traces()


@pytest.mark.slow
def test_a_bug_in_a_member_propagates_and_the_members_done_are_kept(tmp_path, scenario):
    # LinAlgError is a ValueError: a broad except would record it as a failed member
    with pytest.raises(np.linalg.LinAlgError, match="a bug"):
        runner.run_campaign(scenario, tmp_path, n=3, seed=SEED, executor=executors.SerialExecutor(), progress=False,
                            member_fn=buggy_member_fn)
    assert {p.stem for p in (tmp_path / "members").glob("*.json")} == {"nominal", "member_0000"}


@pytest.mark.slow
def test_a_real_singularity_stop_is_a_failed_member(tmp_path, scenario):
    """sigma_0 above sigma_min(Jhat_m(q0)) = 0.33: every run leaves Q at t = 0 (no simulation time spent)."""
    s = runner.run_campaign(with_changes(scenario, sigma_0=0.5), tmp_path, n=2, seed=SEED,
                        executor=executors.SerialExecutor(), progress=False)
    assert s["failed"] == 2 and s["nominal"]["status"] == "failed"
    assert all(r["reason"].startswith("left Q") for r in table(tmp_path))


def crashing_member_fn(task, model):
    """Kills its worker process for member 1 (a lost worker, not a member failure)."""
    if task.index == 1:
        os._exit(17)
    return fake_traces()


@pytest.mark.slow
def test_a_lost_worker_leaves_members_missing_and_resume_completes(tmp_path, scenario):
    with executors.process_pool(1) as ex:
        s = runner.run_campaign(scenario, tmp_path, n=3, seed=SEED, executor=ex, progress=False,
                            member_fn=crashing_member_fn)
    assert 1 in s["missing"] and s["lost"]
    assert not (tmp_path / "members" / "member_0001.json").exists()
    s = runner.run_campaign(scenario, tmp_path, n=3, seed=SEED, executor=executors.SerialExecutor(), progress=False,
                        resume=True, member_fn=lambda task, model: fake_traces())
    assert s["missing"] == [] and s["members_done"] == 3


def test_deviation_is_the_max_over_common_times():
    nominal = {"t": [0.0, 0.1, 0.2, 0.3], "error_norm_m": [0.05, 0.04, 0.03, 0.02]}
    member = {"t": [0.0, 0.1, 0.2], "error_norm_m": [0.05, 0.041, 0.0285]}  # stopped early
    assert records.deviation_mm(member, nominal) == pytest.approx(1.5)
    assert records.deviation_mm({"t": [], "error_norm_m": []}, nominal) is None


# ---------------------------------------------------------------------------------------------------------------
# Sweeps and the command line.


def test_sweep_values_and_keys(scenario):
    assert sweeps.parse_sweep("gains.D_n=10, 40") == ("gains.D_n", ["10", "40"])
    assert sweeps.sweep_value(scenario, "momentum_scale", "0.5") == 0.5
    assert sweeps.sweep_value(scenario, "gains.D_n", "10") == 10.0
    assert sweeps.sweep_value(scenario, "seed", "3") == 3 and isinstance(sweeps.sweep_value(scenario, "seed", "3"), int)
    assert sweeps.sweep_value(scenario, "controller", "pd") == "pd"
    assert sweeps.swept(scenario, "gains.D_n", 10.0).gains.D_n == 10.0
    for bad in ("momentum=1", "momentum_scale", "gains.nope=1", "q0_deg=1"):
        with pytest.raises(CampaignError):
            key, vals = sweeps.parse_sweep(bad)
            sweeps.sweep_value(scenario, key, vals[0])


@pytest.mark.slow
def test_sweep_runs_a_campaign_per_value(tmp_path, scenario):
    """control_rate_hz = 500 cannot be stable (build_diagram refuses it): recorded as failed, the sweep goes on."""
    fast = with_changes(scenario, duration_s=0.02)
    summary = sweeps.run_sweep(fast, tmp_path, "control_rate_hz", ["500", "2000"], n=1, seed=SEED,
                           executor=executors.SerialExecutor(), progress=False)
    rows = {r["value"]: r for r in summary["points"]}
    assert rows["500"]["nominal_status"] == "failed" and rows["500"]["failed"] == 1
    assert rows["2000"]["nominal_status"] == "ok" and rows["2000"]["failed"] == 0
    for v in ("500", "2000"):
        folder = tmp_path / f"control_rate_hz={v}"
        assert (folder / "members.csv").is_file()
        cfg = json.loads((folder / "campaign.json").read_text())
        assert cfg["scenario"]["control_rate_hz"] == float(v)
    assert (tmp_path / "sweep.csv").is_file() and (tmp_path / "sweep.png").is_file()
    # the same member seeds at every point of a sweep (common random numbers)
    seeds = {json.loads((tmp_path / f"control_rate_hz={v}" / "members" / "member_0000.json").read_text())["seed"]
             for v in ("500", "2000")}
    assert seeds == {perturbation.member_seed(SEED, 0)}


def test_cli_refuses_bad_combinations(tmp_path, capsys):
    (tmp_path / "x").write_text("")
    base = ["montecarlo", "--n", "1", "--duration", "0.01", "--workers", "0", "--quiet"]
    assert cli_main(base + ["--out", str(tmp_path)]) == 2  # existing non-empty folder
    assert "--overwrite" in capsys.readouterr().err
    assert cli_main(base + ["--out", str(tmp_path), "--resume", "--overwrite"]) == 2
    assert cli_main(base + ["--out", str(tmp_path / "new"), "--resume"]) == 2
    assert cli_main(base + ["--out", str(tmp_path / "s"), "--sweep", "nope=1"]) == 2
    with pytest.raises(SystemExit):
        cli_main(base + ["--out", str(tmp_path / "d"), "--dask-local", "2"])  # --workers and --dask-local


def test_a_damaged_campaign_file_on_resume_is_one_line(tmp_path, capsys):
    (tmp_path / "campaign.json").write_text("{not json")
    code = cli_main(["montecarlo", "--n", "1", "--workers", "0", "--quiet", "--resume", "--out", str(tmp_path)])
    err = capsys.readouterr().err.splitlines()
    assert code == 2 and err[-1].startswith("ffdrake montecarlo: error: --resume: ") and \
        "campaign.json is not a campaign file" in err[-1], err  # after the campaign's one-line announcement

