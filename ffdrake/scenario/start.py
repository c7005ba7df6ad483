"""A scenario's start: the numeric models of its plant and controller, the initial state, the target pose X_WT,
the gains, the tumbling target's body and its initial state, and the constants of the observer and the thrusters."""

import functools
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.framework import Context, DiagramBuilder

from ffdrake import dynamics as dy
from ffdrake.controllers import Gains, LinearTarget, Measurements
from ffdrake.detumble import HoldGains
from ffdrake.errors import ModelError, ScenarioError
from ffdrake.gripper import GripperSettings
from ffdrake.models import model_path, target_path
from ffdrake.navigation import Settings as NavigationSettings
from ffdrake.observer import Settings
from ffdrake.target_filter import Settings as TargetFilterSettings
from ffdrake.plant import (FreeFloatingPlant, ModelOptions, PaperState, X_TB_from_world, add_free_floating_plant,
                           cube_side, robot_model)
from ffdrake.scenario.schema import Scenario
from ffdrake.target import TargetBody, start_state, target_body
from ffdrake.thrusters import ThrusterLayout, layout_named


@dataclass(frozen=True)
class Start:
    """What every stage of build_diagram reads about a scenario's start. plant_model, controller_model: the numeric
    models (the controller's may differ: robustness studies); x0: the robot's initial state; X_WT: the target pose
    (with a tumbling target, G's initial pose, the fixed frame T); gains: the laws'; body: the tumbling target's
    TargetBody (None without one)."""

    plant_model: dy.RobotModel
    controller_model: dy.RobotModel
    x0: PaperState
    X_WT: RigidTransform
    gains: Gains
    body: TargetBody | None


def scenario_start(s: Scenario, *, controller_model: dy.RobotModel | None = None) -> Start:
    """The Start of a validated scenario (`controller_model`: the numeric model overriding the controller's,
    e.g. a campaign member's perturbed one, ffdrake.campaign.perturbation.perturbed_robot_model)."""
    plant_model = scenario_robot_model(s)
    if controller_model is None:
        controller_model = scenario_robot_model(s, "controller") if s.controller_model else plant_model
    if controller_model.n != plant_model.n:
        raise ScenarioError(f"scenario: the controller model has {controller_model.n} joints, the plant "
                            f"{plant_model.n}.")
    x0 = initial_state(s, plant_model)
    body = target_body(target_path(s.target.model), s.target.grasp_frame) if s.target.model else None
    return Start(plant_model=plant_model, controller_model=controller_model, x0=x0,
                 X_WT=target_pose(s, plant_model, x0), gains=scenario_gains(s, plant_model.r), body=body)


def initial_state(s: Scenario, model: dy.RobotModel) -> PaperState:
    """The initial state: base at the world origin (so B and W coincide at t = 0), q0, qdot0, and the base twist
    (or the base twist solved from base_momentum through (4)), times momentum_scale."""
    n = model.n
    q0 = np.deg2rad(np.asarray(s.q0_deg, dtype=float))
    qd0 = np.deg2rad(np.asarray(s.qdot0_deg_s, dtype=float)) if s.qdot0_deg_s else np.zeros(n)
    for key, x in (("q0_deg", q0), ("qdot0_deg_s", qd0)):
        if x.shape != (n,):
            raise ScenarioError(f"scenario: '{key}' has {x.size} entries; the model has {n} joints.")
    if s.base_momentum:
        kin = model.kinematics(np.eye(3), np.zeros(3), q0, np.zeros(6 + n))
        H = dy.mass_matrix(kin)
        hb = s.momentum_scale * np.asarray(s.base_momentum, dtype=float)
        nu_b = np.linalg.solve(H[:6, :6], hb - H[:6, 6:] @ qd0)
    else:
        nu_b = s.momentum_scale * np.concatenate([1e-3 * np.asarray(s.base_linear_velocity_mm_s, dtype=float),
                                                  np.deg2rad(np.asarray(s.base_angular_velocity_deg_s))])
    return PaperState(R_WB=np.eye(3), p_WB=np.zeros(3), nu_b=nu_b, q=q0, qdot=qd0)


def target_pose(s: Scenario, model: dy.RobotModel, x0: PaperState) -> RigidTransform:
    """X_WT: the initial EE pose stepped by target_dp_cm (world) and target_dphi_deg (world axes through E)."""
    R_BE, p_BE = model.ee_pose_in_base(x0.q)
    R_WE, p_WE = x0.R_WB @ R_BE, x0.p_WB + x0.R_WB @ p_BE
    R_step = RollPitchYaw(np.deg2rad(s.target_dphi_deg)).ToRotationMatrix().matrix()
    return RigidTransform(RotationMatrix(R_step @ R_WE), p_WE + 1e-2 * np.asarray(s.target_dp_cm))


