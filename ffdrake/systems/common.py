"""What the systems share: the pose port layout, the cache-entry value producer and the measurement inputs."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem, ValueProducer
from pydrake.systems.primitives import ConstantVectorSource, Demultiplexer, Multiplexer

from ffdrake.controllers import Measurements
from ffdrake.systems import _kernels as kern

POSE_SIZE = 12  # [p_TE (3); R_TE column-major (9)]


def pose_to_port(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """A pose as the 12-vector of the `ee_pose` ports: [p (3); R column-major (9)]."""
    return np.concatenate([p, R.reshape(-1, order="F")])


def pose_from_port(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of `pose_to_port`: (R, p)."""
    return np.asarray(x[3:12]).reshape(3, 3, order="F"), np.asarray(x[0:3])


def value_producer(calc) -> ValueProducer:
    """A ValueProducer for a cache entry holding any Python object, filled by calc(context, abstract_value)."""
    return ValueProducer(allocate=Value[object](None).Clone, calc=calc)


def declare_measurement_inputs(system, n: int) -> list:
    """Declare the measurement input ports `q` (n), `qdot` (n), `ee_pose` (12) and `ee_twist` (6); returns them."""
    return [system.DeclareVectorInputPort("q", n), system.DeclareVectorInputPort("qdot", n),
            system.DeclareVectorInputPort("ee_pose", POSE_SIZE), system.DeclareVectorInputPort("ee_twist", 6)]


def measurements(ports: list, context) -> Measurements:
    """The Measurements on the ports of `declare_measurement_inputs` (new C-contiguous arrays, as the kernels of
    ffdrake.fast take them without a copy)."""
    R, p = np.empty((3, 3)), np.empty(3)
    kern.pose_from_port(ports[2].Eval(context), R, p)
    return Measurements(q=ports[0].Eval(context), qdot=ports[1].Eval(context), R_TE=R, p_TE=p,
                        nu_e=ports[3].Eval(context))


def measurements_from_vector(u: np.ndarray, n: int) -> Measurements:
    """The Measurements in the vector [q (n); qdot (n); ee_pose (12); ee_twist (6); ...] (the concatenated inputs
    of `build_packed` with the ports of `declare_measurement_inputs` first); views of u except R_TE."""
    R = np.empty((3, 3))
    kern.rotation_from_port(u, 2 * n, R)
    return Measurements(q=u[0:n], qdot=u[n:2 * n], R_TE=R, p_TE=u[2 * n:2 * n + 3],
                        nu_e=u[2 * n + POSE_SIZE:2 * n + POSE_SIZE + 6])


MEASUREMENT_INPUTS = ("q", "qdot", "ee_pose", "ee_twist")


def measurement_input_sizes(n: int) -> list[tuple[str, int]]:
    """The measurement inputs (name, size): `q` (n), `qdot` (n), `ee_pose` (12), `ee_twist` (6)."""
    return [("q", n), ("qdot", n), ("ee_pose", POSE_SIZE), ("ee_twist", 6)]


class PackedLeaf(LeafSystem):
    """The computing block of a system built by `build_packed`: one vector input `u` (the system's inputs,
    concatenated in order) and one vector output `y` (its outputs, concatenated), y = calc(context, u) written
    into the given output vector. `depends_on_time` adds the time to the output's prerequisites."""

    def __init__(self, in_size: int, out_size: int, calc, *, depends_on_time: bool = False):
        super().__init__()
        self._u = self.DeclareVectorInputPort("u", in_size)
        self._calc = calc
        prereq = {self.all_input_ports_ticket()}
        if depends_on_time:
            prereq.add(self.time_ticket())
        self.DeclareVectorOutputPort("y", out_size, self._calc_y, prerequisites_of_calc=prereq)

    def _calc_y(self, context, output):
        output.SetFromVector(self._calc(context, self._u.Eval(context)))


def build_packed(diagram: Diagram, leaf: LeafSystem, name: str, inputs: list[tuple[str, int]],
                 outputs: list[tuple[str, int]]) -> None:
    """Build `diagram` (a Diagram subclass in its __init__) around one Python LeafSystem with a single vector
    input and a single vector output (a PackedLeaf): a Multiplexer (Drake's C++ primitive) gathers the named
    inputs into the leaf's input and a Demultiplexer splits its output into the named outputs (a size-0 output
    comes from an empty ConstantVectorSource; one input or output is exported as it is).

    Why: every Python callback and every port evaluation from Python costs 1-3 us through pybind, more than most of
    the arithmetic of a tick. So each system makes one Python call per evaluation, reading one input port; what
    several outputs share is computed once (the leaf's output is cached by Drake) and split in C++."""
    b = DiagramBuilder()
    b.AddNamedSystem(name, leaf)
    if len(inputs) == 1:
        b.ExportInput(leaf.get_input_port(0), inputs[0][0])
    else:
        mux = b.AddNamedSystem(f"{name}_inputs", Multiplexer([size for _, size in inputs]))
        b.Connect(mux.get_output_port(0), leaf.get_input_port(0))
        for i, (port, _) in enumerate(inputs):
            b.ExportInput(mux.get_input_port(i), port)
    sized = [(port, size) for port, size in outputs if size > 0]
    if len(outputs) == 1:
        b.ExportOutput(leaf.get_output_port(0), outputs[0][0])
    else:
        demux = None
        if len(sized) > 1:
            demux = b.AddNamedSystem(f"{name}_outputs", Demultiplexer([size for _, size in sized]))
            b.Connect(leaf.get_output_port(0), demux.get_input_port(0))
        k = 0
        for port, size in outputs:
            if size == 0:
                src = b.AddNamedSystem(f"{name}_{port}_empty", ConstantVectorSource(np.zeros(0)))
                b.ExportOutput(src.get_output_port(0), port)
                continue
            b.ExportOutput(demux.get_output_port(k) if demux is not None else leaf.get_output_port(0), port)
            k += 1
    b.BuildInto(diagram)
