"""The gripper: its joint against Drake's LinearBushingRollPitchYaw, the pair's zero net wrench, the closing logic,
the step check and the load bound; and (slow) the momentum of servicer and target across the grasp, recomputed
with Drake, conserved while the joint pulls."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.math import SpatialForce, SpatialVelocity
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import FixedOffsetFrame, LinearBushingRollPitchYaw, SpatialInertia, UnitInertia
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder

from ffdrake import gripper as gr
from ffdrake.errors import FfdrakeError, GripperError
from ffdrake.models import target_path
from ffdrake.plant import add_free_floating_plant, robot_model
from ffdrake.layouts import GRIPPER_STATUS
from ffdrake.systems.common import pose_to_port
from ffdrake.systems.gripper import Gripper, grasp_mobility
from ffdrake.target import start_state, target_body

SETTINGS = gr.GripperSettings()
Q0 = np.deg2rad([0.0, 60.0, 0.0, -60.0, 0.0, 30.0, 0.0])
AT = GRIPPER_STATUS.slices


# ---------------------------------------------------------------------------------------------------------------
# The joint's law against Drake's bushing.


def _bushing_case(rng, theta: float):
    """Two free bodies joined by Drake's LinearBushingRollPitchYaw between a frame A on one and C on the other (the
    gripper's stiffness and damping on every axis); A and C are `theta` apart in rotation and 1 cm apart, moving
    (angular velocities only when theta > 0). Returns (Drake's, ours) wrench on C about Co in W, and the scale
    |t| + |f| |p_CoP| that the torque about Co is compared at."""
    plant = MultibodyPlant(0.0)
    M = SpatialInertia(3.0, [0.1, 0.0, 0.0], UnitInertia(0.2, 0.3, 0.4))
    a, c = plant.AddRigidBody("a", M), plant.AddRigidBody("c", M)
    X_aA, X_cC = (RigidTransform(RollPitchYaw(rng.normal(size=3)), 0.2 * rng.normal(size=3)) for _ in range(2))
    A = plant.AddFrame(FixedOffsetFrame("A", a.body_frame(), X_aA))
    C = plant.AddFrame(FixedOffsetFrame("C", c.body_frame(), X_cC))
    s = SETTINGS
    bushing = plant.AddForceElement(LinearBushingRollPitchYaw(A, C, [s.k_r] * 3, [s.d_r] * 3, [s.k_t] * 3,
                                                              [s.d_t] * 3))
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    axis = rng.normal(size=3)
    R_AC = RotationMatrix(AngleAxis(theta, axis / np.linalg.norm(axis)))
    X_WA = RigidTransform(RotationMatrix(RollPitchYaw(rng.normal(size=3))), rng.normal(size=3))
    X_WC = RigidTransform(X_WA.rotation() @ R_AC, X_WA.translation() + 0.01 * rng.normal(size=3))
    plant.SetFreeBodyPose(ctx, a, X_WA @ X_aA.inverse())
    plant.SetFreeBodyPose(ctx, c, X_WC @ X_cC.inverse())
    for body in (a, c):
        w = 0.05 * rng.normal(size=3) if theta > 0 else np.zeros(3)
        plant.SetFreeBodySpatialVelocity(ctx, body, SpatialVelocity(w, 0.01 * rng.normal(size=3)))
    XA, XC = A.CalcPoseInWorld(ctx), C.CalcPoseInWorld(ctx)
    F, p_WP = gr.grasp_wrench(s, XA.rotation().matrix(), XA.translation(), XC.rotation().matrix(), XC.translation(),
                              np.eye(3), np.zeros(3), A.CalcSpatialVelocityInWorld(ctx).get_coeffs(),
                              C.CalcSpatialVelocityInWorld(ctx).get_coeffs())
    F_C_C = bushing.CalcBushingSpatialForceOnFrameC(ctx)  # about Co, in C
    R_WC = XC.rotation().matrix()
    drake = np.concatenate([R_WC @ F_C_C.rotational(), R_WC @ F_C_C.translational()])
    lever = p_WP - XC.translation()
    ours = np.concatenate([F[0:3] + np.cross(lever, F[3:6]), F[3:6]])
    return drake, ours, np.linalg.norm(F[0:3]) + np.linalg.norm(F[3:6]) * np.linalg.norm(lever)


def test_joint_is_drakes_bushing_for_translations():
    """A and C aligned and not rotating: Drake's bushing (f = -K r - D r', torque N^T tau with tau of the
    roll-pitch-yaw angles, both at Bo, the midpoint of Ao and Co) is ours exactly: to rounding (1e-12)."""
    rng = np.random.default_rng(0)
    for _ in range(10):
        drake, ours, scale = _bushing_case(rng, 0.0)
        assert np.linalg.norm(drake[3:6] - ours[3:6]) <= 1e-12 * np.linalg.norm(ours[3:6])
        assert np.linalg.norm(drake[0:3] - ours[0:3]) <= 1e-12 * scale


@pytest.mark.parametrize("theta", [1e-3, 1e-4])
def test_joint_is_drakes_bushing_to_first_order_in_small_rotations(theta):
    """A small relative rotation theta and angular velocities: the force still agrees to rounding; the torque
    differs by the small-angle difference of Drake's gimbal torques from ours (roll-pitch-yaw angles q = theta +
    O(theta^2 / 2) against the rotation vector, N^T = I + O(theta) against I): |dt| <= 2 theta (|t| + |f| lever),
    first order in theta (the bound shrinks tenfold between the two cases)."""
    rng = np.random.default_rng(1)
    for _ in range(10):
        drake, ours, scale = _bushing_case(rng, theta)
        assert np.linalg.norm(drake[3:6] - ours[3:6]) <= 1e-12 * np.linalg.norm(ours[3:6])
        assert np.linalg.norm(drake[0:3] - ours[0:3]) <= 2.0 * theta * scale


# ---------------------------------------------------------------------------------------------------------------
# The gripper in the plant of servicer and target.


class Grasp:
    """The servicer (at Q0, at rest) and the target in one plant with the gripper on its body outputs, the
    gripper's forces into the plant, zero joint torques."""

    def __init__(self, settings: gr.GripperSettings = SETTINGS):
        builder = DiagramBuilder()
        self.ffp = ffp = add_free_floating_plant(builder, "free_floating_7dof", target="target_satellite")
        self.plant = plant = ffp.plant
        self.E = plant.GetFrameByName(ffp.ee_frame, ffp.instance)
        self.G = plant.GetFrameByName("grasp", ffp.target)
        self.gripper = builder.AddNamedSystem("gripper", Gripper(ffp, robot_model(ffp), self.G, settings))
        builder.Connect(plant.get_state_output_port(), self.gripper.GetInputPort("plant_state"))
        builder.Connect(self.gripper.GetOutputPort("spatial_forces"), plant.get_applied_spatial_force_input_port())
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.pc = plant.GetMyMutableContextFromRoot(self.context)
        self.gc = self.gripper.GetMyMutableContextFromRoot(self.context)
        plant.get_actuation_input_port().FixValue(self.pc, np.zeros(ffp.n))
        x = plant.GetPositionsAndVelocities(self.pc, ffp.instance)
        x[7:7 + ffp.n] = Q0
        plant.SetPositionsAndVelocities(self.pc, ffp.instance, x)
        self.body = target_body(target_path("target_satellite"))

    def place_target(self, X_EG: RigidTransform, rate_deg_s: float = 0.0, v_cm_W=(0.0, 0.0, 0.0)) -> None:
        """G at X_WE X_EG, tumbling at rate_deg_s about a non-principal axis, its CoM moving at v_cm_W."""
        X_WG = self.E.CalcPoseInWorld(self.pc) @ X_EG
        x = start_state(self.body, X_WG.rotation().matrix(), X_WG.translation(), rate_deg_s, (1.0, 0.6, 0.3),
                        v_cm_W=v_cm_W)
        self.plant.SetPositionsAndVelocities(self.pc, self.ffp.target, x)

    def update(self, t: float) -> np.ndarray:
        """The gripper's check at time t (its periodic update, applied); the new status."""
        self.context.SetTime(t)
        values = self.gripper.EvalUniquePeriodicDiscreteUpdate(self.gc)
        self.gc.SetDiscreteState(values.value())
        return self.status()

    def status(self) -> np.ndarray:
        return self.gripper.GetOutputPort("status").Eval(self.gc)

    def momentum(self) -> np.ndarray:
        """The spatial momentum of servicer and target about Wo in W, Drake's [angular; linear]."""
        h = self.plant.CalcSpatialMomentumInWorldAboutPoint(self.pc, [self.ffp.instance, self.ffp.target],
                                                            np.zeros(3))
        return np.concatenate([h.rotational(), h.translational()])

    def reduced(self) -> tuple[float, float]:
        return gr.reduced_mass_and_inertia(grasp_mobility(self.plant, self.pc, self.E, self.G))

    def relative_energy(self) -> float:
        """Drake's kinetic energy of all bodies minus that of the locked motion with their momentum (about Wo)."""
        plant = self.plant
        bodies = plant.GetBodyIndices(self.ffp.instance) + plant.GetBodyIndices(self.ffp.target)
        M = plant.CalcSpatialInertia(self.pc, plant.world_frame(), bodies).CopyToFullMatrix6()
        h = self.momentum()
        return plant.CalcKineticEnergy(self.pc) - 0.5 * h @ np.linalg.solve(M, h)


