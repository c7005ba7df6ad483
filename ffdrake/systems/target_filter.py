"""The target filter (ffdrake.target_filter) as a Drake system: the tumbling target's motion estimated from late
measured poses of its grasp frame G, with the outputs of the target-state input (ffdrake.systems.target.
TargetStateSensor) so that the tracking laws can read either."""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from ffdrake import layouts
from ffdrake import target_filter as tf
from ffdrake.fast import tracking as kernels
from ffdrake.systems.common import pose_from_port
from ffdrake.systems.target import CompiledTracking, target_momentum_W
from ffdrake.target import TargetBody

_F = layouts.CAMERA_FRAME
_INDEX, _TICK, _POSE = _F.start("index"), _F.start("tick"), _F.slice("ee_pose")
_FRAME_USED = tf.HEADER.start("frame")
_READY = tf.HEADER.start("ready")
_OUT = layouts.TARGET_FILTER_OUTPUTS


class TargetFilter(LeafSystem):
    """The target's error-state EKF (ffdrake.target_filter) at the control rate (period settings.dt), fed by
    CameraFrames whose `ee_pose` carries a measured pose of G in W, X_WG_meas, at the frame's tick (its twist is
    not read). A frame taken at tick k and arriving later corrects the estimate at k, which is re-propagated to now.

    Input `frame` (layouts.CAMERA_FRAME, index -1 before the first). Outputs (layouts.TARGET_FILTER_OUTPUTS), held
    between ticks (discrete state): `grasp_pose` (12, layouts.POSE: p_WG; R_WG column-major), `grasp_twist` (6, V_G =
    [v_G; w_G] in G), `grasp_acceleration` (6, A_G = d/dt V_G) as TargetStateSensor's (by the same compiled kernel,
    fast.tracking's grasp motion, at the estimated target state); `target_momentum` (6, [linear; angular about Wo]
    in W, the nominal mass and inertia); `ready` (1: 0 until the first frame); `estimate` (layouts.TARGET_ESTIMATE,
    for logging). Until the first frame the outputs are those of `nominal_state`, the target's nominal Drake state
    (layouts.TARGET_STATE, e.g. target.start_state of the scenario), with ready = 0. The filter's state (its ring
    buffer of the mean, the covariance at the last frame) is a discrete state group `filter`."""

    def __init__(self, body: TargetBody, settings: tf.Settings, nominal_state: np.ndarray):
        super().__init__()
        self._cfg, self._model = settings, tf.model(body)
        # A copy of the body for its own grasp cache: the truth sensor's cache stays at the true state.
        self._grasp = CompiledTracking(kernels.MODE_GRASP, None, dataclasses.replace(body),
                                       layouts.TARGET_STATE.as_port("target_state"), _OUT)
        self._y = np.zeros(_OUT.size)
        self._fields = _OUT.unpack(self._y)
        x0 = np.asarray(nominal_state, dtype=float)
        if x0.shape != (layouts.TARGET_STATE.size,):
            raise ValueError(f"TargetFilter: nominal_state has shape {x0.shape}; give the target's Drake state "
                             f"({layouts.TARGET_STATE.size}: quaternion, p_WBo, w_WB_W, v_WBo_W).")
        self._grasp(x0, self._y)
        self._fields["target_momentum"][:] = target_momentum_W(body, x0)
        self._frame = self.DeclareVectorInputPort("frame", _F.size)
        self._filter = self.DeclareDiscreteState(BasicVector(tf.initial_vector(settings.history)))
        self._groups = []
        for name, k, size in _OUT:
            group = self.DeclareDiscreteState(BasicVector(self._y[k:k + size].copy()))
            self.DeclareStateOutputPort(name, group)
            self._groups.append((group, slice(k, k + size)))
        self.DeclarePeriodicDiscreteUpdateEvent(settings.dt, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)  # tick 0 before anything reads the outputs

    def _update(self, context, discrete_state):
        cfg = self._cfg
        fr = self._frame.Eval(context)
        x = discrete_state.get_mutable_vector(self._filter).get_mutable_value()
        k = int(round(context.get_time() / cfg.dt))
        frame = None
        if fr[_INDEX] > x[_FRAME_USED]:
            R, p = pose_from_port(fr[_POSE])
            frame = tf.Frame(int(fr[_INDEX]), int(fr[_TICK]), R, p)
        tf.step(x, cfg, self._model, k, frame)
        if not x[_READY] > 0:
            return
        self._grasp(tf.target_state(x, cfg, self._model.body), self._y)
        tf.write_estimate(x, cfg, self._model.body, self._fields)
        for group, sl in self._groups:
            discrete_state.get_mutable_vector(group).SetFromVector(self._y[sl])