def initial_target_state(s: Scenario, body, X_WT: RigidTransform) -> np.ndarray:
    """The target's initial Drake state (13, see ffdrake.target): G at X_WT (the paper's target pose), tumbling at
    s.target.rate_deg_s about s.target.axis (body frame), its CoM at s.target.com_velocity_mm_s."""
    t = s.target
    return start_state(body, X_WT.rotation().matrix(), X_WT.translation(), t.rate_deg_s, t.axis,
                       1e-3 * np.asarray(t.com_velocity_mm_s, dtype=float))


def scenario_plant(s: Scenario, which: str = "plant") -> FreeFloatingPlant:
    """The plant (alone, finalized) a scenario's numeric model is read from: its plant's (`s.model`) or its
    controller's and estimator's (which="controller": `s.controller_model`, else the plant's), with the scenario's
    ee_frame and model_options. Built once per process for each model; shared: change a context of it, not it."""
    return _plant(*_model_key(s, which))


def scenario_robot_model(s: Scenario, which: str = "plant", *, context: Context | None = None) -> dy.RobotModel:
    """The numeric model of a scenario's plant or of its controller and estimator (`scenario_plant(s, which)`), with
    the scenario's `redundant_joints` (footnote 3) and the inertias of `context`, a context of that plant (default:
    the model's own; then built once per process for each model and choice of redundant joints, shared, not
    modified)."""
    redundant = tuple(j - 1 for j in s.redundant_joints) or None
    if context is not None:
        return robot_model(scenario_plant(s, which), context, redundant=redundant)
    return _robot_model(*_model_key(s, which), redundant)


def model_options(s: Scenario) -> ModelOptions:
    """How the scenario's model is added (its packages, the world weld, the EE offset, the welded joints):
    plant.ModelOptions."""
    return ModelOptions(packages=tuple(sorted(s.packages.items())), drop_world_weld=s.drop_world_weld,
                        ee_offset=tuple(s.ee_offset) or None, weld_joints=tuple(s.weld_joints))


def _model_key(s: Scenario, which: str) -> tuple[str, str, ModelOptions]:
    if which not in ("plant", "controller"):
        raise ValueError(f"which = {which!r}: give 'plant' or 'controller'.")
    name = s.model if which == "plant" else (s.controller_model or s.model)
    return str(model_path(name).resolve()), s.ee_frame, model_options(s)


@functools.lru_cache(maxsize=32)
def _plant(model_file: str, ee_frame: str, options: ModelOptions) -> FreeFloatingPlant:
    return add_free_floating_plant(DiagramBuilder(), model_file, ee_frame=ee_frame, options=options)


@functools.lru_cache(maxsize=32)
def _robot_model(model_file: str, ee_frame: str, options: ModelOptions,
                 redundant: tuple[int, ...] | None) -> dy.RobotModel:
    return robot_model(_plant(model_file, ee_frame, options), redundant=redundant)


def linear_target(model: dy.RobotModel, x0: PaperState, X_WT: RigidTransform, gains: Gains) -> LinearTarget:
    """The linear closed loop that feedback linearization imposes, fixed at the initial state."""
    R_TB, p_TB = X_TB_from_world(X_WT, x0.R_WB, x0.p_WB)
    kin = model.kinematics(R_TB, p_TB, x0.q, x0.v)
    meas = Measurements(q=x0.q, qdot=x0.qdot, R_TE=kin.R_RE, p_TE=kin.p_RE, nu_e=dy.ee_jacobian(kin) @ x0.v)
    return LinearTarget.at(model, meas, gains)


def scenario_gains(s: Scenario, r: int) -> Gains:
    g = s.gains
    return Gains.diagonal(g.K_t, g.K_r, g.D_t, g.D_r, g.D_n, r)


def observer_settings(s: Scenario, model: dy.RobotModel):
    """The filter's constants (ffdrake.observer.Settings) of a scenario with observer.enabled: its noise the
    sensors' (or observer.position_std / angle_std), its history the camera latency plus two ticks (a frame is
    processed at the tick it arrives, `latency` ticks after the one it was taken at)."""
    o, c, js, f = s.observer, s.camera, s.joint_sensors, s.control_rate_hz
    latency = int(round(c.delay_s * f))
    return Settings(n=model.n, r=model.r, dt=1.0 / f, history=latency + 2,
                    position_std=o.position_std or c.position, angle_std=o.angle_std or c.angle,
                    twist_std=(c.linear_velocity, c.angular_velocity), q_std=js.q, qdot_std=js.qdot,
                    pose_rw=tuple(o.pose_random_walk), momentum_rw=tuple(o.momentum_random_walk),
                    momentum_std=tuple(o.initial_momentum_std))