def test_pair_net_wrench_is_zero_and_is_the_joint_at_drakes_frames():
    """Closed about a random X_EG0 at random states (seeded): the two spatial forces (each at its body's point
    p_BoBq_B) sum to zero force exactly and to zero moment about Wo and about a random point to rounding (1e-13 of
    |t| + |f| |p|, |p| ~ 3 m); the grasp_wrench port is gripper.grasp_wrench at Drake's frame poses and velocities."""
    g = Grasp()
    rng = np.random.default_rng(2)
    for _ in range(5):
        g.place_target(RigidTransform(RollPitchYaw(0.05 * rng.normal(size=3)), 0.01 * rng.normal(size=3)),
                       rate_deg_s=5.0, v_cm_W=0.01 * rng.normal(size=3))
        v = g.plant.GetVelocities(g.pc, g.ffp.instance)
        g.plant.SetVelocities(g.pc, g.ffp.instance, v + 0.05 * rng.normal(size=v.size))
        X_EG0 = RigidTransform(RollPitchYaw(0.05 * rng.normal(size=3)), 0.01 * rng.normal(size=3))
        s = g.status().copy()
        s[AT["closed"]], s[AT["pose_at_close"]] = 1.0, pose_to_port(X_EG0.rotation().matrix(), X_EG0.translation())
        g.gc.SetDiscreteState(s)
        forces = g.gripper.GetOutputPort("spatial_forces").Eval(g.gc)
        assert [int(f.body_index) for f in forces] == [int(g.G.body().index()), int(g.E.body().index())]
        O = rng.normal(size=3)
        total_f, total_t, scale = np.zeros(3), np.zeros((2, 3)), 0.0
        for f in forces:
            X_WB = g.plant.EvalBodyPoseInWorld(g.pc, g.plant.get_body(f.body_index))
            p_WQ = X_WB @ f.p_BoBq_B
            F = f.F_Bq_W
            total_f += F.translational()
            total_t[0] += F.rotational() + np.cross(p_WQ, F.translational())
            total_t[1] += F.rotational() + np.cross(p_WQ - O, F.translational())
            scale += np.linalg.norm(F.rotational()) + np.linalg.norm(F.translational()) * np.linalg.norm(p_WQ)
        assert np.all(total_f == 0.0)
        assert np.abs(total_t).max() <= 1e-13 * scale
        XE, XG = g.E.CalcPoseInWorld(g.pc), g.G.CalcPoseInWorld(g.pc)
        F, _ = gr.grasp_wrench(SETTINGS, XE.rotation().matrix(), XE.translation(), XG.rotation().matrix(),
                               XG.translation(), X_EG0.rotation().matrix(), X_EG0.translation(),
                               g.E.CalcSpatialVelocityInWorld(g.pc).get_coeffs(),
                               g.G.CalcSpatialVelocityInWorld(g.pc).get_coeffs())
        wrench = g.gripper.GetOutputPort("grasp_wrench").Eval(g.gc)
        assert np.allclose(wrench, F, rtol=1e-9, atol=1e-9 * np.linalg.norm(F))
        assert np.linalg.norm(F) > 0


