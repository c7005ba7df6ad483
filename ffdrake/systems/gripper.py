"""The gripper as a Drake system: it closes on the target's grasp frame G once the end effector E has held it within
the tolerances for the dwell, and from then on joins E's and G's bodies by the spring-damper of ffdrake.gripper
(computed by the kernels of ffdrake.fast.grasp).

Conventions: Drake's, angular first, in W (ffdrake.gripper). The input `plant_state` is the plant's state output
(layouts.plant_state_with_target: the robot's then the target's positions, then their velocities, Drake's free-body
velocities [w; v] in W); E's frame comes from it by the robot's compiled kinematics (ffdrake.fast, the paper's
base twist [v_b; w_b] in B inside), G's from the target's free-body state and the fixed X_TG of the grasp frame.
"""

from __future__ import annotations

import math
from functools import partial

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.multibody.tree import BodyIndex, Frame, JacobianWrtVariable
from pydrake.systems.framework import BasicVector, Context, LeafSystem, ValueProducer

from ffdrake import gripper as gr
from ffdrake import layouts
from ffdrake.conventions import cross
from ffdrake.dynamics import RobotModel
from ffdrake.fast import MODE_EE_STATE, FastModel
from ffdrake.fast.grasp import (CHECK_OUT, JOINT_OUT, MODE_CHECK, MODE_JOINT, PLANT_STATE, gripper_data,
                                gripper_into, gripper_work_size)
from ffdrake.layouts import GRIPPER_STATUS
from ffdrake.plant import FreeFloatingPlant
from ffdrake.systems.common import pose_to_port

# The cache entry the outputs share while closed (fast.grasp.JOINT_OUT): the joint's wrench on G ([t; f] in W at P),
# P in E's and G's body frames and the wrist's reading. While open the outputs are zeros without it.
_CACHE = JOINT_OUT
_F_G, _F_E, _P_E, _P_G = (_CACHE.slice(k) for k in ("F_G", "F_E", "p_EbP", "p_GbP"))
_CHECK = CHECK_OUT.slices
_CLOSED = GRIPPER_STATUS.start("closed")


