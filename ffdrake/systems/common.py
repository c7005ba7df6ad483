"""What the systems share: the pose port layout and the cache-entry value producer."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import ValueProducer

from ffdrake.controllers import Measurements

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
    """The Measurements on the ports of `declare_measurement_inputs`."""
    R, p = pose_from_port(ports[2].Eval(context))
    return Measurements(q=ports[0].Eval(context), qdot=ports[1].Eval(context), R_TE=R, p_TE=p,
                        nu_e=ports[3].Eval(context))
