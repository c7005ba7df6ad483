"""Base thrusters as Drake systems: the momentum manager (the thrust commands), Drake's Propeller (the forces on the
base), the thrust compensation of the arm's law, the thruster wrench about To (for the momentum balance) and the
impulse integrators. `add_thrusters` wires them into a scenario's builder.

Conventions: F_b = [force; torque about Bo] in B (the paper's f_b, linear first); h about To in T; Drake's
plant state x as layouts.plant_state ([quat_WB (w, x, y, z); p_WB; q; w_WB_W; v_WBo_W; qdot]).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import Propeller, PropellerInfo
from pydrake.systems.framework import DiagramBuilder, LeafSystem, OutputPort
from pydrake.systems.primitives import Integrator

from ffdrake import controllers as ctl
from ffdrake.conventions import rotation_from_quaternion
from ffdrake.dynamics import RobotModel
from ffdrake.fast import OK, FastModel
from ffdrake.fast import joined as fj
from ffdrake.momentum_management import MomentumGains, dumping_thrusts, wrench_to_target
from ffdrake.plant import FreeFloatingPlant, X_TB_from_world
from ffdrake import layouts
from ffdrake.systems.common import pose_from_port
from ffdrake.thrusters import ThrusterLayout


class MomentumManager(LeafSystem):
    """The momentum-management law (ffdrake.momentum_management.dumping_thrusts), sampled at `rate_hz`: from the
    first sample at or after `start_s` the thrusts drive h to `h_cmd`; before it they are zero.

    Inputs: `q` (n) [rad], `ee_pose` (12, the EE pose in T), `h` (6, the estimated momentum about To in T) and, with
    `h_cmd_port`, `h_cmd` (6, the commanded momentum about To in T, read at each sample instead of the constant
    `h_cmd`). State: the thrusts (m) held between samples. Outputs: `thrust` (m) [N], each in [0, f_max], and
    `wrench` (6), the base wrench B f they give ([force; torque about Bo] in B [N; N m]): what the thrusters really
    give after saturation.
    The base pose X_TB comes from q and the EE pose (controllers.base_pose_in_target), never from the base state."""

    def __init__(self, model: RobotModel, layout: ThrusterLayout, momentum_gains: MomentumGains, *,
                 h_cmd=(0.0,) * 6, start_s: float = 0.0, rate_hz: float = 10.0, h_cmd_port: bool = False):
        super().__init__()
        self._model, self._layout, self._gains = model, layout, momentum_gains
        self._h_cmd = np.asarray(h_cmd, dtype=float)
        self._start_s = float(start_s)
        self._B = layout.wrench_matrix()
        self._q, self._pose, self._h = (self.DeclareVectorInputPort(name, size)
                                        for name, _, size in layouts.momentum_manager_inputs(model.n))
        self._h_cmd_in = self.DeclareVectorInputPort("h_cmd", 6) if h_cmd_port else None
        state = self.DeclareDiscreteState(layout.m)
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / rate_hz, 0.0, self._update)
        self.DeclareStateOutputPort("thrust", state)
        self.DeclareVectorOutputPort("wrench", 6, self._calc_wrench, prerequisites_of_calc={self.xd_ticket()})

    @property
    def layout(self) -> ThrusterLayout:
        return self._layout

    def _update(self, context, discrete_state):
        if context.get_time() < self._start_s - 1e-9:
            discrete_state.set_value(np.zeros(self._layout.m))
            return
        R_TE, p_TE = pose_from_port(self._pose.Eval(context))
        R_TB, p_TB = ctl.base_pose_in_target(self._model, self._q.Eval(context), R_TE, p_TE)
        h_cmd = self._h_cmd if self._h_cmd_in is None else self._h_cmd_in.Eval(context)
        f, _ = dumping_thrusts(self._layout, R_TB, p_TB, self._h.Eval(context), h_cmd, self._gains)
        discrete_state.set_value(f)

    def _calc_wrench(self, context, output):
        output.SetFromVector(self._B @ context.get_discrete_state_vector().value())


class ThrustCompensation(LeafSystem):
    """The arm's extra torque for a known base wrench, tau_c = Gamma(q) F_b (controllers.thrust_compensation_matrix,
    derived from (28) in controllers.thrust_compensation): added to the decoupling law's torque it keeps the end
    effector and the null-space motion free of the thrust.

    Inputs: `q` (n) [rad], `wrench` (6, the achieved F_b in B at Bo). Output: `tau` (n) [N m], exactly zero when
    F_b is. `model`: the controller's model; `fast`: Gamma F_b compiled (fast.joined: one solve with T_N, T_N^-1
    never formed; else controllers.thrust_compensation_torque, dynamics.evaluate)."""

    def __init__(self, model: RobotModel, *, fast: bool = True):
        super().__init__()
        self._model = model
        self._fast = FastModel(model) if fast else None
        n = model.n
        self._z1 = np.zeros(0)
        self._q, self._F = (self.DeclareVectorInputPort(name, size)
                            for name, _, size in layouts.thrust_compensation_inputs(n))
        self.DeclareVectorOutputPort("tau", n, self._calc, prerequisites_of_calc={self.all_input_ports_ticket()})

    def _calc(self, context, output):
        F = self._F.Eval(context)
        if not F.any():
            output.SetZero()
            return
        q, z1 = self._q.Eval(context), self._z1
        if self._fast is None:
            output.SetFromVector(ctl.thrust_compensation_torque(self._model, q, F))
            return
        st = fj.evaluate(fj.MODE_COMPENSATION, *self._fast.kernel_args, q, z1, z1, z1, F, z1, z1, z1,
                         output.get_mutable_value())
        if st != OK:
            raise self._fast.error(st, 0.0, q)


class WrenchInTarget(LeafSystem):
    """The thrusters' wrench moved to To in T, G(X_TB) F_b = dh/dt (momentum_management.wrench_to_target), from the
    plant's true base pose. Inputs: `plant_state`, `wrench` (6, F_b in B at Bo). Output: `wrench_T` (6) [N; N m]
    (integrated, it is the momentum the thrusters put in: the check that the arm's torques are internal)."""

    def __init__(self, n: int, X_WT: RigidTransform):
        super().__init__()
        self._n, self._X_WT = n, X_WT
        self._prm = fj.wrench_parameters(X_WT.rotation().matrix(), X_WT.translation(), _QUATERNION.start,
                                         _POSITION.start)
        self._x, self._F = (self.DeclareVectorInputPort(name, size)
                            for name, _, size in layouts.wrench_in_target_inputs(n))
        self.DeclareVectorOutputPort("wrench_T", 6, self._calc, prerequisites_of_calc={self.all_input_ports_ticket()})

    def _calc(self, context, output):
        F = self._F.Eval(context)
        if not F.any():  # no thrust (before the manager's start): the plant state is not read
            output.SetZero()
            return
        fj.wrench_in_target(self._x.Eval(context), F, self._prm, output.get_mutable_value())


# Where the base pose is in Drake's plant state x (whatever n).
_QUATERNION, _POSITION = layouts.BASE_POSE.slices["base_quaternion"], layouts.BASE_POSE.slices["base_position"]


def wrench_in_target(x: np.ndarray, X_WT: RigidTransform, F_b: np.ndarray) -> np.ndarray:
    """G(X_TB) F_b at Drake's plant state x (the reference of WrenchInTarget's compiled path)."""
    R_TB, p_TB = X_TB_from_world(X_WT, rotation_from_quaternion(x[_QUATERNION]), x[_POSITION])
    return wrench_to_target(R_TB, p_TB) @ F_b


def propeller_infos(ffp: FreeFloatingPlant, layout: ThrusterLayout) -> list[PropellerInfo]:
    """One PropellerInfo per thruster on the robot's floating base: frame P at p_i with +z_P = d_i (Propeller
    pushes the body along +z_P with thrust = command, thrust_ratio 1), moment_ratio 0 (no reaction torque)."""
    base = ffp.base_body()
    return [PropellerInfo(base.index(), RigidTransform(RotationMatrix.MakeFromOneVector(d, 2), p), 1.0, 0.0)
            for p, d in zip(np.asarray(layout.positions), np.asarray(layout.directions))]


@dataclass
class ThrusterPorts:
    """What `add_thrusters` made: the manager, and the ports `thrust` (m), `wrench` (6, F_b in B), `impulse` (m,
    integral of each thrust [N s]), `thrust_momentum` (6, integral of the wrench about To in T [N s; N m s]) and
    `spatial_forces` (Propeller's forces on the base, for the plant's applied_spatial_force input)."""

    manager: MomentumManager
    spatial_forces: OutputPort
    thrust: OutputPort
    wrench: OutputPort
    impulse: OutputPort
    thrust_momentum: OutputPort


def add_thrusters(builder: DiagramBuilder, ffp: FreeFloatingPlant, model: RobotModel, layout: ThrusterLayout,
                  gains: MomentumGains, X_WT: RigidTransform, *, h_cmd=(0.0,) * 6, start_s: float = 0.0,
                  rate_hz: float = 10.0, h_cmd_port: bool = False) -> ThrusterPorts:
    """Add the momentum manager (`model`: the controller's), Drake's Propeller on the robot's base, and the
    integrators of the thrusts and of the wrench about To (from the robot's own state). The caller connects the
    manager's inputs `q`, `ee_pose`, `h` (the measurements and the estimate in T; `h_cmd` with h_cmd_port) and the
    Propeller's `spatial_forces` to the plant's applied_spatial_force input (with other forces, through an
    ExternallyAppliedSpatialForceMultiplexer)."""
    plant = ffp.plant
    manager = builder.AddNamedSystem("momentum_manager", MomentumManager(model, layout, gains, h_cmd=h_cmd,
                                                                         start_s=start_s, rate_hz=rate_hz,
                                                                         h_cmd_port=h_cmd_port))
    propeller = builder.AddNamedSystem("thrusters", Propeller(propeller_infos(ffp, layout)))
    builder.Connect(manager.GetOutputPort("thrust"), propeller.get_command_input_port())
    builder.Connect(plant.get_body_poses_output_port(), propeller.get_body_poses_input_port())
    impulse = builder.AddNamedSystem("thruster_impulse", Integrator(layout.m))
    builder.Connect(manager.GetOutputPort("thrust"), impulse.get_input_port())
    to_target = builder.AddNamedSystem("thruster_wrench_T", WrenchInTarget(model.n, X_WT))
    builder.Connect(ffp.robot_state_port(), to_target.GetInputPort("plant_state"))
    builder.Connect(manager.GetOutputPort("wrench"), to_target.GetInputPort("wrench"))
    momentum = builder.AddNamedSystem("thruster_momentum", Integrator(6))
    builder.Connect(to_target.GetOutputPort("wrench_T"), momentum.get_input_port())
    return ThrusterPorts(manager=manager, spatial_forces=propeller.get_spatial_forces_output_port(),
                         thrust=manager.GetOutputPort("thrust"),
                         wrench=manager.GetOutputPort("wrench"), impulse=impulse.get_output_port(),
                         thrust_momentum=momentum.get_output_port())
