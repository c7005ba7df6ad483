"""The gripper as a Drake system: it closes on the target's grasp frame G once the end effector E has held it within
the tolerances for the dwell, and from then on joins E's and G's bodies by the spring-damper of ffdrake.gripper.

Conventions: Drake's, angular first, in W (ffdrake.gripper). Inputs `body_poses` and `body_spatial_velocities` are
the plant's outputs of the same names (lists indexed by BodyIndex: X_WB and V_WB = [w_WB; v_WBo], in W).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce, SpatialVelocity
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.multibody.tree import BodyIndex, Frame, JacobianWrtVariable
from pydrake.systems.framework import BasicVector, Context, LeafSystem, ValueProducer

from ffdrake import gripper as gr
from ffdrake import layouts
from ffdrake.layouts import GRIPPER_STATUS
from ffdrake.conventions import cross
from ffdrake.systems.common import pose_from_port, pose_to_port

# The cache entry the outputs share: the joint's wrench on G ([t; f] in W at P) and P in E's and G's body frames.
_CACHE = layouts.Layout((("F_G", 6), ("p_EbP", 3), ("p_GbP", 3), ("F_E", 6)))


class Gripper(LeafSystem):
    """The gripper between the frame `ee_frame` (E) and the target's `grasp_frame` (G) of `plant`, closing by the
    `settings` (ffdrake.gripper.GripperSettings); checks at settings.check_rate_hz (periodic discrete updates from
    t = 0): open, it closes once E has held G within the tolerances at every check for dwell_s, recording X_EG0;
    closed, it records the peak loads at the checks. It never reopens.

    Inputs: `body_poses`, `body_spatial_velocities` (abstract, from the plant). Outputs: `spatial_forces` (abstract
    list of two ExternallyAppliedSpatialForce, on G's body and on E's body, both at the joint's point P; zero while
    open: feed them with the thrusters' into the plant's applied_spatial_force input), `status`
    (layouts.GRIPPER_STATUS, the discrete state), `grasp_wrench` (6: the joint's [torque; force] on G's body, in W,
    the torque about P) and `ee_wrench` (6: the joint's wrench on E's body as a wrist force-torque sensor at E reads
    it, [force; torque about Eo] in E, the paper's order)."""

    def __init__(self, plant: MultibodyPlant, ee_frame: Frame, grasp_frame: Frame, settings: gr.GripperSettings):
        super().__init__()
        self._settings = settings
        self._E, self._G = ee_frame.body().index(), grasp_frame.body().index()
        X_BE, X_BG = ee_frame.GetFixedPoseInBodyFrame(), grasp_frame.GetFixedPoseInBodyFrame()
        self._R_BE, self._p_BE = X_BE.rotation().matrix(), X_BE.translation()
        self._R_BG, self._p_BG = X_BG.rotation().matrix(), X_BG.translation()
        ctx = plant.CreateDefaultContext()
        self._inertias = [(BodyIndex(k), plant.get_body(BodyIndex(k)).CalcSpatialInertiaInBodyFrame(ctx))
                          for k in range(1, plant.num_bodies())]
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._velocities = self.DeclareAbstractInputPort("body_spatial_velocities",
                                                         AbstractValue.Make([SpatialVelocity()]))
        x0 = np.zeros(GRIPPER_STATUS.size)
        at = GRIPPER_STATUS.slices
        x0[at["tolerance_since"]] = x0[at["close_time"]] = math.nan
        x0[at["pose_at_close"]] = pose_to_port(np.eye(3), np.zeros(3))
        state = self.DeclareDiscreteState(x0)
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / settings.check_rate_hz, 0.0, self._update)
        value = AbstractValue.Make(BasicVector(_CACHE.size))
        self._cache = self.DeclareCacheEntry(
            "grasp joint", ValueProducer(allocate=value.Clone, calc=self._calc),
            {self._poses.ticket(), self._velocities.ticket(), self.xd_ticket()})
        # the two forces the output writes and copies out (their bodies fixed once)
        self._pair = [ExternallyAppliedSpatialForce(), ExternallyAppliedSpatialForce()]
        self._pair[0].body_index, self._pair[1].body_index = self._G, self._E
        self.DeclareAbstractOutputPort("spatial_forces", lambda: AbstractValue.Make(list(self._pair)),
                                       self._calc_forces, prerequisites_of_calc={self._cache.ticket()})
        self.DeclareStateOutputPort("status", state)
        self.DeclareVectorOutputPort("grasp_wrench", 6, self._calc_wrench, prerequisites_of_calc={self._cache.ticket()})
        self.DeclareVectorOutputPort("ee_wrench", 6, self._calc_ee_wrench, prerequisites_of_calc={self._cache.ticket()})

    @property
    def settings(self) -> gr.GripperSettings:
        return self._settings

    def _frames(self, context: Context):
        """(R_WE, p_WE, R_WG, p_WG, V_WE, V_WG, X_WEb, X_WGb): E's and G's poses and spatial velocities (of Eo, Go)
        in W, and their bodies' poses."""
        poses, vels = self._poses.Eval(context), self._velocities.Eval(context)
        out = []
        for body, R_BF, p_BF in ((self._E, self._R_BE, self._p_BE), (self._G, self._R_BG, self._p_BG)):
            X, V = poses[body], vels[body]
            R_WB, p_WB = X.rotation().matrix(), X.translation()
            p_WF = p_WB + R_WB @ p_BF
            w = V.rotational()
            out.append((R_WB @ R_BF, p_WF, np.concatenate([w, V.translational() + cross(w, p_WF - p_WB)]), X))
        (R_WE, p_WE, V_WE, X_E), (R_WG, p_WG, V_WG, X_G) = out
        return R_WE, p_WE, R_WG, p_WG, V_WE, V_WG, X_E, X_G

    def _calc(self, context: Context, value) -> None:
        y = value.get_mutable_value().get_mutable_value()
        s = context.get_discrete_state_vector().value()
        at = GRIPPER_STATUS.slices
        if not s[at["closed"]][0]:
            y[:] = 0.0
            return
        R_WE, p_WE, R_WG, p_WG, V_WE, V_WG, X_E, X_G = self._frames(context)
        R_EG0, p_EG0 = pose_from_port(s[at["pose_at_close"]])
        F, p_WP = gr.grasp_wrench(self._settings, R_WE, p_WE, R_WG, p_WG, R_EG0, p_EG0, V_WE, V_WG)
        y[_CACHE.slices["F_G"]] = F
        y[_CACHE.slices["p_EbP"]] = X_E.rotation().matrix().T @ (p_WP - X_E.translation())
        y[_CACHE.slices["p_GbP"]] = X_G.rotation().matrix().T @ (p_WP - X_G.translation())
        # what a wrist force-torque sensor at E reads: the joint's wrench on E's body, [f; t about Eo] in E
        f_E, t_E = -F[3:6], -F[0:3] + cross(p_WP - p_WE, -F[3:6])
        y[_CACHE.slices["F_E"]] = np.concatenate([R_WE.T @ f_E, R_WE.T @ t_E])

    def _calc_forces(self, context: Context, output) -> None:
        y = self._cache.Eval(context).get_value()
        F = y[_CACHE.slices["F_G"]]
        on_G, on_E = self._pair
        on_G.p_BoBq_B, on_G.F_Bq_W = y[_CACHE.slices["p_GbP"]], SpatialForce(F[0:3], F[3:6])
        on_E.p_BoBq_B, on_E.F_Bq_W = y[_CACHE.slices["p_EbP"]], SpatialForce(-F[0:3], -F[3:6])
        output.set_value(self._pair)

    def _calc_wrench(self, context: Context, output) -> None:
        output.SetFromVector(self._cache.Eval(context).get_value()[_CACHE.slices["F_G"]])

    def _calc_ee_wrench(self, context: Context, output) -> None:
        output.SetFromVector(self._cache.Eval(context).get_value()[_CACHE.slices["F_E"]])

    def _update(self, context: Context, discrete_state) -> None:
        s = np.array(context.get_discrete_state_vector().value())
        at = GRIPPER_STATUS.slices
        if s[at["closed"]][0]:
            F = self._cache.Eval(context).get_value()[_CACHE.slices["F_G"]]
            s[at["peak_torque"]] = max(s[at["peak_torque"]][0], np.linalg.norm(F[0:3]))
            s[at["peak_force"]] = max(s[at["peak_force"]][0], np.linalg.norm(F[3:6]))
            discrete_state.set_value(s)
            return
        t = context.get_time()
        R_WE, p_WE, R_WG, p_WG, V_WE, V_WG, _, _ = self._frames(context)
        R_EG, p_EG, V_rel = gr.relative_motion(R_WE, p_WE, R_WG, p_WG, V_WE, V_WG)
        if not gr.within_tolerances(self._settings, R_EG, p_EG, V_rel):
            s[at["tolerance_since"]] = math.nan
        else:
            if math.isnan(s[at["tolerance_since"]][0]):
                s[at["tolerance_since"]] = t
            if t - s[at["tolerance_since"]][0] >= self._settings.dwell_s * (1.0 - 1e-9):
                F, _ = gr.grasp_wrench(self._settings, R_WE, p_WE, R_WG, p_WG, R_EG, p_EG, V_WE, V_WG)
                s[at["closed"]], s[at["close_time"]] = 1.0, t
                s[at["pose_at_close"]] = pose_to_port(R_EG, p_EG)
                s[at["twist_at_close"]] = V_rel
                s[at["energy_at_close"]] = self._relative_energy(context)
                s[at["peak_torque"]], s[at["peak_force"]] = np.linalg.norm(F[0:3]), np.linalg.norm(F[3:6])
        discrete_state.set_value(s)

    def _relative_energy(self, context: Context) -> float:
        """T_rel of gripper.load_bound: the bodies' kinetic energy minus h^T M_sys^-1 h / 2, M_sys their spatial
        inertia locked together and h their momentum (both about Wo, in W); the bodies' default inertias."""
        poses, vels = self._poses.Eval(context), self._velocities.Eval(context)
        M_sys, h, T = np.zeros((6, 6)), np.zeros(6), 0.0
        for body, M_Bo_B in self._inertias:
            X, V = poses[body], vels[body]
            p = X.translation()
            M = M_Bo_B.ReExpress(X.rotation()).Shift(-p).CopyToFullMatrix6()
            w = V.rotational()
            V_Wo = np.concatenate([w, V.translational() - cross(w, p)])  # the velocity of B's point at Wo
            h_B = M @ V_Wo
            M_sys += M
            h += h_B
            T += 0.5 * V_Wo @ h_B
        return float(T - 0.5 * h @ np.linalg.solve(M_sys, h))


def grasp_mobility(plant: MultibodyPlant, context: Context, ee_frame: Frame, grasp_frame: Frame) -> np.ndarray:
    """The 6x6 mobility J_rel M^-1 J_rel^T of G's motion relative to E's body at Go (Drake order [angular; linear],
    in W) at the plant's `context`: J_rel = J_G - J_E, Drake's spatial-velocity Jacobians (wrt v) of G at Go and of
    E's body's point at Go. With passive joints this is the most mobile the servicer can be (locking or driving
    them only lowers it): the input of gripper.reduced_mass_and_inertia."""
    W = plant.world_frame()
    p_WG = grasp_frame.CalcPoseInWorld(context).translation()
    p_EG = ee_frame.CalcPoseInWorld(context).inverse() @ p_WG
    J = (plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, grasp_frame, np.zeros(3), W, W)
         - plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, ee_frame, p_EG, W, W))
    return J @ np.linalg.solve(plant.CalcMassMatrix(context), J.T)

