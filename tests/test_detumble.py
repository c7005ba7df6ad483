"""ffdrake.detumble and ffdrake.systems.detumble against Drake: the joined system (J1), (J2) against a plant of the
servicer with the target's body WELDED to E at X_EP = X_EG0 X_GP (an independent computation of H_J, c_J, the
forward dynamics and the momentum); the wrist-sensor law (J3) against the servicer's plant alone under a wrench on E;
(J1) = (J3) for a rigid grasp, with F_E Drake's weld reaction; the closed loop with Drake's Propeller and the weld's
reaction as the wrist sensor; minimum_duration on a case done by hand.

Conventions: Drake's velocities [w_WB_W; v_WBo_W; qdot], the paper's v = [v_b; w_b; qdot] (base body twist in B).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, ZeroOrderHold

from ffdrake import detumble as dt
from ffdrake import dynamics as dyn
from ffdrake.conventions import (base_velocity_map, rotation_from_quaternion, rotation_from_rotation_vector,
                                 spatial_momentum_to_paper)
from ffdrake.errors import ScenarioError
from ffdrake.fast import OK, FastModel
from ffdrake.fast import joined as fj
from ffdrake.models import model_path, target_path
from ffdrake.momentum_management import MomentumGains
from ffdrake.plant import FreeFloatingPlant, X_TB_from_world
from ffdrake.systems.common import pose_to_port
from ffdrake.systems.detumble import (DetumbleController, JoinedMomentum, detumble_inputs, joined_momentum_inputs,
                                      joint_torque_limits)
from ffdrake.systems.thrusters import add_thrusters
from ffdrake.target import target_body
from ffdrake.thrusters import faces12

N_STATES = 3
# CLOSED_FORM: two closed-form double-precision evaluations (ffdrake's Jacobian sums plus the payload's 6 x 6 terms,
#   Drake's recursive algorithms on the welded plant) of O(1e2-1e4) matrices; rounding ~1e-15 relative times the
#   condition of H_Jb's solve (~1e3) in the law (measured <= 4e-15 for H_J, c_J, h_J, the weld reaction and (J1) =
#   (J3); <= 6e-13 for qdd against Drake's forward dynamics): 1e-9 leaves >= 1e3 of margin
#   and is ~8 orders below a missing term (without the gyroscopic term c_J is off by 0.26-3.4 relative here).
CLOSED_FORM = 1e-9


def rel_err(actual, expected) -> float:
    return float(np.linalg.norm(np.asarray(actual) - np.asarray(expected)) / np.linalg.norm(expected))


def small_pose(rng) -> tuple[np.ndarray, np.ndarray]:
    """A random X_EG0 near the identity: a rotation of ~0.1 rad about a random axis, an offset of ~3 cm."""
    return rotation_from_rotation_vector(rng.normal(scale=0.1, size=3)), rng.normal(scale=0.03, size=3)


def set_drake_state(plant: MultibodyPlant, ctx, R_WB, p_WB, q, v) -> None:
    """Drake's state from the paper's, for a plant whose only free coordinates are the servicer's: [quat_WB; p_WB;
    q], [R_WB w_b; R_WB v_b; qdot]."""
    plant.SetPositions(ctx, np.concatenate([RotationMatrix(R_WB).ToQuaternion().wxyz(), p_WB, q]))
    plant.SetVelocities(ctx, np.concatenate([R_WB @ v[3:6], R_WB @ v[0:3], v[6:]]))


class Welded:
    """The servicer (free_floating_7dof) with the target's body welded to E at X_EP = X_EG0 X_GP, in a plain
    MultibodyPlant (continuous, zero gravity) added to `builder` if given; `weld` the WeldJoint (parent E, child the
    target's body) and (R_EJc, p_EJc) the pose of its child frame Jc in E."""

    def __init__(self, R_EG, p_EG, builder: DiagramBuilder | None = None):
        self.body = target_body(target_path("target_satellite"))
        plant = MultibodyPlant(0.0)
        if builder is not None:
            builder.AddNamedSystem("plant", plant)
        parser = Parser(plant)
        (self.robot,) = parser.AddModels(str(model_path("free_floating_7dof")))
        (self.target,) = parser.AddModels(str(target_path("target_satellite")))
        X_EG = RigidTransform(RotationMatrix(R_EG), p_EG)
        X_PG = RigidTransform(RotationMatrix(self.body.R_BG), self.body.p_BG)
        self.ee = plant.GetFrameByName("ee", self.robot)
        self.weld = plant.WeldFrames(self.ee, plant.GetBodyByName(self.body.body, self.target).body_frame(),
                                     X_EG @ X_PG.inverse())
        plant.mutable_gravity_field().set_gravity_vector(np.zeros(3))
        plant.Finalize()
        self.plant = plant
        self.ffp = FreeFloatingPlant(plant, None, self.robot, None, "ee", "", target=self.target)
        self.n = self.ffp.n
        self.base = self.ffp.base_body()
        X_EJc = self.weld.frame_on_child().CalcPose(plant.CreateDefaultContext(), self.ee)  # fixed by the weld
        self.R_EJc, self.p_EJc = X_EJc.rotation().matrix(), X_EJc.translation()

    def momentum_T(self, ctx, X_WT: RigidTransform) -> np.ndarray:
        """Drake's momentum of servicer and target about To, in T: [linear; angular]."""
        h = self.plant.CalcSpatialMomentumInWorldAboutPoint(ctx, X_WT.translation())
        return spatial_momentum_to_paper(X_WT.rotation().matrix(), h.rotational(), h.translational())

    def ee_wrench(self, reactions: list[SpatialForce]) -> np.ndarray:
        """What a wrist force-torque sensor at E reads, [force; torque about Eo] in E (paper order), from the plant's
        reaction_forces (per joint F_CJc_Jc: the joint's spatial force on its child body C at Jc, expressed in Jc,
        Drake's order [torque; force]): the weld's on the target, reversed (the wrench on E's body), moved to Eo."""
        F = reactions[int(self.weld.index())]
        f_E = -self.R_EJc @ F.translational()
        return np.concatenate([f_E, -self.R_EJc @ F.rotational() + np.cross(self.p_EJc, f_E)])


@pytest.fixture(scope="module")
def cases(robot7, module_draw):
    """Per state: the welded plant at a random grasp, the Drake context, the state and a random X_WT (seeded). Shared
    by the module's tests, which only read the contexts (forward() fixes its inputs on a clone)."""
    draw, out = module_draw, []
    for _ in range(N_STATES):
        R_EG, p_EG = small_pose(draw.rng)
        w = Welded(R_EG, p_EG)
        R, p, q, v = draw.state(robot7.model)
        ctx = w.plant.CreateDefaultContext()
        set_drake_state(w.plant, ctx, R, p, q, v)
        X_WT = RigidTransform(RotationMatrix(draw.rotation()), draw.rng.normal(scale=2.0, size=3))
        out.append(dict(w=w, ctx=ctx, R=R, p=p, q=q, v=v, X_WT=X_WT, R_EG=R_EG, p_EG=p_EG,
                        M_P=dt.payload_inertia(w.body, R_EG, p_EG)))
    return out


def reference_terms(model, c):
    """The servicer's H, S, J, J_dot of ffdrake.dynamics at the case's state (in T), X_TB, and the joined (H_J, c_J)
    (paper order)."""
    R_TB, p_TB = X_TB_from_world(c["X_WT"], c["R"], c["p"])
    kin = model.kinematics(R_TB, p_TB, c["q"], c["v"])
    H, S, J, Jd = dyn.mass_matrix(kin), dyn.coriolis_matrix(kin), dyn.ee_jacobian(kin), dyn.ee_jacobian_dot(kin)
    return dict(R_TB=R_TB, p_TB=p_TB, H=H, S=S, J=J, J_dot=Jd, joined=dt.joined_dynamics(H, S, J, Jd, c["v"], c["M_P"]))


def random_wrench(rng, force: float, torque: float) -> np.ndarray:
    """[force; torque] with N(0, force^2) and N(0, torque^2) components (paper order)."""
    return np.concatenate([rng.normal(scale=force, size=3), rng.normal(scale=torque, size=3)])


def test_payload_inertia_equals_drakes_spatial_inertia(cases):
    """M_P against Drake's SpatialInertia of the welded body about Eo in E (angular first there)."""
    for c in cases:
        w = c["w"]
        M = w.plant.GetBodyByName(w.body.body, w.target).CalcSpatialInertiaInBodyFrame(c["ctx"])
        X_EP = w.plant.GetBodyByName(w.body.body, w.target).body_frame().CalcPose(c["ctx"], w.ee)
        M_E = M.ReExpress(X_EP.rotation()).Shift(-X_EP.translation()).CopyToFullMatrix6()  # about Eo, in E
        swap = np.block([[np.zeros((3, 3)), np.eye(3)], [np.eye(3), np.zeros((3, 3))]])
        assert rel_err(c["M_P"], swap @ M_E @ swap) < CLOSED_FORM


def test_joined_dynamics_equal_drakes_welded_plant(robot7, cases):
    """H_J = P M_drake P^T and c_J = P C_drake + P M_drake Pdot^T v (test_dynamics derives the map) to 1e-9."""
    for c in cases:
        w, ctx, v = c["w"], c["ctx"], c["v"]
        P = base_velocity_map(c["R"], w.n)
        M_d, C_d = w.plant.CalcMassMatrix(ctx), w.plant.CalcBiasTerm(ctx)
        Pdot_T_v = np.concatenate([np.zeros(3), c["R"] @ np.cross(v[3:6], v[0:3]), np.zeros(w.n)])
        ref = reference_terms(robot7.model, c)
        H_J, c_J = ref["joined"]
        assert rel_err(H_J, P @ M_d @ P.T) < CLOSED_FORM
        assert rel_err(c_J, P @ C_d + P @ M_d @ Pdot_T_v) < CLOSED_FORM
        assert np.linalg.norm(ref["J"].T @ c["M_P"] @ ref["J"]) > 0.1 * np.linalg.norm(ref["H"])  # the payload matters


def applied_force(body, p_BoBq_B, R_WF, F) -> ExternallyAppliedSpatialForce:
    """The wrench F = [force; torque about Bq] in frame F (paper order) on `body` at Bq, as Drake's applied force
    ([torque; force] in W)."""
    force = ExternallyAppliedSpatialForce()
    force.body_index = body.index()
    force.p_BoBq_B = p_BoBq_B
    force.F_Bq_W = SpatialForce(R_WF @ F[3:], R_WF @ F[:3])
    return force


def forward(plant: MultibodyPlant, ctx, tau, forces: list[ExternallyAppliedSpatialForce]):
    """A clone of ctx with the actuation tau and the applied `forces` fixed (Drake's forward dynamics and reaction
    forces evaluate on it)."""
    ctx = ctx.Clone()
    plant.get_actuation_input_port().FixValue(ctx, tau)
    plant.get_applied_spatial_force_input_port().FixValue(ctx, forces)
    return ctx


def forward_qdd(plant: MultibodyPlant, ctx, n: int) -> np.ndarray:
    """Drake's joint accelerations at ctx (the servicer's joints last in the state)."""
    return plant.EvalTimeDerivatives(ctx).CopyToVector()[-n:]


def test_joint_hold_gives_qdd_des_under_drakes_forward_dynamics(robot7, cases):
    """The (J1) law's tau with a random F_b, applied to the welded plant: Drake's qdd = qdd_des (1e-9 relative)."""
    rng = np.random.default_rng(3)
    gains = dt.HoldGains(k_p=4.0, k_d=4.0)
    for c in cases:
        w = c["w"]
        H_J, c_J = reference_terms(robot7.model, c)["joined"]
        F_b = random_wrench(rng, 20.0, 10.0)
        q_hold = c["q"] + rng.normal(scale=0.05, size=w.n)
        tau_max = joint_torque_limits(w.ffp)
        out = dt.joint_hold_torque(H_J, c_J, F_b, c["q"], c["v"][6:], q_hold, gains, tau_max)
        assert not out.saturated
        ctx = forward(w.plant, c["ctx"], out.tau, [applied_force(w.base, np.zeros(3), c["R"], F_b)])
        assert rel_err(forward_qdd(w.plant, ctx, w.n), out.qdd_des) < CLOSED_FORM
        # clipped: the flag, and the torques at the bounds
        small = 0.5 * np.abs(out.tau).max() * np.ones(w.n)
        clipped = dt.joint_hold_torque(H_J, c_J, F_b, c["q"], c["v"][6:], q_hold, gains, small)
        assert clipped.saturated and np.all(np.abs(clipped.tau) <= small)


def test_wrist_law_gives_qdd_des_on_the_servicer_alone(robot7, cases):
    """(J3): the servicer's plant without the target, a random wrench F_E on E's body at Eo (in E) and the base
    wrench F_b; the law joint_hold_torque(H, wrist_bias(S, v, J, F_E)) gives torques under which Drake's qdd =
    qdd_des (1e-9 relative). Without F_E on E the same torques miss qdd_des by > 100 % (measured >= 98 times
    |qdd_des|: F_E matters here)."""
    rng = np.random.default_rng(5)
    plant, n, gains = robot7.ffp.plant, robot7.n, dt.HoldGains()
    ee = plant.GetFrameByName(robot7.ffp.ee_frame, robot7.ffp.instance)
    tau_max = joint_torque_limits(robot7.ffp)
    for c in cases:
        ref = reference_terms(robot7.model, c)
        ctx = plant.CreateDefaultContext()
        set_drake_state(plant, ctx, c["R"], c["p"], c["q"], c["v"])
        F_b, F_E = random_wrench(rng, 20.0, 10.0), random_wrench(rng, 50.0, 20.0)
        q_hold = c["q"] + rng.normal(scale=0.05, size=n)
        bias = dt.wrist_bias(ref["S"], c["v"], ref["J"], F_E)
        out = dt.joint_hold_torque(ref["H"], bias, F_b, c["q"], c["v"][6:], q_hold, gains, tau_max)
        assert not out.saturated
        R_WE = ee.CalcPoseInWorld(ctx).rotation().matrix()
        on_E = applied_force(ee.body(), ee.GetFixedPoseInBodyFrame().translation(), R_WE, F_E)
        on_B = applied_force(robot7.ffp.base_body(), np.zeros(3), c["R"], F_b)
        assert rel_err(forward_qdd(plant, forward(plant, ctx, out.tau, [on_B, on_E]), n), out.qdd_des) < CLOSED_FORM
        assert rel_err(forward_qdd(plant, forward(plant, ctx, out.tau, [on_B]), n), out.qdd_des) > 1.0


def test_rigid_grasp_wrist_law_equals_the_joined_law(robot7, cases):
    """(J1) = (J3) for a rigid grasp: with F_E = -(M_P nu_e' + g_P(nu_e)) at the accelerations the (J1) law gives
    (nu_e' = J vdot + J_dot v, vdot = [vdot_b; qdd_des]), joint_hold_torque(H, wrist_bias(S, v, J, F_E)) gives (J1)'s
    tau and vdot_b (1e-9 relative: the same linear system rearranged). And that F_E is Drake's: the welded plant's
    weld reaction under (J1)'s tau and F_b, read as the wrist sensor (Welded.ee_wrench), equals it to 1e-9."""
    rng = np.random.default_rng(7)
    gains = dt.HoldGains()
    for c in cases:
        w, v = c["w"], c["v"]
        ref = reference_terms(robot7.model, c)
        H_J, c_J = ref["joined"]
        tau_max = joint_torque_limits(w.ffp)
        F_b, q_hold = random_wrench(rng, 20.0, 10.0), c["q"] + rng.normal(scale=0.05, size=w.n)
        joined = dt.joint_hold_torque(H_J, c_J, F_b, c["q"], v[6:], q_hold, gains, tau_max)
        vdot = np.concatenate([joined.vdot_b, joined.qdd_des])
        J = ref["J"]
        F_E = -(c["M_P"] @ (J @ vdot + ref["J_dot"] @ v) + dt.gyroscopic_wrench(c["M_P"], J @ v))
        wrist = dt.joint_hold_torque(ref["H"], dt.wrist_bias(ref["S"], v, J, F_E), F_b, c["q"], v[6:], q_hold, gains,
                                     tau_max)
        assert rel_err(wrist.tau, joined.tau) < CLOSED_FORM
        assert rel_err(wrist.vdot_b, joined.vdot_b) < CLOSED_FORM
        ctx = forward(w.plant, c["ctx"], joined.tau, [applied_force(w.base, np.zeros(3), c["R"], F_b)])
        assert rel_err(w.ee_wrench(w.plant.get_reaction_forces_output_port().Eval(ctx)), F_E) < CLOSED_FORM


def test_joint_torque_limits_are_the_sdf_efforts(cases):
    assert np.array_equal(joint_torque_limits(cases[0]["w"].ffp), np.full(7, 1e6))


def test_joined_momentum_equals_drakes(robot7, cases):
    """h_J (J2) against Drake's momentum of the welded plant about To in T (1e-9)."""
    for c in cases:
        ref = reference_terms(robot7.model, c)
        R_TB, p_TB = ref["R_TB"], ref["p_TB"]
        h_J = dt.joined_momentum(R_TB, p_TB, ref["H"][:6], ref["J"], c["v"], c["M_P"])
        assert rel_err(h_J, c["w"].momentum_T(c["ctx"], c["X_WT"])) < CLOSED_FORM


def test_joined_com_equals_drakes(robot7, cases):
    """p_TC (detumble.joined_com) against Drake's CoM of the welded plant, moved into T (1e-9 m: the same sums)."""
    for c in cases:
        ref = reference_terms(robot7.model, c)
        p_WC = c["w"].plant.CalcCenterOfMassPositionInWorld(c["ctx"])
        p_TC = c["X_WT"].inverse().multiply(p_WC)
        assert np.abs(dt.joined_com(ref["R_TB"], ref["p_TB"], ref["H"][:6], ref["J"], c["M_P"]) - p_TC).max() < 1e-9


def _fixed_inputs(system, ctx, c, ref, F_b, F_E, q_hold):
    values = {"q": c["q"], "qdot": c["v"][6:], "base_pose": pose_to_port(ref["R_TB"], ref["p_TB"]),
              "base_twist": c["v"][:6], "wrench": F_b, "ee_wrench": F_E, "grasp": pose_to_port(c["R_EG"], c["p_EG"]),
              "q_hold": q_hold}
    n = c["w"].n
    layout = detumble_inputs(n) if isinstance(system, DetumbleController) else joined_momentum_inputs(n)
    for name in layout.names:
        system.GetInputPort(name).FixValue(ctx, values[name])


def test_systems_match_the_reference_and_report_their_cost(robot7, cases):
    """DetumbleController (FastModel's terms) against joint_hold_torque(H, wrist_bias(S, v, J, F_E)) on the
    reference terms (ffdrake.dynamics) and JoinedMomentum against joined_momentum, to 1e-9; the `saturated` flag
    and the clipped torques at half the largest torque; prints the controller's cost per evaluation."""
    c = cases[0]
    ref = reference_terms(robot7.model, c)
    F_b, q_hold = np.array([5.0, -3.0, 2.0, 1.0, 0.5, -2.0]), c["q"] + 0.01
    F_E = np.array([40.0, -25.0, 10.0, 6.0, -3.0, 8.0])
    gains = dt.HoldGains()
    tau_max = joint_torque_limits(c["w"].ffp)
    law = DetumbleController(robot7.model, tau_max, gains)
    ctx = law.CreateDefaultContext()
    _fixed_inputs(law, ctx, c, ref, F_b, F_E, q_hold)
    bias = dt.wrist_bias(ref["S"], c["v"], ref["J"], F_E)
    expected = dt.joint_hold_torque(ref["H"], bias, F_b, c["q"], c["v"][6:], q_hold, gains, tau_max)
    assert rel_err(law.GetOutputPort("tau").Eval(ctx), expected.tau) < CLOSED_FORM
    assert law.GetOutputPort("saturated").Eval(ctx)[0] == 0.0
    small = 0.5 * np.abs(expected.tau).max() * np.ones(c["w"].n)
    clipped = DetumbleController(robot7.model, small, gains)
    cctx = clipped.CreateDefaultContext()
    _fixed_inputs(clipped, cctx, c, ref, F_b, F_E, q_hold)
    assert clipped.GetOutputPort("saturated").Eval(cctx)[0] == 1.0
    assert rel_err(clipped.GetOutputPort("tau").Eval(cctx), np.clip(expected.tau, -small, small)) < CLOSED_FORM
    hm = JoinedMomentum(robot7.model, c["w"].body)
    hctx = hm.CreateDefaultContext()
    _fixed_inputs(hm, hctx, c, ref, F_b, F_E, q_hold)
    h_J = dt.joined_momentum(ref["R_TB"], ref["p_TB"], ref["H"][:6], ref["J"], c["v"], c["M_P"])
    assert rel_err(hm.GetOutputPort("h").Eval(hctx), h_J) < CLOSED_FORM
    p_TC = dt.joined_com(ref["R_TB"], ref["p_TB"], ref["H"][:6], ref["J"], c["M_P"])
    assert np.abs(hm.GetOutputPort("com").Eval(hctx) - p_TC).max() < 1e-12
    port = law.GetInputPort("q")
    k, t0 = 200, time.perf_counter()
    for i in range(k):
        port.FixValue(ctx, c["q"] + 1e-9 * i)  # a new q each time: the law's cache entry is recomputed
        law.GetOutputPort("tau").Eval(ctx)
    print(f"\nDetumbleController: {1e6 * (time.perf_counter() - t0) / k:.0f} us per evaluation")


# COMPILED: fast.joined against its numpy reference on the same H, S, J (FastModel's): the same sums in another
#   order, ~1e-16 relative each, times the condition of H_b's solve (~1e3) in the law: 1e-12 leaves >= 1e1 of margin
#   and is far below any wrong term.
COMPILED = 1e-12


def test_compiled_cores_match_the_numpy_reference(robot7, cases):
    """fast.joined's HOLD (unclipped and clipped) and MOMENTUM against detumble.joint_hold_torque(H, wrist_bias(S, v,
    J, F_E)), joined_momentum and joined_com on FastModel's H, S, J, and its payload inertia against payload_inertia,
    to 1e-12 relative; the memo's M_P follows a new grasp."""
    fast = FastModel(robot7.model)
    rng = np.random.default_rng(7)
    body = cases[0]["w"].body
    parameters = fj.body_parameters(body.mass, body.R_BG, body.p_BG, body.com_B, body.I_B)
    memo, z1, n = fj.new_memo(), np.zeros(0), robot7.n
    for c in cases:
        R_TB, p_TB = X_TB_from_world(c["X_WT"], c["R"], c["p"])
        q, v, pose = c["q"], c["v"], pose_to_port(R_TB, p_TB)
        F_b, F_E, q_hold = random_wrench(rng, 5.0, 2.0), random_wrench(rng, 40.0, 8.0), q + rng.normal(0, 0.01, n)
        t = fast.terms(R_TB, p_TB, q, v)
        gains = dt.HoldGains()
        expected = dt.joint_hold_torque(t["H"], dt.wrist_bias(t["S"], v, t["J"], F_E), F_b, q, v[6:], q_hold, gains,
                                        np.full(n, 1e6))
        for tau_max in (np.full(n, 1e6), 0.5 * np.abs(expected.tau).max() * np.ones(n)):
            y = np.empty(n + 1)
            prm = np.concatenate([[gains.k_p, gains.k_d], tau_max])
            assert fj.evaluate(fj.MODE_HOLD, *fast.kernel_args, q, v[6:], pose, v[:6], F_b, F_E, q_hold, prm,
                               y) == OK
            clipped = np.clip(expected.tau, -tau_max, tau_max)
            assert rel_err(y[:n], clipped) < COMPILED
            assert y[n] == float((clipped != expected.tau).any())
        grasp = pose_to_port(c["R_EG"], c["p_EG"])
        M = np.empty((6, 6))
        fj.payload_inertia(parameters, grasp, M)
        assert rel_err(M, c["M_P"]) < COMPILED
        y = np.empty(9)
        assert fj.evaluate(fj.MODE_MOMENTUM, *fast.kernel_args, q, v[6:], pose, v[:6], grasp, memo, z1, parameters,
                           y) == OK
        assert rel_err(memo[12:].reshape(6, 6), c["M_P"]) < COMPILED  # recomputed for this case's grasp
        T, _, _ = fast.joint_terms(q)
        assert rel_err(y[:6], dt.joined_momentum(R_TB, p_TB, T[6:12], T[0:6], v, c["M_P"])) < COMPILED
        assert rel_err(y[6:], dt.joined_com(R_TB, p_TB, T[6:12], T[0:6], c["M_P"])) < COMPILED


def test_minimum_duration_on_a_hand_case():
    """faces12 with f_max = 10 N on a 1 m cube (lever 0.4 m): forces up to 20 N and torques up to 8 N m along
    each axis, F = 20 sqrt(3) N and N = 8 sqrt(3) N m at the corners. The CoM at To, the base at d = 1 m:
    h = [p; L] with p = (60, 0, 0) N s and L = (0, 0, 100) N m s about To = C: |p| / F = 1.732 s and |L| / (N + d F)
    = 100 / (28 sqrt(3)) = 2.062 s, so 2.062 s; with the CoM moved to (0, 1, 0) the angular momentum about C is
    L - p_TC x p = (0, 0, 160), 3.299 s."""
    layout = faces12(1.0, 10.0)
    h = np.array([60.0, 0.0, 0.0, 0.0, 0.0, 100.0])
    t = dt.minimum_duration(h, layout, np.zeros(3), np.array([1.0, 0.0, 0.0]))
    assert abs(t - 100.0 / (28.0 * np.sqrt(3.0))) < 1e-6
    t_moved = dt.minimum_duration(h, layout, np.array([0.0, 1.0, 0.0]), np.array([1.0, 1.0, 0.0]))
    assert abs(t_moved - 160.0 / (28.0 * np.sqrt(3.0))) < 1e-6
    assert abs(dt.minimum_duration(np.array([60.0, 0, 0, 0, 0, 0]), layout, np.zeros(3), np.zeros(3))
               - 3.0 / np.sqrt(3.0)) < 1e-6
    dt.check_duration(2.1, t)
    with pytest.raises(ScenarioError, match=r"duration_s = 2 s is shorter than the 2.06 s"):
        dt.check_duration(2.0, t)


# ---------------------------------------------------------------------------------------------------------------
# The closed loop: the welded plant, Drake's Propeller, the momentum manager on h_J, the law at 2 kHz.


class WeldedTruth(LeafSystem):
    """The servicer's state in the ports of the detumble systems and the momentum manager (from the robot's
    Drake state, T at X_WT): `q`, `qdot`, `base_pose` (X_TB), `base_twist` (nu_b in B), `ee_pose` (X_TE)."""

    def __init__(self, model: dyn.RobotModel, X_WT: RigidTransform):
        super().__init__()
        n = model.n
        self._model, self._X_WT = model, X_WT
        self._x = self.DeclareVectorInputPort("x", 13 + 2 * n)
        at = {"q": slice(7, 7 + n), "qdot": slice(13 + n, 13 + 2 * n)}
        for name in ("q", "qdot"):
            self.DeclareVectorOutputPort(name, n, lambda ctx, out, s=at[name]: out.SetFromVector(
                self._x.Eval(ctx)[s]), prerequisites_of_calc={self._x.ticket()})
        self.DeclareVectorOutputPort("base_pose", 12, self._pose, prerequisites_of_calc={self._x.ticket()})
        self.DeclareVectorOutputPort("base_twist", 6, self._twist, prerequisites_of_calc={self._x.ticket()})
        self.DeclareVectorOutputPort("ee_pose", 12, self._ee, prerequisites_of_calc={self._x.ticket()})

    def _base(self, ctx):
        x = self._x.Eval(ctx)
        return X_TB_from_world(self._X_WT, rotation_from_quaternion(x[0:4]), x[4:7])

    def _pose(self, ctx, out):
        out.SetFromVector(pose_to_port(*self._base(ctx)))

    def _twist(self, ctx, out):
        x = self._x.Eval(ctx)
        n, R = self._model.n, rotation_from_quaternion(x[0:4])
        out.SetFromVector(np.concatenate([R.T @ x[10 + n:13 + n], R.T @ x[7 + n:10 + n]]))

    def _ee(self, ctx, out):
        R_TB, p_TB = self._base(ctx)
        R_BE, p_BE = self._model.ee_pose_in_base(self._x.Eval(ctx)[7:7 + self._model.n])
        out.SetFromVector(pose_to_port(R_TB @ R_BE, p_TB + R_TB @ p_BE))


class WristSensor(LeafSystem):
    """The welded plant's wrist force-torque sensor: `ee_wrench` (6, [force; torque about Eo] in E on E's body,
    Welded.ee_wrench) from the plant's `reaction_forces` (abstract, one SpatialForce per joint)."""

    def __init__(self, w: Welded):
        super().__init__()
        self._w = w
        self._in = self.DeclareAbstractInputPort("reaction_forces", AbstractValue.Make([SpatialForce()]))
        self.DeclareVectorOutputPort("ee_wrench", 6, self._calc, prerequisites_of_calc={self._in.ticket()})

    def _calc(self, ctx, out):
        out.SetFromVector(self._w.ee_wrench(self._in.Eval(ctx)))


LOOP_S = 10.0  # s: the momentum falls below 3e-4 of its initial value by 10 s (measured)
CONTROL_HZ = 2000.0  # Hz: the law's rate, and the wrist sensor's
F_MAX = 10.0  # N: the packaged thrusters (20 N and 9.36 N m along each axis)


@pytest.fixture(scope="module")
def closed_loop(robot7):
    """LOOP_S of the loop from the packaged paper state (q0, the paper's base twist, qdot = 0) plus a rigid 2 deg/s
    tumble of the joined system about its CoM (axis [1, 0.6, 0.3] in W), the grasp X_EG0 near the identity."""
    model = robot7.model
    rng = np.random.default_rng(11)
    R_EG, p_EG = small_pose(rng)
    builder = DiagramBuilder()
    w = Welded(R_EG, p_EG, builder)
    q0 = np.deg2rad([0.0, 60.0, 0.0, -60.0, 0.0, 30.0, 0.0])
    nu_b = np.concatenate([1e-3 * np.array([-2.0, 1.0, 53.0]), np.deg2rad([-0.2, -3.3, 0.2])])
    ctx = w.plant.CreateDefaultContext()
    set_drake_state(w.plant, ctx, np.eye(3), np.zeros(3), q0, np.concatenate([nu_b, np.zeros(7)]))
    p_WC = w.plant.CalcCenterOfMassPositionInWorld(ctx)
    axis = np.array([1.0, 0.6, 0.3]) / np.linalg.norm([1.0, 0.6, 0.3])
    w_tumble = np.deg2rad(2.0) * axis
    v0 = np.concatenate([nu_b + np.concatenate([np.cross(w_tumble, -p_WC), w_tumble]), np.zeros(7)])
    X_WT = RigidTransform()
    layout = faces12(f_max=F_MAX)
    truth = builder.AddNamedSystem("truth", WeldedTruth(model, X_WT))
    builder.Connect(w.plant.get_state_output_port(w.robot), truth.GetInputPort("x"))
    grasp = builder.AddNamedSystem("grasp", ConstantVectorSource(pose_to_port(R_EG, p_EG)))
    hold = builder.AddNamedSystem("q_hold", ConstantVectorSource(q0))
    law = builder.AddNamedSystem("law", DetumbleController(model, joint_torque_limits(w.ffp)))
    h_J = builder.AddNamedSystem("h_J", JoinedMomentum(model, w.body))
    for system in (law, h_J):
        for name in ("q", "qdot", "base_pose", "base_twist"):
            builder.Connect(truth.GetOutputPort(name), system.GetInputPort(name))
    builder.Connect(grasp.get_output_port(), h_J.GetInputPort("grasp"))
    builder.Connect(hold.get_output_port(), law.GetInputPort("q_hold"))
    sensor = builder.AddNamedSystem("wrist_sensor", WristSensor(w))
    builder.Connect(w.plant.get_reaction_forces_output_port(), sensor.get_input_port())
    wrist = builder.AddNamedSystem("wrist_hold", ZeroOrderHold(1.0 / CONTROL_HZ, 6))  # read at the control ticks
    builder.Connect(sensor.get_output_port(), wrist.get_input_port())
    builder.Connect(wrist.get_output_port(), law.GetInputPort("ee_wrench"))
    ports = add_thrusters(builder, w.ffp, model, layout, MomentumGains(1.0, 1.0), X_WT, rate_hz=100.0)
    builder.Connect(ports.spatial_forces, w.plant.get_applied_spatial_force_input_port())
    builder.Connect(truth.GetOutputPort("q"), ports.manager.GetInputPort("q"))
    builder.Connect(truth.GetOutputPort("ee_pose"), ports.manager.GetInputPort("ee_pose"))
    builder.Connect(h_J.GetOutputPort("h"), ports.manager.GetInputPort("h"))
    builder.Connect(ports.wrench, law.GetInputPort("wrench"))
    zoh = builder.AddNamedSystem("tau_hold", ZeroOrderHold(1.0 / CONTROL_HZ, model.n))
    builder.Connect(law.GetOutputPort("tau"), zoh.get_input_port())
    builder.Connect(zoh.get_output_port(), w.plant.get_actuation_input_port())
    diagram = builder.Build()
    sim = Simulator(diagram)
    root = sim.get_mutable_context()
    pc = w.plant.GetMyMutableContextFromRoot(root)
    set_drake_state(w.plant, pc, np.eye(3), np.zeros(3), q0, v0)
    integrator = sim.get_mutable_integrator()
    integrator.set_target_accuracy(1e-10)
    integrator.set_maximum_step_size(5e-4)
    h0 = w.momentum_T(pc, X_WT)
    t_min = dt.minimum_duration(h0, layout, X_WT.inverse().multiply(w.plant.CalcCenterOfMassPositionInWorld(pc)),
                                np.zeros(3))
    samples, t = [], 0.0
    sim.Initialize()
    while t < LOOP_S - 1e-9:
        t = min(t + 0.5, LOOP_S)
        sim.AdvanceTo(t)
        q = w.plant.GetPositions(pc, w.robot)[7:]
        samples.append((t, w.momentum_T(pc, X_WT), np.abs(q - q0).max(),
                        w.plant.CalcCenterOfMassPositionInWorld(pc)))
    impulse = ports.thrust_momentum.Eval(ports.thrust_momentum.get_system().GetMyContextFromRoot(root))
    return dict(h0=h0, samples=samples, t_min=t_min, thrust_momentum=impulse, p_WC0=p_WC)


def _about_com(h, p_TC):
    return np.concatenate([h[:3], h[3:] - np.cross(p_TC, h[:3])])


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_closed_loop_brings_the_joined_system_to_rest(closed_loop):
    """The joined momentum (linear, and angular about the joined CoM) below 1 % of its initial value at the end
    (measured 2.7e-4 and 1.5e-4 of it); the run was longer than minimum_duration's bound."""
    h0, samples = closed_loop["h0"], closed_loop["samples"]
    t_end, h_end, _, p_WC = samples[-1]
    c0 = _about_com(h0, closed_loop["p_WC0"])
    c1 = _about_com(h_end, p_WC)
    print(f"\nt_min {closed_loop['t_min']:.2f} s; |p| {np.linalg.norm(c0[:3]):.1f} -> {np.linalg.norm(c1[:3]):.2e}, "
          f"|L_C| {np.linalg.norm(c0[3:]):.1f} -> {np.linalg.norm(c1[3:]):.2e}; "
          f"max |q - q_hold| {max(s[2] for s in samples):.2e} rad")
    assert closed_loop["t_min"] < t_end
    assert np.linalg.norm(c1[:3]) < 0.01 * np.linalg.norm(c0[:3])
    assert np.linalg.norm(c1[3:]) < 0.01 * np.linalg.norm(c0[3:])


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_closed_loop_holds_the_joints(closed_loop):
    """The joints return to q_hold: at most 0.25 rad away at every 0.5 s and below 0.1 rad at the end (measured with
    the default gains: a peak of 0.168 rad near 5 s, 0.048 rad at 10 s). The reaction of a rigid weld depends on the
    torques applied, so reading it at the previous control tick makes (J3) a fixed-point iteration towards (J1)'s
    torques, whose gain has eigenvalues up to 0.99993 at q0 (the 800 kg payload against the arm's light links): the
    arm's accelerations follow qdd_des with a lag of ~h / (1 - 0.99993) ~ 7 s at h = 0.5 ms, and the hold is stable
    only for k_d / k_p above the lag (Routh on lag s^3 + s^2 + k_d s + k_p: k_d > lag k_p). The default's ratio is
    20 s; with k_p = k_d = 4 (ratio 1 s) the deviation grew to 0.28 rad by 10 s."""
    deviation = [s[2] for s in closed_loop["samples"]]
    assert max(deviation) < 0.25
    assert deviation[-1] < 0.1


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_closed_loop_momentum_changes_by_the_thrust_impulse(closed_loop):
    """h_J(t_end) - h_J(0) (Drake's momentum of the welded plant about To in T) equals the integral of the thrust
    wrench moved to To (WrenchInTarget, integrated): 1e-8 relative to |h_J(0)| (linear and angular apart; measured
    <= 5e-12: both are integrated by the same error-controlled integrator at accuracy 1e-10, so 1e-8 leaves 2e3 of
    margin, while joint torques that were not internal, or a wrench at the wrong point, would give O(1))."""
    h0, (_, h_end, _, _) = closed_loop["h0"], closed_loop["samples"][-1]
    d = h_end - h0 - closed_loop["thrust_momentum"]
    print(f"\nmomentum balance: {np.linalg.norm(d[:3]) / np.linalg.norm(h0[:3]):.1e} (linear), "
          f"{np.linalg.norm(d[3:]) / np.linalg.norm(h0[3:]):.1e} (angular) relative")
    assert np.linalg.norm(d[:3]) < 1e-8 * np.linalg.norm(h0[:3])
    assert np.linalg.norm(d[3:]) < 1e-8 * np.linalg.norm(h0[3:])
