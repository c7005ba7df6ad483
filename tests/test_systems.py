"""Structure of the Drake systems (ports, sizes, states) and their outputs at sample points."""

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

from ffdrake import controllers as ctl
from ffdrake import dynamics as dy
from ffdrake import layouts
from ffdrake.plant import add_free_floating_plant, paper_state_to_vector, robot_model, PaperState
from ffdrake.scenario import load_scenario, packaged_scenarios, build_diagram, with_changes
from ffdrake.simulation import simulate
from ffdrake.systems import (EndEffectorCamera, GeneralizedJacobianPD, JointSensors, MomentumDecouplingController,
                             MomentumEstimator, TruthMonitor, pose_from_port)


@pytest.fixture(scope="module", params=["free_floating_7dof", "free_floating_6dof"])
def robot(request):
    ffp = add_free_floating_plant(DiagramBuilder(), request.param)
    return ffp, robot_model(ffp)


def _ports(system):
    ins = {system.get_input_port(i).get_name(): system.get_input_port(i).size()
           for i in range(system.num_input_ports())}
    outs = {system.get_output_port(i).get_name(): system.get_output_port(i).size()
            for i in range(system.num_output_ports())}
    return ins, outs


def test_ports_and_sizes(robot):
    ffp, m = robot
    n, r = m.n, m.r
    gains = ctl.Gains.diagonal(165, 20, 175, 20, 40, r)
    meas = {"q": n, "qdot": n, "ee_pose": 12, "ee_twist": 6}
    est = MomentumEstimator(m)
    assert _ports(est) == (meas, {"h": 6, "v_n": r, "nu_b": 6})
    dec = MomentumDecouplingController(m, gains)
    assert _ports(dec) == ({**meas, "h": 6, "v_n": r}, {"tau": n, "f_e": 6, "f_n": r, "sigma_min": 1})
    pd = GeneralizedJacobianPD(m, gains)
    assert _ports(pd) == (meas, {"tau": n})
    nx = layouts.plant_state(n).size
    assert _ports(JointSensors(n)) == ({"plant_state": nx}, {"q": n, "qdot": n})
    from pydrake.math import RigidTransform
    cam = EndEffectorCamera(m, RigidTransform())
    assert _ports(cam) == ({"plant_state": nx}, {"ee_pose": 12, "ee_twist": 6})
    tm = TruthMonitor(m, RigidTransform())
    assert _ports(tm)[0] == {"plant_state": nx}
    assert _ports(tm)[1]["v_n_true"] == r and _ports(tm)[1]["h_true"] == 6
    for sys in (est, dec, pd, cam, tm):  # all feed-through, stateless
        ctx = sys.CreateDefaultContext()
        assert ctx.num_continuous_states() == 0 and ctx.num_discrete_state_groups() == 0


def test_non_positive_gains_refused(robot):
    _, m = robot
    bad = ctl.Gains.diagonal(165, 20, -1.0, 20, 40, m.r)
    with pytest.raises(ValueError, match="positive definite"):
        MomentumDecouplingController(m, bad)