@functools.cache
def _grasp() -> Grasp:
    return Grasp()


@settings(derandomize=True, database=None, deadline=None, max_examples=40)
@given(seed=st.integers(0, 2 ** 32 - 1))
def test_outputs_are_the_joint_at_drakes_frames_at_any_plant_state(seed):
    """At plant states drawn by hypothesis (a seed for numpy's generator: any base pose and velocities, q in
    [-3, 3], G near E in pose and motion, the quaternions' norms within 1e-3 of 1) and a closed gripper about a
    drawn X_EG0, the outputs are gripper.grasp_wrench at Drake's frames E and G (CalcPoseInWorld,
    CalcSpatialVelocityInWorld) and the forces' points are P in Drake's body frames, to 1e-12 of their scale
    (tests/test_grasp_fast: force k_t L + d_t U, torque k_r pi + d_r W, points L; the wrist's torque about Eo adds
    the force's scale times L)."""
    g = _grasp()
    rng = np.random.default_rng(seed)
    plant, pc = g.plant, g.pc
    quat = rng.normal(size=4)
    x = np.concatenate([quat * rng.uniform(0.999, 1.001) / np.linalg.norm(quat), rng.uniform(-2, 2, 3),
                        rng.uniform(-3, 3, g.ffp.n), rng.uniform(-1, 1, 6 + g.ffp.n)])
    g.ffp.set_robot_state(pc, x)
    g.place_target(RigidTransform(RollPitchYaw(0.1 * rng.normal(size=3)), 0.05 * rng.normal(size=3)),
                   rate_deg_s=10.0 * rng.uniform(), v_cm_W=0.1 * rng.normal(size=3))
    x_T = plant.GetPositionsAndVelocities(pc, g.ffp.target)
    x_T[0:4] *= rng.uniform(0.999, 1.001)
    plant.SetPositionsAndVelocities(pc, g.ffp.target, x_T)
    X_EG0 = RigidTransform(RollPitchYaw(0.05 * rng.normal(size=3)), 0.01 * rng.normal(size=3))
    s = g.status().copy()
    s[AT["closed"]], s[AT["pose_at_close"]] = 1.0, pose_to_port(X_EG0.rotation().matrix(), X_EG0.translation())
    g.gc.SetDiscreteState(s)

    XE, XG = g.E.CalcPoseInWorld(pc), g.G.CalcPoseInWorld(pc)
    VE, VG = g.E.CalcSpatialVelocityInWorld(pc), g.G.CalcSpatialVelocityInWorld(pc)
    F, p_WP = gr.grasp_wrench(SETTINGS, XE.rotation().matrix(), XE.translation(), XG.rotation().matrix(),
                              XG.translation(), X_EG0.rotation().matrix(), X_EG0.translation(), VE.get_coeffs(),
                              VG.get_coeffs())
    on_E = SpatialForce(-F).Shift(XE.translation() - p_WP)  # about Eo, in W
    R_EW = XE.rotation().inverse().matrix()
    wrist = np.concatenate([R_EW @ on_E.translational(), R_EW @ on_E.rotational()])
    L = 1.0 + max(np.linalg.norm(XE.translation()), np.linalg.norm(XG.translation()))
    W = np.linalg.norm(VE.rotational()) + np.linalg.norm(VG.rotational())
    U = np.linalg.norm(VE.translational()) + np.linalg.norm(VG.translational()) + W * L
    f_scale, t_scale = SETTINGS.k_t * L + SETTINGS.d_t * U, SETTINGS.k_r * math.pi + SETTINGS.d_r * W

    def close(got, want, scale):
        assert np.abs(np.asarray(got) - want).max() <= 1e-12 * scale

    wrench = g.gripper.GetOutputPort("grasp_wrench").Eval(g.gc)
    close(wrench[0:3], F[0:3], t_scale)
    close(wrench[3:6], F[3:6], f_scale)
    ee = g.gripper.GetOutputPort("ee_wrench").Eval(g.gc)
    close(ee[0:3], wrist[0:3], f_scale)
    close(ee[3:6], wrist[3:6], t_scale + f_scale * L)
    on_G, on_E = g.gripper.GetOutputPort("spatial_forces").Eval(g.gc)
    for force, frame in ((on_G, g.G), (on_E, g.E)):
        close(force.p_BoBq_B, frame.body().EvalPoseInWorld(pc).inverse() @ p_WP, L)
    close(on_G.F_Bq_W.get_coeffs(), wrench, max(t_scale, f_scale))
    assert np.array_equal(on_E.F_Bq_W.get_coeffs(), -on_G.F_Bq_W.get_coeffs())


