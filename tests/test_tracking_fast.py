"""The compiled tracking path (ffdrake.fast.tracking through systems.target.CompiledTracking) against the numpy
reference (ffdrake.target, ffdrake.tracking, sensors.ee_state, ffdrake.controllers): G's motion, the relative camera,
the estimator and the three tracking laws at random states and grasp motions; each kernel compiled once; and (slow)
the packaged tumbling run through both paths.

Tolerance 1e-10 relative (to the largest entry of the reference): the two paths evaluate the same formulas in a
different order of floating-point operations (loops against LAPACK, T_N^{-1} applied by solves against formed), so
they differ by round-off amplified by the conditioning of the solves (T_N, J_b, H_b: ~1e3 at these states), i.e.
~1e-13; 1e-10 is far below any modelling difference (a wrong sign or term changes the result at order 1)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.framework import DiagramBuilder

from ffdrake import controllers as ctl
from ffdrake import layouts
from ffdrake import tracking as trk
from ffdrake.fast import FastModel
from ffdrake.fast import evaluate as fast_evaluate
from ffdrake.fast import tracking as kernels
from ffdrake.models import target_path
from ffdrake.plant import add_free_floating_plant, paper_state_from_vector, robot_model
from ffdrake.systems.common import pose_to_port
from ffdrake.systems.sensors import ee_state
from ffdrake.systems.target import CompiledTracking, CompiledTrackingTruth, relative_ee_state, tracking_truth
from ffdrake.target import grasp_motion, target_body

RTOL = 1e-10


@pytest.fixture(scope="module")
def robot():
    ffp = add_free_floating_plant(DiagramBuilder(), "free_floating_7dof")
    model = robot_model(ffp)
    return model, FastModel(model), target_body(target_path())


def _close(a, b, what: str) -> None:
    a, b = np.atleast_1d(np.asarray(a, dtype=float)), np.atleast_1d(np.asarray(b, dtype=float))
    scale = max(np.abs(b).max(), 1e-300)
    assert np.abs(a - b).max() <= RTOL * scale, f"{what}: {np.abs(a - b).max():.3e} > {RTOL} x {scale:.3e}"


def _quaternion(rng) -> np.ndarray:
    return RotationMatrix(RollPitchYaw(rng.uniform(-np.pi, np.pi, 3))).ToQuaternion().wxyz()


def _states(model, seed: int):
    """A random robot plant state (layouts.plant_state) and target state (layouts.TARGET_STATE) with G 10 cm and
    ~10 deg off the EE (a pose error feedback linearization can invert), both moving."""
    rng = np.random.default_rng(seed)
    n = model.n
    x = np.zeros(layouts.plant_state(n).size)
    f = layouts.plant_state(n).unpack(x)
    f["base_quaternion"][:] = _quaternion(rng)
    f["base_position"][:] = 0.3 * rng.standard_normal(3)
    f["q"][:] = np.deg2rad([0.0, 60.0, 0.0, -60.0, 0.0, 30.0, 0.0]) + 0.3 * rng.standard_normal(n)
    f["base_angular_velocity"][:] = 0.05 * rng.standard_normal(3)
    f["base_linear_velocity"][:] = 0.05 * rng.standard_normal(3)
    f["qdot"][:] = 0.1 * rng.standard_normal(n)
    s = paper_state_from_vector(x, n)
    R_BE, p_BE = model.ee_pose_in_base(s.q)
    R_WE, p_WE = s.R_WB @ R_BE, s.p_WB + s.R_WB @ p_BE
    R_WG = R_WE @ RollPitchYaw(0.1 * rng.standard_normal(3)).ToRotationMatrix().matrix()
    body = target_body(target_path())
    R_WB_t = R_WG @ body.R_BG.T
    xt = np.concatenate([RotationMatrix(R_WB_t).ToQuaternion().wxyz(),
                         p_WE + 0.06 * rng.standard_normal(3) - R_WB_t @ body.p_BG,
                         np.deg2rad(5.0) * rng.standard_normal(3), 0.02 * rng.standard_normal(3)])
    return x, xt, rng


def _law_input(model, body, x, xt, rng, layout):
    """The packed input of a tracking law or the estimator: the reference camera's relative measurements at (x, xt),
    a random grasp twist and acceleration, a random momentum; and those as Measurements and GraspMotion."""
    R, p, nu_r = relative_ee_state(body, model.n, lambda *a: ee_state(model, *a), x, xt)
    xs = layouts.plant_state(model.n).unpack(x)
    g = trk.GraspMotion(V_G=0.05 * rng.standard_normal(6), A_G=0.02 * rng.standard_normal(6))
    values = {"q": xs["q"], "qdot": xs["qdot"], "ee_pose": pose_to_port(R, p), "ee_twist": nu_r,
              "grasp_pose": np.zeros(12), "grasp_twist": g.V_G, "grasp_acceleration": g.A_G,
              "h": rng.standard_normal(6), "v_n": 0.1 * rng.standard_normal(model.r)}
    u = np.concatenate([values[name] for name in layout.names])
    m = ctl.Measurements(q=xs["q"].copy(), qdot=xs["qdot"].copy(), R_TE=R, p_TE=p, nu_e=nu_r)
    return u, m, g, values["h"], values["v_n"]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_grasp_motion_and_camera_equal_the_reference(robot, seed):
    model, fm, body = robot
    x, xt, _ = _states(model, seed)
    sensor = CompiledTracking(kernels.MODE_GRASP, None, body, layouts.TARGET_STATE.as_port("target_state"),
                              layouts.GRASP_MOTION)
    y = np.empty(layouts.GRASP_MOTION.size)
    sensor(xt.copy(), y)
    R_WG, p_WG, V_G, A_G = grasp_motion(body, xt)
    out = layouts.GRASP_MOTION.unpack(y)
    _close(out["grasp_pose"], pose_to_port(R_WG, p_WG), "grasp_pose")
    _close(out["grasp_twist"], V_G, "grasp_twist")
    _close(out["grasp_acceleration"], A_G, "grasp_acceleration")
    inputs = layouts.plant_state(model.n).as_port("plant_state") + layouts.TARGET_STATE.as_port("target_state")
    camera = CompiledTracking(kernels.MODE_CAMERA, fm, body, inputs, layouts.CAMERA)
    y = np.empty(layouts.CAMERA.size)
    camera(np.concatenate([x, xt]), y)
    R, p, nu_r = relative_ee_state(body, model.n, lambda *a: ee_state(model, *a), x, xt)
    _close(y[layouts.CAMERA.slice("ee_pose")], pose_to_port(R, p), "ee_pose")
    _close(y[layouts.CAMERA.slice("ee_twist")], nu_r, "ee_twist")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tracking_truth_equals_the_reference(robot, seed):
    """CompiledTrackingTruth (the truth kernel with T = G's current frame, then the twist relative to G and the
    momenta) gives tracking_truth's signals (numpy, pydrake) at random robot and target states."""
    model, fm, body = robot
    x, xt, _ = _states(model, seed)
    layout = layouts.tracking_truth(model.r)
    y = np.full(layout.size, np.nan)
    CompiledTrackingTruth(fm, body, layout)(np.concatenate([x, xt]), y)
    reference = tracking_truth(model, body, x, xt)
    for name, value in layout.unpack(y).items():
        _close(value, reference[name], name)