class Gripper(LeafSystem):
    """The gripper between the end effector E of `ffp`'s robot (ffp.ee(), the frame of `model`, the robot's
    dynamics.RobotModel) and the target's `grasp_frame` (G, on the target's free body), closing by the `settings`
    (ffdrake.gripper.GripperSettings); checks at settings.check_rate_hz (periodic discrete updates from t = 0):
    open, it closes once E has held G within the tolerances at every check for dwell_s, recording X_EG0; closed, it
    records the peak loads at the checks. It never reopens.

    Input: `plant_state` (layouts.plant_state_with_target(n): the plant's get_state_output_port()). Outputs:
    `spatial_forces` (abstract list of two ExternallyAppliedSpatialForce, on G's body and on E's body, both at the
    joint's point P; zero while open: feed them with the thrusters' into the plant's applied_spatial_force input),
    `status` (layouts.GRIPPER_STATUS, the discrete state), `grasp_wrench` (6: the joint's [torque; force] on G's
    body, in W, the torque about P) and `ee_wrench` (6: the joint's wrench on E's body as a wrist force-torque
    sensor at E reads it, [force; torque about Eo] in E, the paper's order)."""

    def __init__(self, ffp: FreeFloatingPlant, model: RobotModel, grasp_frame: Frame,
                 settings: gr.GripperSettings):
        super().__init__()
        plant, ee_frame = ffp.plant, ffp.ee()
        self._settings = settings
        self._E, self._G = ee_frame.body().index(), grasp_frame.body().index()
        X_BE, X_BG = ee_frame.GetFixedPoseInBodyFrame(), grasp_frame.GetFixedPoseInBodyFrame()
        if model.n != ffp.n or not np.array_equal(model.p_CE, X_BE.translation()):
            raise ValueError(f"Gripper: the model (n = {model.n}) is not the robot of the plant (n = {ffp.n}, E = "
                             f"{ee_frame.name()}); give plant.robot_model(ffp).")
        state = layouts.plant_state_with_target(ffp.n)
        self._at = state.starts(*PLANT_STATE)
        _check_state_layout(ffp, grasp_frame, state)
        # the kernels' constants (fast.grasp.GRIPPER_DATA), the robot's packed model, the work array, the check's
        # output (scratch)
        self._data = gripper_data(X_BE.rotation().matrix(), X_BE.translation(), X_BG.rotation().matrix(),
                                  X_BG.translation(), settings)
        self._fast = FastModel(model)
        self._work, self._check = np.zeros(gripper_work_size(ffp.n)), np.zeros(CHECK_OUT.size)
        self._args = (MODE_EE_STATE, self._at, *self._fast.kernel_args, self._data, self._work)
        # the plant, its context for the bodies' poses and velocities at closing (_relative_energy) and their
        # default inertias
        self._plant, self._plant_context = plant, plant.CreateDefaultContext()
        self._inertias = [(plant.get_body(BodyIndex(k)),
                           plant.get_body(BodyIndex(k)).CalcSpatialInertiaInBodyFrame(self._plant_context))
                          for k in range(1, plant.num_bodies())]
        self._state = self.DeclareVectorInputPort("plant_state", state.size)
        x0 = np.zeros(GRIPPER_STATUS.size)
        at = GRIPPER_STATUS.slices
        x0[at["tolerance_since"]] = x0[at["close_time"]] = math.nan
        x0[at["pose_at_close"]] = pose_to_port(np.eye(3), np.zeros(3))
        status = self.DeclareDiscreteState(x0)
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / settings.check_rate_hz, 0.0, self._update)
        value = AbstractValue.Make(BasicVector(_CACHE.size))
        self._cache = self.DeclareCacheEntry(
            "grasp joint", ValueProducer(allocate=value.Clone, calc=self._calc),
            {self._state.ticket(), self.xd_ticket()})
        # the two forces the output writes and copies out (their bodies fixed once), and the pair while open (zero)
        self._pair = [ExternallyAppliedSpatialForce(), ExternallyAppliedSpatialForce()]
        self._pair[0].body_index, self._pair[1].body_index = self._G, self._E
        self._open_pair = [ExternallyAppliedSpatialForce(), ExternallyAppliedSpatialForce()]
        for force, body in zip(self._open_pair, (self._G, self._E)):
            force.body_index, force.p_BoBq_B, force.F_Bq_W = body, np.zeros(3), SpatialForce(np.zeros(6))
        self.DeclareAbstractOutputPort("spatial_forces", lambda: AbstractValue.Make(list(self._pair)),
                                       self._calc_forces,
                                       prerequisites_of_calc={self._cache.ticket(), self.xd_ticket()})
        self.DeclareStateOutputPort("status", status)
        for name, part in (("grasp_wrench", _F_G), ("ee_wrench", _F_E)):
            self.DeclareVectorOutputPort(name, 6, partial(self._calc_wrench, part),
                                         prerequisites_of_calc={self._cache.ticket(), self.xd_ticket()})

    @property
    def settings(self) -> gr.GripperSettings:
        return self._settings

    def _calc(self, context: Context, value) -> None:
        gripper_into(MODE_JOINT, *self._args, self._state.Eval(context), context.get_discrete_state_vector().value(),
                     value.get_mutable_value().get_mutable_value())

    def _calc_forces(self, context: Context, output) -> None:
        if not context.get_discrete_state_vector().GetAtIndex(_CLOSED):  # open: zero, without the joint's cache
            output.set_value(self._open_pair)
            return
        y = self._cache.Eval(context).get_value()
        on_G, on_E = self._pair
        on_G.p_BoBq_B, on_G.F_Bq_W = y[_P_G], SpatialForce(y[_F_G])
        on_E.p_BoBq_B, on_E.F_Bq_W = y[_P_E], SpatialForce(-y[_F_G])
        output.set_value(self._pair)

    def _calc_wrench(self, part: slice, context: Context, output) -> None:
        if not context.get_discrete_state_vector().GetAtIndex(_CLOSED):
            output.SetZero()
            return
        output.SetFromVector(self._cache.Eval(context).get_value()[part])

    def _update(self, context: Context, discrete_state) -> None:
        s = np.array(context.get_discrete_state_vector().value())
        at = GRIPPER_STATUS.slices
        if s[at["closed"]][0]:
            F = self._cache.Eval(context).get_value()[_F_G]
            s[at["peak_torque"]] = max(s[at["peak_torque"]][0], np.linalg.norm(F[0:3]))
            s[at["peak_force"]] = max(s[at["peak_force"]][0], np.linalg.norm(F[3:6]))
            discrete_state.set_value(s)
            return
        t = context.get_time()
        x, check = self._state.Eval(context), self._check
        gripper_into(MODE_CHECK, *self._args, x, context.get_discrete_state_vector().value(), check)
        if not check[_CHECK["within"]][0]:
            s[at["tolerance_since"]] = math.nan
        else:
            if math.isnan(s[at["tolerance_since"]][0]):
                s[at["tolerance_since"]] = t
            if t - s[at["tolerance_since"]][0] >= self._settings.dwell_s * (1.0 - 1e-9):
                s[at["closed"]], s[at["close_time"]] = 1.0, t
                s[at["pose_at_close"]] = check[_CHECK["pose"]]
                s[at["twist_at_close"]] = check[_CHECK["twist"]]
                s[at["energy_at_close"]] = self._relative_energy(x)
                joint, closed = np.empty(_CACHE.size), s.view()
                closed.flags.writeable = False  # read-only as the context's state: the kernel's one compilation
                gripper_into(MODE_JOINT, *self._args, x, closed, joint)
                F = joint[_F_G]
                s[at["peak_torque"]], s[at["peak_force"]] = np.linalg.norm(F[0:3]), np.linalg.norm(F[3:6])
        discrete_state.set_value(s)

    def _relative_energy(self, x: np.ndarray) -> float:
        """T_rel of gripper.load_bound at the plant state x: the bodies' kinetic energy minus h^T M_sys^-1 h / 2,
        M_sys their spatial inertia locked together and h their momentum (both about Wo, in W); the bodies' default
        inertias, their poses and velocities from Drake (the gripper's own plant context at x)."""
        plant, ctx = self._plant, self._plant_context
        plant.SetPositionsAndVelocities(ctx, x)
        M_sys, h, T = np.zeros((6, 6)), np.zeros(6), 0.0
        for body, M_Bo_B in self._inertias:
            X, V = plant.EvalBodyPoseInWorld(ctx, body), plant.EvalBodySpatialVelocityInWorld(ctx, body)
            p = X.translation()
            M = M_Bo_B.ReExpress(X.rotation()).Shift(-p).CopyToFullMatrix6()
            w = V.rotational()
            V_Wo = np.concatenate([w, V.translational() - cross(w, p)])  # the velocity of B's point at Wo
            h_B = M @ V_Wo
            M_sys += M
            h += h_B
            T += 0.5 * V_Wo @ h_B
        return float(T - 0.5 * h @ np.linalg.solve(M_sys, h))


def _check_state_layout(ffp: FreeFloatingPlant, grasp_frame: Frame, state: layouts.Layout) -> None:
    """Raise ValueError unless the plant's state is `state` (layouts.plant_state_with_target) with G on the
    target's free body: the robot's base and the target's free-body positions and velocities where it says."""
    plant, base, target = ffp.plant, ffp.base_body(), grasp_frame.body()
    nq = plant.num_positions()
    floating = target.is_floating_base_body()
    where = (base.floating_positions_start(), nq + base.floating_velocities_start_in_v(),
             target.floating_positions_start() if floating else -1,
             nq + target.floating_velocities_start_in_v() if floating else -1, plant.num_multibody_states())
    expected = (*state.starts("base_quaternion", "base_angular_velocity", "target_quaternion",
                              "target_angular_velocity"), state.size)
    if ffp.target is None or target.model_instance() != ffp.target or tuple(where) != tuple(expected):
        raise ValueError(f"Gripper: G ({grasp_frame.name()}) must be on the target's free body of a plant holding "
                         "the robot and then the target (layouts.plant_state_with_target).")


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