def test_closes_after_the_dwell_only_and_never_reopens():
    """Checks at explicit times: within tolerances from t = 0 it stays open before dwell_s and closes at it; leaving
    the tolerances during the dwell restarts it; once closed, G far away (out of every tolerance) keeps it closed
    and the joint pulls."""
    g = Grasp()
    g.place_target(RigidTransform([0.001, 0.0, 0.0]))
    dwell = SETTINGS.dwell_s
    assert g.update(0.0)[AT["tolerance_since"]][0] == 0.0
    s = g.update(0.5 * dwell)
    assert s[AT["closed"]][0] == 0.0 and np.all(g.gripper.GetOutputPort("grasp_wrench").Eval(g.gc) == 0.0)
    g.place_target(RigidTransform([2 * SETTINGS.position_m, 0.0, 0.0]))  # out of the position tolerance
    assert math.isnan(g.update(0.9 * dwell)[AT["tolerance_since"]][0])
    g.place_target(RigidTransform([0.001, 0.0, 0.0]))
    t0 = 1.2 * dwell
    assert g.update(t0)[AT["tolerance_since"]][0] == t0
    assert g.update(t0 + 0.9 * dwell)[AT["closed"]][0] == 0.0
    s = g.update(t0 + dwell)
    assert s[AT["closed"]][0] == 1.0 and s[AT["close_time"]][0] == t0 + dwell
    assert np.allclose(s[AT["pose_at_close"]], pose_to_port(np.eye(3), np.array([0.001, 0.0, 0.0])), atol=1e-12)
    g.place_target(RigidTransform([0.1, 0.0, 0.0]))
    s = g.update(t0 + 2 * dwell)
    assert s[AT["closed"]][0] == 1.0 and s[AT["close_time"]][0] == t0 + dwell
    f = g.gripper.GetOutputPort("grasp_wrench").Eval(g.gc)[3:6]
    assert np.isclose(np.linalg.norm(f), SETTINGS.k_t * 0.099, rtol=1e-9)  # the spring stretched by 99 mm
    assert s[AT["peak_force"]][0] == np.linalg.norm(f)