def test_grasp_motion_is_computed_once_per_target_state(robot):
    """The sensor and the camera share G's motion (TargetBody.kernel_data): a second evaluation at the same target
    state reads it (a stored value changed by hand survives), a new state recomputes it."""
    model, fm, body = robot
    x, xt, _ = _states(model, 5)
    sensor = CompiledTracking(kernels.MODE_GRASP, None, body, layouts.TARGET_STATE.as_port("target_state"),
                              layouts.GRASP_MOTION)
    y = np.empty(layouts.GRASP_MOTION.size)
    sensor(xt.copy(), y)
    _, grasp = body.kernel_data
    grasp[kernels.G_V] += 1.0  # marks the stored V_G
    sensor(xt.copy(), y)
    assert y[layouts.GRASP_MOTION.start("grasp_twist")] == grasp[kernels.G_V]
    xt2 = xt.copy()
    xt2[layouts.TARGET_STATE.start("target_linear_velocity")] += 1e-3
    sensor(xt2, y)
    _close(y[layouts.GRASP_MOTION.slice("grasp_twist")], grasp_motion(body, xt2)[2], "recomputed V_G")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_estimator_and_laws_equal_the_reference(robot, seed):
    model, fm, body = robot
    n, r = model.n, model.r
    x, xt, rng = _states(model, seed)
    gains = ctl.Gains.diagonal(165.0, 20.0, 175.0, 20.0, 40.0, r)
    layout = layouts.tracking_law_inputs(n, r)
    u, m, g, h, v_n = _law_input(model, body, x, xt, rng, layout)

    est_in = layouts.tracking_measurements(n)
    est = CompiledTracking(kernels.MODE_ESTIMATE, fm, None, est_in, layouts.estimator_outputs(r))
    y = np.empty(layouts.estimator_outputs(r).size)
    est(u[:est_in.size].copy(), y)
    ref = trk.estimate(model, m, g)
    for name, value in zip(("h", "v_n", "nu_b"), ref):
        _close(y[layouts.estimator_outputs(r).slice(name)], value, name)

    pd = CompiledTracking(kernels.MODE_PD, fm, None, est_in, layouts.pd_outputs(n), gains=gains)
    tau = np.empty(n)
    pd(u[:est_in.size].copy(), tau)
    _close(tau, trk.pd_tracking_torque(model, m, g, gains), "pd tau")

    target = ctl.LinearTarget.at(model, m, gains)
    outputs = layouts.law_outputs(n, r)
    for mode, reference in ((kernels.MODE_DECOUPLING, trk.decoupling_tracking_torque(model, m, g, h, v_n, gains)),
                            (kernels.MODE_FL, trk.feedback_linearization_tracking_torque(model, m, g, h, v_n, gains,
                                                                                         target))):
        law = CompiledTracking(mode, fm, None, layout, outputs, gains=gains,
                               target=target if mode == kernels.MODE_FL else None)
        y = np.empty(outputs.size)
        law(u.copy(), y)
        assert np.abs(reference.tau).max() > 1.0  # N m: not a zero torque
        for name in ("tau", "f_e", "f_n", "sigma_min"):
            _close(y[outputs.slice(name)], getattr(reference, name), f"mode {mode}: {name}")


