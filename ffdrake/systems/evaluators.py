"""The systems' evaluations behind one interface, chosen once when a system is built: `evaluate(u, y)` writes the
packed output y (a vector of the system's output layout) from the packed input u (of its input layout), and raises
SingularConfigurationError where the configuration is singular.

`Compiled` is one call of the compiled kernels (ffdrake.systems._kernels.packed_into); `Computed` a Python
function of u: the reference functions (ffdrake.controllers, ffdrake.dynamics, pydrake), or a law written in
numpy on compiled terms (feedback linearization).
"""

from __future__ import annotations

from functools import partial
from typing import Callable

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RollPitchYaw

from ffdrake.controllers import DecouplingOutput
from ffdrake.fast import MODE_TRUTH, OK, FastModel
from ffdrake.layouts import Layout
from ffdrake.systems import _kernels as kern


def workspace_of(model, workspace: FastModel | None) -> FastModel:
    """`workspace` (a FastModel of `model`, the work buffers systems of one model may share: ffdrake.fast.memo),
    or a new FastModel of `model` if None."""
    if workspace is None:
        return FastModel(model)
    if workspace.model is not model:
        raise ValueError("the workspace is a FastModel of another robot model")
    return workspace


class Compiled:
    """y = the system's outputs at u by packed_into in `mode` (with the offsets of the input and output layouts);
    kernel_options: the gains K, D, Dn or the target pose X_WT (packed_arguments)."""

    def __init__(self, mode: int, fast: FastModel, inputs: Layout, outputs: Layout, **kernel_options):
        self._fast = fast
        self._kernel = partial(kern.packed_into, *kern.packed_arguments(mode, fast.kernel_args, fast.n, inputs, outputs,
                                                                        **kernel_options))
        self._q = inputs.slice("q")

    def __call__(self, u: np.ndarray, y: np.ndarray) -> None:
        st, sig = self._kernel(u, y)
        if st != OK:
            raise self._fast.error(st, sig, u[self._q])


class CompiledTruth(Compiled):
    """The truth monitor's signals: packed_into, then the roll-pitch-yaw by pydrake from the base quaternion."""

    def __init__(self, fast: FastModel, inputs: Layout, outputs: Layout, X_WT):
        super().__init__(MODE_TRUTH, fast, inputs, outputs, X_WT=X_WT)
        self._quaternion, self._rpy = outputs.slice("base_quaternion"), outputs.slice("base_rpy")

    def __call__(self, u: np.ndarray, y: np.ndarray) -> None:
        super().__call__(u, y)
        y[self._rpy] = RollPitchYaw(Quaternion(y[self._quaternion])).vector()


class Computed:
    """y = the system's outputs at u by `outputs_of(u) -> {field of outputs: value}`."""

    def __init__(self, outputs_of: Callable[[np.ndarray], dict], outputs: Layout):
        self._outputs_of = outputs_of
        self._slices = [(name, slice(k, k + size)) for name, k, size in outputs]

    def __call__(self, u: np.ndarray, y: np.ndarray) -> None:
        values = self._outputs_of(u)
        for name, sl in self._slices:
            y[sl] = values[name]


def law_fields(out: DecouplingOutput) -> dict:
    """The fields of layouts.law_outputs of a law's output."""
    return {"tau": out.tau, "f_e": out.f_e, "f_n": out.f_n, "sigma_min": out.sigma_min}