def test_blocks_evaluate_the_pure_functions(robot):
    """The systems' outputs equal the pure functions they wrap, at a sample state (exact: same code path)."""
    ffp, m = robot
    rng = np.random.default_rng(3)
    n = m.n
    q0 = np.deg2rad([0, 60, 0, -60, 0, 30, 0] if n == 7 else [0, 60, -60, 0, 30, 0])
    s = PaperState(np.eye(3), np.zeros(3), 0.02 * rng.normal(size=6), q0 + 0.05 * rng.normal(size=n),
                   0.05 * rng.normal(size=n))
    x = paper_state_to_vector(s)
    from pydrake.math import RigidTransform
    X_WT = RigidTransform([0.1, 2.0, -0.3])
    cam = EndEffectorCamera(m, X_WT)
    cc = cam.CreateDefaultContext()
    cam.GetInputPort("plant_state").FixValue(cc, x)
    R_TE, p_TE = pose_from_port(cam.GetOutputPort("ee_pose").Eval(cc))
    nu_e = cam.GetOutputPort("ee_twist").Eval(cc)
    R_TB = X_WT.rotation().matrix().T
    kin = m.kinematics(R_TB, R_TB @ -X_WT.translation(), s.q, s.v)
    np.testing.assert_allclose(p_TE, kin.p_RE, atol=1e-12)  # same computation: rounding only
    np.testing.assert_allclose(nu_e, dy.ee_jacobian(kin) @ s.v, atol=1e-12)
    est = MomentumEstimator(m)
    ec = est.CreateDefaultContext()
    for name, val in (("q", s.q), ("qdot", s.qdot), ("ee_pose", cam.GetOutputPort("ee_pose").Eval(cc)),
                      ("ee_twist", nu_e)):
        est.GetInputPort(name).FixValue(ec, val)
    h = est.GetOutputPort("h").Eval(ec)
    # The estimator sees no base state, yet recovers the true momentum about To (in T): 1e-9 relative covers the
    # solve with J_b (condition ~1e2) on values of ~1e1.
    np.testing.assert_allclose(h, dy.momentum_matrix_direct(kin) @ s.v, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(est.GetOutputPort("nu_b").Eval(ec), s.nu_b, atol=1e-10)


def test_truth_monitor_equals_the_reference_truth(robot):
    """TruthMonitor's compiled path against ffdrake.systems.monitor.truth (numpy and pydrake) on random states with
    a rotated base and target: every signal to 1e-12 of its scale (the same quantities by other summation orders;
    sigma_min by Jacobi against LAPACK's SVD; rotations through Shepperd's quaternion, as Drake's)."""
    from pydrake.math import RigidTransform, RollPitchYaw
    from ffdrake.systems.monitor import truth
    _, m = robot
    rng = np.random.default_rng(11)
    n = m.n
    q0 = np.deg2rad([0, 60, 0, -60, 0, 30, 0] if n == 7 else [0, 60, -60, 0, 30, 0])
    X_WT = RigidTransform(RollPitchYaw(0.3, -1.2, 2.5), [0.4, -0.2, 1.1])
    tm = TruthMonitor(m, X_WT)
    ctx = tm.CreateDefaultContext()
    for _ in range(5):
        R_WB = RollPitchYaw(*rng.uniform(-3, 3, size=3)).ToRotationMatrix().matrix()
        s = PaperState(R_WB, rng.normal(size=3), 0.05 * rng.normal(size=6), q0 + 0.3 * rng.normal(size=n),
                       0.1 * rng.normal(size=n))
        x = paper_state_to_vector(s)
        tm.GetInputPort("plant_state").FixValue(ctx, x)
        ref = truth(m, X_WT, x)
        for name in TruthMonitor.signal_names():
            got, want = tm.GetOutputPort(name).Eval(ctx), ref[name]
            scale = max(1.0, float(np.abs(want).max())) if want.size else 1.0
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * scale, err_msg=name)


@pytest.mark.parametrize("name", sorted(packaged_scenarios()))
def test_every_packaged_scenario_builds_and_simulates_briefly(name):
    """20 ms of each (a detumbling is refused below the thrusters' least time: left out here)."""
    s = with_changes(load_scenario(name), duration_s=0.02, detumble={"enabled": False})
    st = build_diagram(s)  # built once: its blocks are checked, then it is simulated
    names = {st.diagram.GetSubsystemByName(k).get_name() for k in
             ("plant", "joint_sensors", "camera", "observer" if s.observer.enabled else "navigation"
              if s.navigation.enabled else "estimator", "controller", "truth")}
    assert len(names) == 6
    tr = simulate(s, setup=st, progress=False)
    assert tr.stop_reason == "duration reached"
    assert tr.t[-1] == pytest.approx(0.02)
    assert np.all(np.isfinite(tr.state))


def test_singular_configuration_error_names_system_time_and_q(robot):
    """At the stretched arm (Jhat_m rank deficient) the decoupling controller raises SingularConfigurationError
    naming where (its block's path and the time), what (sigma_min(Jhat_m)), q and what to do, with the compiled
    kernels and with the reference functions alike (sigma_min's round-off, ~1e-17, aside)."""
    import re
    from ffdrake.errors import SingularConfigurationError
    from ffdrake.systems import pose_to_port
    _, m = robot
    n = m.n
    q, v = np.zeros(n), np.full(6 + n, 0.05)
    kin = m.kinematics(np.eye(3), np.array([0.1, -0.2, 0.3]), q, v)
    inputs = {"q": q, "qdot": v[6:], "ee_pose": pose_to_port(kin.R_RE, kin.p_RE), "ee_twist": dy.ee_jacobian(kin) @ v,
              "h": np.zeros(6), "v_n": np.zeros(m.r)}
    messages = []
    for fast in (True, False):
        dec = MomentumDecouplingController(m, ctl.Gains.diagonal(165, 20, 175, 20, 40, m.r), fast=fast)
        dec.set_name("controller")
        ctx = dec.CreateDefaultContext()
        ctx.SetTime(0.25)
        for name, value in inputs.items():
            dec.GetInputPort(name).FixValue(ctx, value)
        with pytest.raises(SingularConfigurationError) as e:
            dec.GetOutputPort("tau").Eval(ctx)
        messages.append(re.sub(r"= \S+ <=", "= ... <=", str(e.value)))
    assert messages[0] == messages[1]
    assert messages[0].startswith("::controller::law at t = 0.2500 s: sigma_min(Jhat_m) = ... <= 1e-09 at q = [0.0")
    assert "non-singular configuration" in messages[0]
