"""Sensors: joint encoders and the end-effector camera, from the plant state."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from ffdrake.dynamics import RobotModel
from ffdrake.plant import X_TB_from_world, paper_state_from_vector

POSE_SIZE = 12  # [p_TE (3); R_TE column-major (9)]


def pose_to_port(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """A pose as the 12-vector of the `ee_pose` ports: [p (3); R column-major (9)]."""
    return np.concatenate([p, R.reshape(-1, order="F")])


def pose_from_port(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of `pose_to_port`: (R, p)."""
    return np.asarray(x[3:12]).reshape(3, 3, order="F"), np.asarray(x[0:3])


class JointSensors(LeafSystem):
    """Joint encoders. Input `plant_state` (Drake's state vector); outputs `q` [rad] and `qdot` [rad/s]."""

    def __init__(self, n: int):
        super().__init__()
        self._n = n
        self.DeclareVectorInputPort("plant_state", 2 * n + 13)
        self.DeclareVectorOutputPort("q", n, self.CalcQ)
        self.DeclareVectorOutputPort("qdot", n, self.CalcQdot)

    def CalcQ(self, context, output):
        output.SetFromVector(self.get_input_port().Eval(context)[7:7 + self._n])

    def CalcQdot(self, context, output):
        output.SetFromVector(self.get_input_port().Eval(context)[13 + self._n:])


class EndEffectorCamera(LeafSystem):
    """A tip camera looking at the target: the EE pose relative to the target frame T and its body twist.

    Input `plant_state`; outputs `ee_pose` ([p_TE (3) [m]; R_TE column-major (9)]) and `ee_twist`
    (nu_e = [v_e; w_e] in E [m/s, rad/s]). With non-zero noise, white Gaussian noise (standard deviations
    `noise_position` [m], `noise_angle` [rad], `noise_linear_velocity` [m/s], `noise_angular_velocity` [rad/s])
    is drawn once per `noise_period` [s] from a generator seeded by (seed, sample index): the output is a pure
    function of the context, reproducible and independent of how often it is evaluated.
    """

    def __init__(self, model: RobotModel, X_WT, *, noise_position: float = 0.0, noise_angle: float = 0.0,
                 noise_linear_velocity: float = 0.0, noise_angular_velocity: float = 0.0,
                 noise_period: float = 1e-3, seed: int = 0):
        super().__init__()
        self._model = model
        self._X_WT = X_WT
        self._std = np.array([noise_position, noise_angle, noise_linear_velocity, noise_angular_velocity])
        if (self._std < 0).any() or noise_period <= 0:
            raise ValueError("EndEffectorCamera: noise levels must be >= 0 and noise_period > 0.")
        self._period = noise_period
        self._seed = int(seed)
        n = model.n
        self._n = n
        self.DeclareVectorInputPort("plant_state", 2 * n + 13)
        prereq = {self.all_input_ports_ticket()}
        self.DeclareVectorOutputPort("ee_pose", POSE_SIZE, self.CalcPose, prerequisites_of_calc=prereq)
        self.DeclareVectorOutputPort("ee_twist", 6, self.CalcTwist, prerequisites_of_calc=prereq)

    def _true(self, context) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = paper_state_from_vector(self.get_input_port().Eval(context), self._n)
        R_TB, p_TB = X_TB_from_world(self._X_WT, s.R_WB, s.p_WB)
        kin = self._model.kinematics(R_TB, p_TB, s.q, s.v)
        R_TE = kin.R_RE
        nu_e = np.concatenate([R_TE.T @ kin.v_E, R_TE.T @ kin.w_E])
        return R_TE, kin.p_RE, nu_e

    def _noise(self, context) -> np.ndarray | None:
        if not self._std.any():
            return None
        k = int(np.floor(context.get_time() / self._period + 1e-9))
        return np.random.default_rng([self._seed, k]).standard_normal(12) * np.repeat(self._std, 3)

    def CalcPose(self, context, output):
        R, p, _ = self._true(context)
        e = self._noise(context)
        if e is not None:
            p = p + e[0:3]
            R = R @ _exp_so3(e[3:6])
        output.SetFromVector(pose_to_port(R, p))

    def CalcTwist(self, context, output):
        _, _, nu = self._true(context)
        e = self._noise(context)
        output.SetFromVector(nu if e is None else nu + e[6:12])


def _exp_so3(w: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return np.eye(3)
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K
