"""The tumbling target, a second free body the end effector synchronizes with: its rigid-body model, read from its
SDF, and its torque-free motion.

Frames: W inertial; B the target's body (link) frame; G the grasp frame, fixed on B (`TargetBody.X_BG`).
Conventions: the target's twists and accelerations here are *body* quantities in the paper's order, linear first:
V_G = [v_G; w_G], G's velocity (of its origin) and angular velocity relative to W, expressed in G; A_G = d/dt V_G,
the time derivative of those components. Drake's free-body state is [quat_WB (w, x, y, z); p_WBo; w_WB_W; v_WBo_W]
(angular first, in W). No force acts on the target: its CoM moves uniformly and its rotation obeys Euler's
equations I w_B' + w_B x I w_B = 0 (I about the CoM, in B).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
from pydrake.math import RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from scipy.integrate import solve_ivp

from ffdrake import layouts
from ffdrake.conventions import cross, rotation_from_quaternion, skew
from ffdrake.dynamics import adjoint
from ffdrake.errors import ModelError
from ffdrake.models import GRASP_FRAME, add_models_from_file


@dataclass(frozen=True)
class TargetBody:
    """The target as one rigid body. Args:
        name: its model (instance) name; body: its link's name; grasp_frame: the name of G.
        mass [kg]; com_B: the CoM in B [m]; I_B: the rotational inertia about the CoM, in B [kg m^2].
        R_BG, p_BG: the pose of G in B.
    """

    name: str
    body: str
    grasp_frame: str
    mass: float
    com_B: np.ndarray
    I_B: np.ndarray
    R_BG: np.ndarray
    p_BG: np.ndarray

    @cached_property
    def twist_map(self) -> np.ndarray:
        """Ad_{X_GB} (6): V_G = Ad_{X_GB} V_B for body twists [v; w] of B (in B) and of G (in G)."""
        R_GB = self.R_BG.T
        return adjoint(R_GB, -R_GB @ self.p_BG)

    @cached_property
    def I_B_inv(self) -> np.ndarray:
        return np.linalg.inv(self.I_B)

    @cached_property
    def kernel_data(self) -> tuple[np.ndarray, np.ndarray]:
        """(tb, grasp) for the compiled tracking kernels (ffdrake.fast.tracking): the body packed in the order of
        layouts.TARGET_BODY, and the grasp array the systems of this body share (layouts.GRASP_CACHE: G's motion at
        the last target state)."""
        parts = {"com_B": self.com_B, "I_B": self.I_B, "I_B_inv": self.I_B_inv, "R_BG": self.R_BG,
                 "p_BG": self.p_BG, "Ad_GB": self.twist_map}
        tb = np.concatenate([np.ravel(np.asarray(parts[name], dtype=float)) for name, _ in layouts.TARGET_BODY.fields])
        assert tb.size == layouts.TARGET_BODY.size
        return tb, np.zeros(layouts.GRASP_CACHE.size)


def target_body(path: str | Path | None, grasp_frame: str = GRASP_FRAME, *, text: str | None = None) -> TargetBody:
    """The TargetBody of an SDF (the file `path`, or its `text`) with one model of one link and a frame
    `grasp_frame` on it (parsed by Drake). Raises ModelError otherwise."""
    plant = MultibodyPlant(0.0)
    path = "<target text>" if text is not None else path
    try:
        parser = Parser(plant)
        if text is None:
            (instance,) = add_models_from_file(parser, Path(path))
        else:
            (instance,) = parser.AddModelsFromString(text, "sdf")
    except Exception as exc:  # Drake raises RuntimeError / ValueError with a long message
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelError(f"could not parse the target model {path}: {first}. It must hold one model.") from None
    bodies = plant.GetBodyIndices(instance)
    if len(bodies) != 1:
        raise ModelError(f"target model {path} has {len(bodies)} links; a target is one rigid body (one link).")
    if not plant.HasFrameNamed(grasp_frame, instance):
        raise ModelError(f"target model {path} has no frame named '{grasp_frame}'; add <frame name=\"{grasp_frame}\""
                         " attached_to=\"LINK\"> for the grasp point.")
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    body = plant.get_body(bodies[0])
    M = body.CalcSpatialInertiaInBodyFrame(ctx)
    com = np.asarray(M.get_com())
    X_BG = plant.GetFrameByName(grasp_frame, instance).GetFixedPoseInBodyFrame()
    return TargetBody(name=plant.GetModelInstanceName(instance), body=body.name(), grasp_frame=grasp_frame,
                      mass=float(M.get_mass()), com_B=com,
                      I_B=M.Shift(com).CalcRotationalInertia().CopyToFullMatrix3(),
                      R_BG=X_BG.rotation().matrix(), p_BG=X_BG.translation())


def euler_acceleration(I_B: np.ndarray, w_B: np.ndarray, I_B_inv: np.ndarray | None = None) -> np.ndarray:
    """Torque-free Euler's equations: w_B' = -I_B^{-1} (w_B x I_B w_B) (body frame B, I about the CoM)."""
    g = cross(w_B, I_B @ w_B)
    return -(I_B_inv @ g) if I_B_inv is not None else -np.linalg.solve(I_B, g)


def body_twist_and_acceleration(body: TargetBody, R_WB: np.ndarray, w_WB_W: np.ndarray,
                                v_WBo_W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(V_B, A_B): B's body twist [v_B; w_B] in B and its time derivative, for a free body (no force, no torque).

    With c = com_B: v_B = R_WB^T v_WBo_W, w_B = R_WB^T w_WB_W; the CoM velocity v_cm = v_WBo + w x R c is constant
    in W, so d/dt v_B = d/dt (R^T v_cm - w_B x c) = -w_B x (v_B + w_B x c) - w_B' x c, and w_B' is Euler's."""
    w_B = R_WB.T @ w_WB_W
    v_B = R_WB.T @ v_WBo_W
    wd = euler_acceleration(body.I_B, w_B, body.I_B_inv)
    c = body.com_B
    vd = -cross(w_B, v_B + cross(w_B, c)) - cross(wd, c)
    return np.concatenate([v_B, w_B]), np.concatenate([vd, wd])


