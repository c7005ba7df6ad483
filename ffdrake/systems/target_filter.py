"""The target filter (ffdrake.target_filter) as a Drake system: the tumbling target's motion estimated from late
measured poses of its grasp frame G, with the outputs of the target-state input (ffdrake.systems.target.
TargetStateSensor) so that the tracking laws can read either."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Diagram, DiagramBuilder, LeafSystem

from ffdrake import layouts
from ffdrake import target_filter as tf
from ffdrake.fast import target_filter as compiled
from ffdrake.systems.common import pose_to_port, selector
from ffdrake.systems.target import target_momentum_W
from ffdrake.target import TargetBody, grasp_motion

_OUT = layouts.TARGET_FILTER_OUTPUTS


class _TargetFilterLeaf(LeafSystem):
    """The filter: input `frame`, one discrete state group [outputs (layouts.TARGET_FILTER_OUTPUTS); the filter's
    flat state (ffdrake.target_filter)] whose state output port `y` the Diagram splits, updated once per control
    period by one call of the compiled tick (ffdrake.fast.target_filter.tick)."""

    def __init__(self, body: TargetBody, settings: tf.Settings, y0: np.ndarray):
        super().__init__()
        self._cfg, self._model = settings, tf.model(body)
        self._data = compiled.kernel_data(settings, body)
        self._frame = self.DeclareVectorInputPort("frame", layouts.CAMERA_FRAME.size)
        self.state_size = y0.size + tf.state_size(settings.history)
        self._state = self.DeclareDiscreteState(BasicVector(np.concatenate([y0, tf.initial_vector(settings.history)])))
        self.DeclareStateOutputPort("y", self._state)
        self.DeclarePeriodicDiscreteUpdateEvent(settings.dt, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)  # tick 0 before anything reads the outputs

    def _update(self, context, discrete_state):
        fr = self._frame.Eval(context)
        s = discrete_state.get_mutable_value(self._state)
        t = context.get_time()
        status = compiled.tick(s, fr, t, self._data)
        if status != compiled.DONE:
            compiled.settle(status, s[_OUT.size:], self._cfg, self._model, self._data, int(round(t / self._cfg.dt)),
                            fr, s[:_OUT.size])


class TargetFilter(Diagram):
    """The target's error-state EKF (ffdrake.target_filter) at the control rate (period settings.dt), fed by
    CameraFrames whose `ee_pose` carries a measured pose of G in W, X_WG_meas, at the frame's tick (its twist is
    not read). A frame taken at tick k and arriving later corrects the estimate at k, which is re-propagated to now.
    The tick is compiled (ffdrake.fast.target_filter.tick; ffdrake.target_filter.step is its numpy reference).

    Input `frame` (layouts.CAMERA_FRAME, index -1 before the first). Outputs (layouts.TARGET_FILTER_OUTPUTS), held
    between ticks (discrete state): `grasp_pose` (12, layouts.POSE: p_WG; R_WG column-major), `grasp_twist` (6, V_G =
    [v_G; w_G] in G), `grasp_acceleration` (6, A_G = d/dt V_G) as TargetStateSensor's (by the same compiled kernel,
    fast.tracking's grasp motion, at the estimated target state); `target_momentum` (6, [linear; angular about Wo]
    in W, the nominal mass and inertia); `ready` (1: 0 until the first frame); `estimate` (layouts.TARGET_ESTIMATE,
    for logging). Until the first frame the outputs are those of `nominal_state`, the target's nominal Drake state
    (layouts.TARGET_STATE, e.g. target.start_state of the scenario), with ready = 0. A Diagram: the Python block
    `filter` holds the outputs and the filter's state (its ring buffer of the mean, the covariance at the last
    frame) as one discrete state group, a Selector splits the outputs off it."""

    def __init__(self, body: TargetBody, settings: tf.Settings, nominal_state: np.ndarray):
        super().__init__()
        x0 = np.asarray(nominal_state, dtype=float)
        if x0.shape != (layouts.TARGET_STATE.size,):
            raise ValueError(f"TargetFilter: nominal_state has shape {x0.shape}; give the target's Drake state "
                             f"({layouts.TARGET_STATE.size}: quaternion, p_WBo, w_WB_W, v_WBo_W).")
        y0 = np.zeros(_OUT.size)
        fields = _OUT.unpack(y0)
        R_WG, p_WG, fields["grasp_twist"][:], fields["grasp_acceleration"][:] = grasp_motion(body, x0)
        fields["grasp_pose"][:] = pose_to_port(R_WG, p_WG)
        fields["target_momentum"][:] = target_momentum_W(body, x0)
        b = DiagramBuilder()
        leaf = b.AddNamedSystem("filter", _TargetFilterLeaf(body, settings, y0))
        b.ExportInput(leaf.get_input_port(0), "frame")
        parts = b.AddNamedSystem("filter_outputs", selector(  # the outputs at the start of the leaf's state
            [("y", leaf.state_size)], [(name, [(0, j) for j in range(k, k + size)]) for name, k, size in _OUT]))
        b.Connect(leaf.get_output_port(0), parts.get_input_port(0))
        for i, port in enumerate(_OUT.names):
            b.ExportOutput(parts.get_output_port(i), port)
        b.BuildInto(self)