def test_energy_at_close_is_drakes():
    """The relative kinetic energy the gripper records at closing (from the body outputs and default inertias)
    equals Drake's kinetic energy minus that of the locked motion (CalcSpatialInertia, CalcKineticEnergy) to 1e-9
    relative (rounding of a difference of ~1e2 J terms)."""
    g = Grasp()
    g.place_target(RigidTransform([0.002, 0.0, 0.0]), rate_deg_s=0.3, v_cm_W=(0.001, -0.002, 0.0))
    g.update(0.0)
    s = g.update(SETTINGS.dwell_s)
    assert s[AT["closed"]][0] == 1.0
    expected = g.relative_energy()
    assert expected > 0 and abs(s[AT["energy_at_close"]][0] - expected) <= 1e-9 * max(expected, 1.0)


def test_at_rest_closes_after_the_dwell_with_zero_twist_and_no_load():
    """G exactly at E, all at rest: the gripper closes at the check at dwell_s with zero relative twist and zero
    relative energy, so load_bound is 0 and the peaks stay at rounding (k x 1e-15 m: < 1e-8 N, N m)."""
    g = Grasp()
    g.place_target(RigidTransform())
    sim = Simulator(g.diagram, g.context)
    sim.AdvanceTo(2.0 * SETTINGS.dwell_s)
    s = g.status()
    assert s[AT["closed"]][0] == 1.0 and abs(s[AT["close_time"]][0] - SETTINGS.dwell_s) < 1e-9
    assert np.all(s[AT["twist_at_close"]] == 0.0)
    mu, I = g.reduced()
    f_max, t_max = gr.load_bound(SETTINGS, max(s[AT["energy_at_close"]][0], 0.0), mu, I)
    assert s[AT["peak_force"]][0] <= f_max + 1e-8 and s[AT["peak_torque"]][0] <= t_max + 1e-8


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_momentum_is_conserved_across_the_grasp_and_loads_stay_in_the_bound():
    """The servicer (zero joint torques) and the target with G 3 mm and 0.5 deg from E, drifting at ~1 mm/s and
    tumbling at 0.2 deg/s: the gripper closes after the dwell and the joint pulls them together. Over 2 s of an
    error-controlled RK5 at accuracy 1e-11, the total momentum from Drake (about Wo) stays within 1e-8 of its
    start (relative, linear and angular apart): the joint's pair has net wrench zero. The sampled peak loads stay
    below load_bound of the recorded energy at closing, with the conservative reduced mass and inertia."""
    g = Grasp()
    g.place_target(RigidTransform(RollPitchYaw(0.0, 0.0, math.radians(0.5)), [0.003, 0.0, 0.0]), rate_deg_s=0.2,
                   v_cm_W=(0.0, 0.001, 0.0))
    h0 = g.momentum()
    mu, I = g.reduced()
    sim = Simulator(g.diagram, g.context)
    integrator = ResetIntegratorFromFlags(sim, "runge_kutta5", 0.01)
    integrator.set_target_accuracy(1e-11)
    sim.AdvanceTo(2.0)
    s = g.status()
    assert s[AT["closed"]][0] == 1.0 and s[AT["close_time"]][0] <= 2.0 * SETTINGS.dwell_s
    h = g.momentum()
    for part in (slice(0, 3), slice(3, 6)):
        assert np.linalg.norm(h[part] - h0[part]) <= 1e-8 * np.linalg.norm(h0[part])
    f_max, t_max = gr.load_bound(SETTINGS, s[AT["energy_at_close"]][0], mu, I)
    assert 0 < s[AT["peak_force"]][0] <= f_max and 0 < s[AT["peak_torque"]][0] <= t_max


