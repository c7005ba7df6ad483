"""What the systems share: the pose port, the measurements, the packed Python block and Selectors."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Selector, SelectorParams

from ffdrake.controllers import Measurements
from ffdrake.errors import SingularConfigurationError
from ffdrake.layouts import POSE, Layout

_P, _R = POSE.slice("position"), POSE.slice("rotation")


def pose_to_port(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """A pose as the vector of the `ee_pose` ports (layouts.POSE): [p (3); R column-major (9)]."""
    x = np.empty(POSE.size)
    x[_P], x[_R] = p, R.reshape(-1, order="F")
    return x


def pose_from_port(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of `pose_to_port`: (R, p)."""
    return np.asarray(x[_R]).reshape(3, 3, order="F"), np.asarray(x[_P])


def measurements_from_vector(u: np.ndarray, layout: Layout) -> Measurements:
    """The Measurements in u, a vector of `layout` (with the fields of layouts.measurements); views of u except
    R_TE."""
    pose = u[layout.slice("ee_pose")]
    R, p = pose_from_port(pose)
    return Measurements(q=u[layout.slice("q")], qdot=u[layout.slice("qdot")], R_TE=np.ascontiguousarray(R), p_TE=p,
                        nu_e=u[layout.slice("ee_twist")])


class PackedLeaf(LeafSystem):
    """The computing block of a system built by `build_packed`: one vector input `u` (the system's inputs,
    concatenated in order) and one vector output `y` (its outputs, concatenated). calc(context, u, y) writes y,
    the output's own storage (a float64 array of out_size: no allocation, no copy); it must write every entry.
    `depends_on_time` adds the time to the output's prerequisites. A SingularConfigurationError of calc is raised
    again with where it happened: the system's path and the time."""

    def __init__(self, in_size: int, out_size: int, calc, *, depends_on_time: bool = False):
        super().__init__()
        self._u = self.DeclareVectorInputPort("u", in_size)
        self._calc = calc
        prereq = {self.all_input_ports_ticket()}
        if depends_on_time:
            prereq.add(self.time_ticket())
        self.DeclareVectorOutputPort("y", out_size, self._calc_y, prerequisites_of_calc=prereq)

    def evaluate(self, context, u: np.ndarray, y: np.ndarray) -> None:
        """calc(context, u, y) outside Drake's loop: y (of out_size) from u (of in_size) at the context's time."""
        self._calc(context, u, y)

    def _calc_y(self, context, output):
        try:
            self._calc(context, self._u.Eval(context), output.get_mutable_value())
        except SingularConfigurationError as e:
            raise SingularConfigurationError(
                f"{self.GetSystemPathname()} at t = {context.get_time():.4f} s: {e}") from None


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


@dataclass(frozen=True)
class Packed:
    """A system built by `build_packed`: its Python block and the layouts of the block's input and output."""

    leaf: PackedLeaf
    inputs: Layout
    outputs: Layout


def build_packed(diagram: Diagram, leaf: PackedLeaf, name: str, inputs: Layout, outputs: Layout, *,
                 packed_output: str | None = None) -> None:
    """Build `diagram` (a Diagram subclass in its __init__) around one Python LeafSystem with a single vector
    input and a single vector output (a PackedLeaf): a Selector (Drake's C++ primitive, see `selector`) gathers
    the named inputs into the leaf's input and another splits its output into the named outputs (one input or
    output is exported as it is). `packed_output` also exports the leaf's whole output under that name.

    Why: every Python callback and every port evaluation from Python costs 1-3 us through pybind, more than most of
    the arithmetic of a tick. So each system makes one Python call per evaluation, reading one input port; what
    several outputs share is computed once (the leaf's output is cached by Drake) and split in C++."""
    b = DiagramBuilder()
    b.AddNamedSystem(name, leaf)
    if len(inputs.fields) == 1:
        b.ExportInput(leaf.get_input_port(0), inputs.names[0])
    else:
        gather = b.AddNamedSystem(f"{name}_inputs", concatenation(list(inputs.fields)))
        b.Connect(gather.get_output_port(0), leaf.get_input_port(0))
        for i, port in enumerate(inputs.names):
            b.ExportInput(gather.get_input_port(i), port)
    if len(outputs.fields) == 1:
        b.ExportOutput(leaf.get_output_port(0), outputs.names[0])
    else:
        parts = b.AddNamedSystem(f"{name}_outputs", split("y", list(outputs.fields)))
        b.Connect(leaf.get_output_port(0), parts.get_input_port(0))
        for i, port in enumerate(outputs.names):
            b.ExportOutput(parts.get_output_port(i), port)
    if packed_output is not None:
        b.ExportOutput(leaf.get_output_port(0), packed_output)
    b.BuildInto(diagram)
    diagram.packed = Packed(leaf, inputs, outputs)
