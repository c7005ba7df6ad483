"""What the systems share: the pose port layout and the cache-entry value producer."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import ValueProducer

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
