"""What the systems share: the pose port layout, the measurement inputs, the packed Python block and Selectors."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Selector, SelectorParams

from ffdrake.controllers import Measurements
from ffdrake.systems import _kernels as kern

POSE_SIZE = 12  # [p_TE (3); R_TE column-major (9)]


def pose_to_port(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """A pose as the 12-vector of the `ee_pose` ports: [p (3); R column-major (9)]."""
    return np.concatenate([p, R.reshape(-1, order="F")])


def pose_from_port(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of `pose_to_port`: (R, p)."""
    return np.asarray(x[3:12]).reshape(3, 3, order="F"), np.asarray(x[0:3])


def measurements_from_vector(u: np.ndarray, n: int) -> Measurements:
    """The Measurements in the vector [q (n); qdot (n); ee_pose (12); ee_twist (6); ...] (the concatenated inputs
    of `build_packed` with the ports of `measurement_input_sizes` first); views of u except R_TE."""
    R = np.empty((3, 3))
    kern.rotation_from_port(u, 2 * n, R)
    return Measurements(q=u[0:n], qdot=u[n:2 * n], R_TE=R, p_TE=u[2 * n:2 * n + 3],
                        nu_e=u[2 * n + POSE_SIZE:2 * n + POSE_SIZE + 6])


def measurement_input_sizes(n: int) -> list[tuple[str, int]]:
    """The measurement inputs (name, size): `q` (n), `qdot` (n), `ee_pose` (12), `ee_twist` (6)."""
    return [("q", n), ("qdot", n), ("ee_pose", POSE_SIZE), ("ee_twist", 6)]


class PackedLeaf(LeafSystem):
    """The computing block of a system built by `build_packed`: one vector input `u` (the system's inputs,
    concatenated in order) and one vector output `y` (its outputs, concatenated). calc(context, u, y) writes y,
    the output's own storage (a float64 array of out_size: no allocation, no copy); it must write every entry.
    `depends_on_time` adds the time to the output's prerequisites."""

    def __init__(self, in_size: int, out_size: int, calc, *, depends_on_time: bool = False):
        super().__init__()
        self._u = self.DeclareVectorInputPort("u", in_size)
        self._calc = calc
        prereq = {self.all_input_ports_ticket()}
        if depends_on_time:
            prereq.add(self.time_ticket())
        self.DeclareVectorOutputPort("y", out_size, self._calc_y, prerequisites_of_calc=prereq)

    def _calc_y(self, context, output):
        self._calc(context, self._u.Eval(context), output.get_mutable_value())


def selector(inputs: list[tuple[str, int]], outputs: list[tuple[str, list[tuple[int, int]]]]) -> Selector:
    """A Drake Selector (C++): named inputs (name, size) and named outputs (name, [(input index, offset), ...]),
    each output entry a copy of one input entry. Unlike Multiplexer and Demultiplexer, whose outputs list every
    source (the time included) as prerequisites, a Selector's outputs depend on its inputs alone, so a change of
    the time or of unrelated state does not invalidate what is computed downstream of it."""
    In, Out, Sel = SelectorParams.InputPortParams, SelectorParams.OutputPortParams, SelectorParams.OutputSelection
    return Selector(SelectorParams(
        inputs=[In(name=name, size=size) for name, size in inputs],
        outputs=[Out(name=name, selections=[Sel(input_port_index=i, input_offset=k) for i, k in entries])
                 for name, entries in outputs]))


def concatenation(inputs: list[tuple[str, int]]) -> Selector:
    """A Selector whose one output `y` is its named inputs concatenated in order."""
    return selector(inputs, [("y", [(i, k) for i, (_, size) in enumerate(inputs) for k in range(size)])])


def split(input_: str, outputs: list[tuple[str, int]]) -> Selector:
    """A Selector whose one input (of the outputs' total size) is split into the named outputs, in order."""
    entries, k = [], 0
    for name, size in outputs:
        entries.append((name, [(0, j) for j in range(k, k + size)]))
        k += size
    return selector([(input_, k)], entries)


def build_packed(diagram: Diagram, leaf: LeafSystem, name: str, inputs: list[tuple[str, int]],
                 outputs: list[tuple[str, int]], *, packed_output: str | None = None) -> None:
    """Build `diagram` (a Diagram subclass in its __init__) around one Python LeafSystem with a single vector
    input and a single vector output (a PackedLeaf): a Selector (Drake's C++ primitive, see `selector`) gathers
    the named inputs into the leaf's input and another splits its output into the named outputs (one input or
    output is exported as it is). `packed_output` also exports the leaf's whole output under that name.

    Why: every Python callback and every port evaluation from Python costs 1-3 us through pybind, more than most of
    the arithmetic of a tick. So each system makes one Python call per evaluation, reading one input port; what
    several outputs share is computed once (the leaf's output is cached by Drake) and split in C++."""
    b = DiagramBuilder()
    b.AddNamedSystem(name, leaf)
    if len(inputs) == 1:
        b.ExportInput(leaf.get_input_port(0), inputs[0][0])
    else:
        gather = b.AddNamedSystem(f"{name}_inputs", concatenation(inputs))
        b.Connect(gather.get_output_port(0), leaf.get_input_port(0))
        for i, (port, _) in enumerate(inputs):
            b.ExportInput(gather.get_input_port(i), port)
    if len(outputs) == 1:
        b.ExportOutput(leaf.get_output_port(0), outputs[0][0])
    else:
        parts = b.AddNamedSystem(f"{name}_outputs", split("y", outputs))
        b.Connect(leaf.get_output_port(0), parts.get_input_port(0))
        for i, (port, _) in enumerate(outputs):
            b.ExportOutput(parts.get_output_port(i), port)
    if packed_output is not None:
        b.ExportOutput(leaf.get_output_port(0), packed_output)
    b.BuildInto(diagram)