def test_still_grasp_gives_the_papers_compiled_law_bit_for_bit(robot):
    """With V_G = A_G = 0 the feedforward adds zeros: the compiled tracking decoupling law is FastModel's."""
    model, fm, body = robot
    n, r = model.n, model.r
    x, xt, rng = _states(model, 3)
    gains = ctl.Gains.diagonal(165.0, 20.0, 175.0, 20.0, 40.0, r)
    layout = layouts.tracking_law_inputs(n, r)
    u, m, _, h, v_n = _law_input(model, body, x, xt, rng, layout)
    u[layout.slice("grasp_twist")] = 0.0
    u[layout.slice("grasp_acceleration")] = 0.0
    outputs = layouts.law_outputs(n, r)
    y = np.empty(outputs.size)
    CompiledTracking(kernels.MODE_DECOUPLING, fm, None, layout, outputs, gains=gains)(u, y)
    ref = fm.decoupling_torque(m, h, v_n, gains)
    assert np.array_equal(y[outputs.slice("tau")], ref.tau)
    assert np.array_equal(y[outputs.slice("f_e")], ref.f_e)


def test_each_kernel_compiles_once(robot):
    """After every mode (and the paper's systems' kernel), tracking_into and fast.evaluate have one signature each:
    the modes are runtime values and the argument types agree across calls."""
    test_grasp_motion_and_camera_equal_the_reference(robot, 0)
    test_estimator_and_laws_equal_the_reference(robot, 0)
    fm = FastModel(robot[0])
    fm.estimate(ctl.Measurements(q=np.full(7, 0.3), qdot=np.zeros(7), R_TE=np.eye(3), p_TE=np.zeros(3),
                                 nu_e=np.zeros(6)))
    fm.sigma_min(np.full(7, 0.3))  # fast.evaluate through its own dispatcher (the entries above call it inside)
    assert len(kernels.tracking_into.signatures) == 1
    assert len(fast_evaluate.signatures) == 1


@pytest.mark.slow
def test_packaged_tumbling_run_compiled_reproduces_the_numpy_path(monkeypatch):
    """tumbling_target over 3 s through the compiled systems and through the numpy path (fast=False: today's
    reference) gives the same traces to 1e-8 relative: round-off differences (~1e-13 per tick, see the module
    docstring) stay small in the converging closed loop over 6000 ticks."""
    from functools import partial

    from ffdrake.scenario import load_scenario, with_changes
    from ffdrake.simulation import simulate
    from ffdrake.systems import target as systems

    s = with_changes(load_scenario("tumbling_target"), duration_s=3.0)
    compiled = simulate(s, progress=False)
    for name in ("GraspCamera", "TargetStateSensor", "TrackingEstimator", "TrackingController",
                 "TrackingTruthMonitor"):
        monkeypatch.setattr(systems, name, partial(getattr(systems, name), fast=False))
    reference = simulate(s, progress=False)
    assert compiled.t_stop == reference.t_stop
    for signal in ("q", "qdot", "tau", "h_est", "ee_position_error", "sigma_min"):
        a, b = np.asarray(compiled[signal]), np.asarray(reference[signal])
        assert a.shape == b.shape and a.size, signal
        scale = np.abs(b).max()
        assert np.abs(a - b).max() <= 1e-8 * scale, (signal, np.abs(a - b).max(), scale)