# ---------------------------------------------------------------------------------------------------------------
# The settings, the step check and the load bound.


def test_settings_refuse_nonpositive_or_nonfinite_values():
    for name in ("k_t", "dwell_s", "position_m", "check_rate_hz"):
        for bad in (0.0, -1.0, math.inf, math.nan):
            with pytest.raises(FfdrakeError, match=name):
                gr.GripperSettings(**{name: bad})


def test_rk3_bound_is_inside_the_stability_region_and_accurate():
    """RK3_MAX_RATE_STEP's claims: |R(z)| <= 1 on the left half-disc |z| <= 0.5 (and at z = i sqrt(3), |R| = 1);
    there |R(z) - exp(z)| < 3e-3."""
    r = np.linspace(0.0, gr.RK3_MAX_RATE_STEP, 101)[:, None]
    a = np.linspace(np.pi / 2, 3 * np.pi / 2, 181)[None, :]
    z = r * np.exp(1j * a)
    R = 1 + z + z ** 2 / 2 + z ** 3 / 6
    assert np.abs(R).max() <= 1.0 + 1e-15 and np.abs(R - np.exp(z)).max() < 3e-3
    zi = 1j * math.sqrt(3.0)
    assert np.isclose(abs(1 + zi + zi ** 2 / 2 + zi ** 3 / 6), 1.0)