def grasp_motion(body: TargetBody, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(R_WG, p_WG, V_G, A_G) of G at the target's Drake state x = [quat_WB; p_WBo; w_WB_W; v_WBo_W] (13): its pose
    in W, its body twist [v_G; w_G] in G and that twist's time derivative (G is fixed on B, so both map by the
    constant Ad_{X_GB})."""
    f = layouts.TARGET_STATE.unpack(np.asarray(x, dtype=float))
    return grasp_motion_at(body, rotation_from_quaternion(f["target_quaternion"]), f["target_position"],
                           f["target_angular_velocity"], f["target_linear_velocity"])


def grasp_motion_at(body: TargetBody, R_WB: np.ndarray, p_WBo: np.ndarray, w_WB_W: np.ndarray,
                    v_WBo_W: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """`grasp_motion` from the body's pose and Drake's spatial velocity (angular, linear; in W)."""
    V_B, A_B = body_twist_and_acceleration(body, R_WB, w_WB_W, v_WBo_W)
    Ad = body.twist_map
    return R_WB @ body.R_BG, p_WBo + R_WB @ body.p_BG, Ad @ V_B, Ad @ A_B


def momentum_W(body: TargetBody, R_WB: np.ndarray, w_B: np.ndarray, p_cm: np.ndarray, v_cm: np.ndarray) -> np.ndarray:
    """The target's momentum [m v_cm; R_WB I_B w_B + p_cm x m v_cm] about Wo in W from its attitude R_WB, its angular
    velocity w_B in B and its CoM's position and velocity in W (body's mass and inertia). Written out: the target
    filter calls it every control tick."""
    lin = body.mass * v_cm
    a = R_WB @ (body.I_B @ w_B)
    return np.array([lin[0], lin[1], lin[2], a[0] + p_cm[1] * lin[2] - p_cm[2] * lin[1],
                     a[1] + p_cm[2] * lin[0] - p_cm[0] * lin[2], a[2] + p_cm[0] * lin[1] - p_cm[1] * lin[0]])


def grasp_momentum_W(body: TargetBody, R_WG: np.ndarray, p_WG: np.ndarray, V_G: np.ndarray) -> np.ndarray:
    """The target's momentum about Wo in W (momentum_W) from G's pose in W and G's body twist V_G = [v_G; w_G] (in G),
    as the laws read them (the target-state input or the target's filter)."""
    R_WB = R_WG @ body.R_BG.T
    c = p_WG + R_WB @ (body.com_B - body.p_BG)
    w = R_WG @ V_G[3:]
    return momentum_W(body, R_WB, body.R_BG @ V_G[3:], c, R_WG @ V_G[:3] + cross(w, c - p_WG))


def initial_body_pose(body: TargetBody, R_WG: np.ndarray, p_WG: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R_WB, p_WBo) that puts G at the pose (R_WG, p_WG): X_WB = X_WG X_BG^{-1}."""
    R_WB = R_WG @ body.R_BG.T
    return R_WB, p_WG - R_WB @ body.p_BG


def tumble_velocity(body: TargetBody, R_WB: np.ndarray, rate_deg_s: float, axis_B,
                    v_cm_W=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """(w_WB_W, v_WBo_W), Drake's spatial velocity of B in W (angular first), for a tumble of `rate_deg_s` about
    `axis_B` (in B; normalised; a non-principal axis nutates) with the CoM moving at v_cm_W [m/s]."""
    a = np.asarray(axis_B, dtype=float)
    if a.shape != (3,) or not np.linalg.norm(a) > 0:
        raise ValueError(f"tumble axis {a.tolist()} must be a nonzero 3-vector (in the target's body frame).")
    w_W = R_WB @ (np.deg2rad(rate_deg_s) * a / np.linalg.norm(a))
    return w_W, np.asarray(v_cm_W, dtype=float) - np.cross(w_W, R_WB @ body.com_B)


def start_state(body: TargetBody, R_WG: np.ndarray, p_WG: np.ndarray, rate_deg_s: float, axis_B,
                v_cm_W=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The target's Drake state (13) with G at (R_WG, p_WG), tumbling at `rate_deg_s` about `axis_B` (in B), its CoM
    moving at v_cm_W [m/s] (initial_body_pose, tumble_velocity)."""
    R_WB, p_WB = initial_body_pose(body, R_WG, p_WG)
    w_W, v_W = tumble_velocity(body, R_WB, rate_deg_s, axis_B, v_cm_W)
    return np.concatenate([RotationMatrix(R_WB).ToQuaternion().wxyz(), p_WB, w_W, v_W])


def propagate(body: TargetBody, x0: np.ndarray, t: np.ndarray, *, rtol: float = 1e-11,
              atol: float = 1e-13) -> np.ndarray:
    """The target's Drake state (13) at the times t (increasing, from 0), from x0 at t = 0: R_WB' = R_WB [w_B]^,
    Euler's equations for w_B, the CoM uniform (scipy's DOP853). Rows: [quat_WB; p_WBo; w_WB_W; v_WBo_W]."""
    f = layouts.TARGET_STATE.unpack(np.asarray(x0, dtype=float))
    R0 = rotation_from_quaternion(f["target_quaternion"])
    c = body.com_B
    w0 = R0.T @ f["target_angular_velocity"]
    p_cm0 = f["target_position"] + R0 @ c
    v_cm = f["target_linear_velocity"] + np.cross(f["target_angular_velocity"], R0 @ c)

    def rates(_, y):
        R = y[0:9].reshape(3, 3)
        w = y[9:12]
        return np.concatenate([(R @ skew(w)).ravel(), euler_acceleration(body.I_B, w)])

    sol = solve_ivp(rates, (0.0, float(t[-1])), np.concatenate([R0.ravel(), w0]), method="DOP853", t_eval=t,
                    rtol=rtol, atol=atol)
    out = np.empty((len(t), layouts.TARGET_STATE.size))
    rows = layouts.TARGET_STATE.unpack(out.T)
    for k, (tk, y) in enumerate(zip(sol.t, sol.y.T)):
        U, _, Vt = np.linalg.svd(y[0:9].reshape(3, 3))
        R = U @ Vt
        w_W = R @ y[9:12]
        rows["target_quaternion"][:, k] = RotationMatrix(R).ToQuaternion().wxyz()
        rows["target_position"][:, k] = p_cm0 + v_cm * tk - R @ c
        rows["target_angular_velocity"][:, k] = w_W
        rows["target_linear_velocity"][:, k] = v_cm - np.cross(w_W, R @ c)
    return out
