"""The change of frame between the fixed target frame T and a tumbling target's grasp frame G, as a Drake system
(ffdrake.grasp_frames): what lets the observer and the momentum manager, which work in T, sit beside the tracking
laws, which read E relative to G."""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import Diagram, LeafSystem

from ffdrake import layouts
from ffdrake.fast.grasp import WORK_SIZE, frame_change, frame_change_data, grasp_from_ee
from ffdrake.systems.common import PackedLeaf, build_packed, pose_to_port


class GraspFrameChange(Diagram):
    """E's pose, E's twist and the momentum h moved between G and T at G's current pose.

    `to="T"`: inputs `ee_pose` (X_GE), `ee_twist` (nu_r, E's twist relative to G in E), `h` (about Go in G); outputs
    `ee_pose` (X_TE), `ee_twist` (nu_e, E's inertial twist in E), `h` (about To in T). `to="G"`: the inverse. Both
    read `grasp_pose` (X_WG, layouts.POSE) and, with `twist`, `grasp_twist` (V_G = [v_G; w_G] in G); `twist` and
    `momentum` say which of ee_twist and h it moves. With `ready` (to="G", behind the observer), an input `ready`:
    while it is 0 the outputs are E at G at rest relative to G and h = 0. Paper order, body frames. Computed by
    fast.grasp.frame_change (its reference: ffdrake.grasp_frames).

    A Diagram (see common.build_packed): a Selector gathers the inputs, the Python block `frame_change` computes
    the outputs once per change of the inputs, a Selector splits them."""

    def __init__(self, X_WT: RigidTransform, *, to: str, twist: bool = True, momentum: bool = True,
                 ready: bool = False):
        super().__init__()
        if to not in ("T", "G"):
            raise ValueError(f"to = {to!r}: give 'T' or 'G'.")
        # the kernel's constants (fast.grasp.FRAME_DATA) and work array, the twist (nu and V_G) when not moved
        self._data = frame_change_data(X_WT.rotation().matrix(), X_WT.translation(), to_target=to == "T",
                                       twist=twist, momentum=momentum)
        self._work, self._zero = np.zeros(WORK_SIZE), np.zeros(6)
        self._twist, self._momentum, self._ready = twist, momentum, ready
        pose = layouts.POSE.size
        inputs = layouts.Layout((("grasp_pose", pose),) + ((("grasp_twist", 6),) if twist else ())
                                + (("ee_pose", pose),) + ((("ee_twist", 6),) if twist else ())
                                + ((("h", 6),) if momentum else ())
                                + ((("ready", 1),) if ready else ()))
        outputs = layouts.Layout((("ee_pose", pose),) + ((("ee_twist", 6),) if twist else ())
                                 + ((("h", 6),) if momentum else ()))
        self._in = inputs.slices
        # the outputs while not ready: E at G, at rest relative to G, h = 0
        self._at_rest = np.zeros(outputs.size)
        self._at_rest[outputs.slice("ee_pose")] = pose_to_port(np.eye(3), np.zeros(3))
        build_packed(self, PackedLeaf(inputs.size, outputs.size, self._calc), "frame_change", inputs, outputs)

    def _calc(self, context, u, y):
        at = self._in
        if self._ready and not u[at["ready"]][0]:
            y[:] = self._at_rest
            return
        nu, V_G = (u[at["ee_twist"]], u[at["grasp_twist"]]) if self._twist else (self._zero, self._zero)
        h = u[at["h"]] if self._momentum else self._zero
        frame_change(self._data, u[at["grasp_pose"]], V_G, u[at["ee_pose"]], nu, h, self._work, y)


class MeasuredGrasp(LeafSystem):
    """G's pose in W measured by composing the camera's frame with the servicer's own estimate of E (grasp_frames.
    grasp_from_ee, computed by fast.grasp.grasp_from_ee): inputs `ee_pose_T` (X_TE, the navigation's) and
    `ee_pose_G` (X_GE, the camera's); output `grasp_pose` (X_WG, layouts.POSE). Both inputs are read at the instant a
    frame is taken (before its delay)."""

    def __init__(self, X_WT: RigidTransform):
        super().__init__()
        # the kernel's constants (fast.grasp.FRAME_DATA: X_WT) and work array
        self._data = frame_change_data(X_WT.rotation().matrix(), X_WT.translation(), to_target=False, twist=False,
                                       momentum=False)
        self._work = np.zeros(WORK_SIZE)
        self._T = self.DeclareVectorInputPort("ee_pose_T", layouts.POSE.size)
        self._G = self.DeclareVectorInputPort("ee_pose_G", layouts.POSE.size)
        self.DeclareVectorOutputPort("grasp_pose", layouts.POSE.size, self._calc,
                                     prerequisites_of_calc={self.all_input_ports_ticket()})

    def _calc(self, context, output):
        grasp_from_ee(self._data, self._T.Eval(context), self._G.Eval(context), self._work, output.get_mutable_value())