def test_check_resolvable_refuses_a_stiff_joint_and_accepts_the_defaults():
    """The defaults at the scenario's 0.5 ms RK3 step, with the conservative reduced mass and inertia of the packaged
    servicer and target (grasp_mobility at Q0): accepted. A 20 N thrust deflects them well under 1 mm (0.25 mm at
    most). A joint 1e4 times stiffer at a 5 ms step: refused, the message naming k_t, the step and what to do."""
    g = Grasp()
    g.place_target(RigidTransform())
    mu, I = g.reduced()
    assert 0 < mu < 442 and 0 < I
    gr.check_resolvable(SETTINGS, mu, I, 0.5e-3)
    assert 20.0 / SETTINGS.k_t <= 0.25e-3
    stiff = gr.GripperSettings(k_t=1e4 * SETTINGS.k_t)
    with pytest.raises(GripperError, match=r"k_t = 1e\+09 N/m .* 5 ms step .* lower k_t"):
        gr.check_resolvable(stiff, mu, I, 5e-3)
    with pytest.raises(GripperError, match="k_r"):
        gr.check_resolvable(gr.GripperSettings(k_r=1e4 * SETTINGS.k_r), mu, I, 0.5e-3)


def test_largest_rate_is_the_largest_root():
    for k, d, m in ((1e5, 1e3, 4.7), (1e5, 1e4, 4.7), (2e3, 5.0, 5e-3)):
        assert np.isclose(gr.largest_rate(k, d, m), np.abs(np.roots([m, d, k])).max(), rtol=1e-12)


def test_load_bound_is_the_reduced_oscillators_peak_bound():
    """One reduced body closing at v0 (T_rel = mu v0^2 / 2): the bound is v0 sqrt(k mu + d^2), above the peak
    |k x + d x'| of mu x'' + d x' + k x = 0, x(0) = 0, x'(0) = v0 (solved in closed form on a fine grid)."""
    mu, v0 = 300.0, SETTINGS.linear_velocity_m_s
    f_max, _ = gr.load_bound(SETTINGS, 0.5 * mu * v0 ** 2, mu, 1.0)
    k, d = SETTINGS.k_t, SETTINGS.d_t
    assert np.isclose(f_max, v0 * math.sqrt(k * mu + d * d))
    lam = np.roots([mu, d, k])  # complex pair (underdamped)
    t = np.linspace(0.0, 1.0, 200001)
    x = np.real(v0 / (lam[0] - lam[1]) * (np.exp(lam[0] * t) - np.exp(lam[1] * t)))
    xd = np.real(v0 / (lam[0] - lam[1]) * (lam[0] * np.exp(lam[0] * t) - lam[1] * np.exp(lam[1] * t)))
    peak = np.abs(k * x + d * xd).max()
    assert d * v0 <= peak <= f_max