def scenario_layout(s: Scenario) -> ThrusterLayout:
    """The thruster layout of s.thrusters, on the base cube of side thrusters.size_m (0: the model's, read once per
    model file)."""
    th = s.thrusters
    side = th.size_m or _base_side(str(model_path(s.model).resolve()), s.ee_frame, model_options(s))
    if th.lever_m > side / 2:
        raise ScenarioError(f"scenario: 'thrusters.lever_m' is {th.lever_m} m; the thrusters sit on a face of the "
                            f"{side:g} m base: at most {side / 2:g} m.")
    return layout_named(th.layout, size_m=side, f_max=th.f_max_N, lever_m=th.lever_m or None)


@functools.lru_cache(maxsize=32)
def _base_side(model_file: str, ee_frame: str, options: ModelOptions) -> float:
    try:
        return cube_side(_plant(model_file, ee_frame, options))  # the plant the scenario's model is read from
    except ModelError as exc:
        raise ScenarioError(f"scenario: 'thrusters.size_m' is 0 (read from the model), but {exc}") from None


def navigation_settings(s: Scenario, start: Start) -> NavigationSettings:
    """The navigation's constants (ffdrake.navigation.Settings) of a scenario with navigation.enabled: the sensors'
    noise as the scenario gives it, a history of the star tracker's latency plus two ticks, the initial linear
    momentum's error."""
    nv, f, model = s.navigation, s.control_rate_hz, start.controller_model
    latency = int(round(nv.star_tracker.delay_s * f))
    return NavigationSettings(n=model.n, r=model.r, dt=1.0 / f, history=latency + 2, mass=model.total_mass,
                              star_std=nv.star_tracker.angle, gyro_std=nv.gyro.angular_velocity,
                              momentum_error0=tuple(nv.initial_linear_momentum_error or (0.0, 0.0, 0.0)))


def target_filter_settings(s: Scenario) -> TargetFilterSettings:
    """The target filter's constants (ffdrake.target_filter.Settings): the measured pose's noise the camera's (or
    target_filter.position_std / angle_std), a prior of a target at rest with the given spreads, a history of the
    camera's latency plus two ticks."""
    tf, c, f = s.target_filter, s.camera, s.control_rate_hz
    return TargetFilterSettings(dt=1.0 / f, history=int(round(c.delay_s * f)) + 2,
                                position_std=tf.position_std or c.position, angle_std=tf.angle_std or c.angle,
                                w_prior_std=tf.angular_velocity_std, v_prior_std=tf.linear_velocity_std,
                                angular_acceleration_noise=tf.angular_acceleration_walk,
                                com_acceleration_noise=tf.linear_acceleration_walk)


def gripper_settings(s: Scenario) -> GripperSettings:
    """The gripper's settings (ffdrake.gripper.GripperSettings) in SI units from s.gripper."""
    g = s.gripper
    return GripperSettings(position_m=1e-3 * g.position_mm, angle_rad=np.radians(g.angle_deg),
                           linear_velocity_m_s=1e-3 * g.linear_velocity_mm_s,
                           angular_velocity_rad_s=np.radians(g.angular_velocity_deg_s), dwell_s=g.dwell_s,
                           k_t=g.k_t, k_r=g.k_r, d_t=g.d_t, d_r=g.d_r, check_rate_hz=g.check_rate_hz)


def detumble_gains(s: Scenario) -> HoldGains:
    return HoldGains(k_p=s.detumble.K_p, k_d=s.detumble.K_d)


def detumble_torque_limits(s: Scenario, model_limits: np.ndarray) -> np.ndarray:
    """The post-capture law's joint torque limits [N m] (n): detumble.tau_max_Nm (one for all, or one per joint), else
    `model_limits` (the model's effort limits). Raises ScenarioError for a count that fits neither."""
    given, n = s.detumble.tau_max_Nm, len(model_limits)
    if not given:
        return np.asarray(model_limits, dtype=float)
    if len(given) not in (1, n):
        raise ScenarioError(f"scenario: 'detumble.tau_max_Nm' has {len(given)} entries; give one, or {n} (one per "
                            "joint), or none (the model's).")
    return np.broadcast_to(np.asarray(given, dtype=float), (n,)).copy()
