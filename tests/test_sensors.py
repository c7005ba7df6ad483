"""Sensor models: noise statistics, bias, sampling and transport delay."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput

from ffdrake import layouts
from ffdrake.plant import PaperState, add_free_floating_plant, paper_state_to_vector, robot_model
from ffdrake.scenario import load_scenario, with_changes
from ffdrake.simulation import simulate
from ffdrake.systems import EndEffectorCamera, JointSensors, add_sampling_and_delay, pose_from_port
from ffdrake.systems.sensors import STREAMS

N_SAMPLES = 20000


@pytest.fixture(scope="module")
def model():
    return robot_model(add_free_floating_plant(DiagramBuilder()))


def _state(model):
    q = np.deg2rad([0, 60, 0, -60, 0, 30, 0])
    return paper_state_to_vector(PaperState(np.eye(3), np.zeros(3), np.zeros(6), q, np.zeros(7)))


def test_zero_noise_zero_delay_reproduce_the_ideal_run_exactly():
    s = with_changes(load_scenario("paper_sec7"), duration_s=0.1)
    ideal = simulate(s, progress=False)
    zero = simulate(with_changes(s, camera={"position": 0.0, "delay_s": 0.0},
                                 joint_sensors={"q": 0.0, "bias_q": 0.0}), progress=False)
    assert np.array_equal(ideal.state, zero.state)


@pytest.mark.slow
def test_joint_noise_statistics_and_bias(model):
    std, bias = 1e-3, 2e-3
    js = JointSensors(7, noise_q=std, bias_q=bias, noise_period=1e-3, seed=5)
    ctx = js.CreateDefaultContext()
    x = _state(model)
    js.GetInputPort("plant_state").FixValue(ctx, x)
    e = np.empty((N_SAMPLES, 7))
    for k in range(N_SAMPLES):
        ctx.SetTime(k * 1e-3)
        e[k] = js.GetOutputPort("q").Eval(ctx) - x[layouts.plant_state(7).slices["q"]]
    # mean within 4 standard errors of the bias; std within 3 % (the std's standard error is std / sqrt(2N) = 0.5 %)
    assert np.abs(e.mean(axis=0) - bias).max() < 4 * std / np.sqrt(N_SAMPLES)
    assert np.abs(e.std(axis=0) / std - 1).max() < 0.03
    # white: lag-1 correlation within 4 standard errors of 0
    c = np.mean((e[1:] - e[1:].mean(0)) * (e[:-1] - e[:-1].mean(0)), axis=0) / e.var(axis=0)
    assert np.abs(c).max() < 4 / np.sqrt(N_SAMPLES)
    # the same time gives the same value (a pure function of the context), a new seed other values
    ctx.SetTime(0.5)
    a = js.GetOutputPort("q").Eval(ctx).copy()
    assert np.array_equal(a, js.GetOutputPort("q").Eval(ctx))
    other = JointSensors(7, noise_q=std, bias_q=bias, noise_period=1e-3, seed=6)
    octx = other.CreateDefaultContext()
    other.GetInputPort("plant_state").FixValue(octx, x)
    octx.SetTime(0.5)
    assert not np.array_equal(a, other.GetOutputPort("q").Eval(octx))


@pytest.mark.parametrize("noise_q, noise_qdot, bias_q, bias_qdot", [
    (1e-5, 3e-4, 0.0, 0.0), (0.0, 3e-4, -0.0, 0.0), (2e-3, 0.0, 1e-3, [0.1 * j for j in range(7)]),
    (0.0, 0.0, 1e-3, -2e-3)])
def test_joint_sensors_are_the_state_plus_bias_plus_the_seeded_draw_bitwise(model, noise_q, noise_qdot, bias_q,
                                                                         bias_qdot):
    """Each output is (x + bias) + std e, e = default_rng([seed, joints stream, k]).standard_normal(2 n) (q: its
    first n, qdot: its last n), exactly 0 (+0.0) where a std is 0: with a -0.0 entry in the state and a -0.0 bias,
    q of a noiseless q reads +0.0 whatever the sign of e."""
    n, seed, period = 7, 11, 5e-4
    js = JointSensors(n, noise_q=noise_q, noise_qdot=noise_qdot, bias_q=bias_q, bias_qdot=bias_qdot,
                      noise_period=period, seed=seed)
    ctx = js.CreateDefaultContext()
    x = _state(model)
    x[layouts.plant_state(n).start("q")] = -0.0
    js.GetInputPort("plant_state").FixValue(ctx, x)
    sl = layouts.plant_state(n).slices
    for k in (0, 1, 2, 2, 1000, 3):
        ctx.SetTime(k * period)
        e = np.random.default_rng([seed, STREAMS["joints"], k]).standard_normal(2 * n)
        for name, std, bias, part in (("q", noise_q, bias_q, e[:n]), ("qdot", noise_qdot, bias_qdot, e[n:])):
            expected = x[sl[name]] + np.broadcast_to(np.asarray(bias, dtype=float), (n,)) + (
                std * part if std else np.zeros(n))
            assert js.GetOutputPort(name).Eval(ctx).tobytes() == expected.tobytes(), (name, k)


@pytest.mark.slow
def test_camera_noise_statistics(model):
    sp, sa = 2e-4, 1e-3
    cam = EndEffectorCamera(model, RigidTransform(), noise_position=sp, noise_angle=sa, seed=1)
    ideal = EndEffectorCamera(model, RigidTransform())
    x = _state(model)
    c1, c0 = cam.CreateDefaultContext(), ideal.CreateDefaultContext()
    cam.GetInputPort("plant_state").FixValue(c1, x)
    ideal.GetInputPort("plant_state").FixValue(c0, x)
    R0, p0 = pose_from_port(ideal.GetOutputPort("ee_pose").Eval(c0))
    dp, da = np.empty((N_SAMPLES // 4, 3)), np.empty((N_SAMPLES // 4, 3))
    for k in range(len(dp)):
        c1.SetTime(k * 1e-3)
        R, p = pose_from_port(cam.GetOutputPort("ee_pose").Eval(c1))
        dp[k] = p - p0
        aa = RotationMatrix(R0.T @ R).ToAngleAxis()
        da[k] = aa.axis() * aa.angle()
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)  # still a rotation
    n = len(dp)
    for d, std in ((dp, sp), (da, sa)):
        assert np.abs(d.mean(axis=0)).max() < 4 * std / np.sqrt(n)
        assert np.abs(d.std(axis=0) / std - 1).max() < 0.05  # standard error of the std: 1 % at n = 5000


class _Step(LeafSystem):
    def __init__(self, t0):
        super().__init__()
        self._t0 = t0
        self.DeclareVectorOutputPort("y", 1, lambda c, o: o.SetAtIndex(0, float(c.get_time() >= self._t0)))


def _first_high(delay_s, rate=1000.0, t0=0.0105):
    b = DiagramBuilder()
    step = b.AddSystem(_Step(t0))
    out = add_sampling_and_delay(b, step.get_output_port(), "s", rate_hz=rate, delay_s=delay_s)
    log = LogVectorOutput(out, b, 1.0 / rate)
    sim = Simulator(b.Build())
    sim.AdvanceTo(0.05)
    d = log.FindLog(sim.get_context())
    return d.sample_times()[np.argmax(d.data()[0] > 0.5)]


@pytest.mark.parametrize("delay_s", [0.001, 0.005])
def test_delay_shifts_a_step_by_exactly_its_length(delay_s):
    # exact to rounding of the sample times (k * 1 ms)
    assert _first_high(delay_s) - _first_high(0.0) == pytest.approx(delay_s, abs=1e-12)


def test_delay_needs_a_rate():
    b = DiagramBuilder()
    step = b.AddSystem(_Step(0.0))
    with pytest.raises(ValueError, match="sample rate"):
        add_sampling_and_delay(b, step.get_output_port(), "s", rate_hz=0.0, delay_s=0.01)
    with pytest.raises(ValueError, match="whole number"):
        add_sampling_and_delay(b, step.get_output_port(), "s", rate_hz=1000.0, delay_s=0.0015)
