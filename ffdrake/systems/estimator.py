"""The momentum estimator of Section VI-B as a Drake system."""

from __future__ import annotations

from functools import partial

from pydrake.systems.framework import LeafSystem

from ffdrake import controllers as ctl
from ffdrake.dynamics import RobotModel
from ffdrake.fast import FastModel
from ffdrake.systems.common import declare_measurement_inputs, measurements, value_producer


class MomentumEstimator(LeafSystem):
    """h (46) and v_n (47) from joint and end-effector measurements only, the base twist from (48):

        nu_b = J_b^{-1} (nu_e - J_m qdot),   h = L_b nu_b + L_m qdot,   v_n = N_b nu_b + N_m qdot.

    Inputs: `q` (n) [rad], `qdot` (n) [rad/s], `ee_pose` (12, EE pose in T), `ee_twist` (6, [v_e; w_e] in E).
    Outputs: `h` (6, [linear; angular about To] in T [kg m/s, kg m^2/s]), `v_n` (r) [rad/s], `nu_b` (6, the base
    body twist [v_b; w_b] in B). It never reads the base state. `model` is the estimator's own robot model;
    `fast` selects the compiled kernels of ffdrake.fast (else the reference ffdrake.controllers.estimate).
    """

    def __init__(self, model: RobotModel, *, fast: bool = True):
        super().__init__()
        self._model = model
        self._estimate = FastModel(model).estimate if fast else partial(ctl.estimate, model)
        n, r = model.n, model.r
        self._measurement_ports = declare_measurement_inputs(self, n)
        self._cache = self.DeclareCacheEntry(
            "estimate", value_producer(self._calc_estimate), {self.all_input_ports_ticket()})
        prereq = {self._cache.ticket()}
        self.DeclareVectorOutputPort("h", 6, lambda c, o: o.SetFromVector(self._eval(c)[0]),
                                     prerequisites_of_calc=prereq)
        self.DeclareVectorOutputPort("v_n", r, lambda c, o: o.SetFromVector(self._eval(c)[1]),
                                     prerequisites_of_calc=prereq)
        self.DeclareVectorOutputPort("nu_b", 6, lambda c, o: o.SetFromVector(self._eval(c)[2]),
                                     prerequisites_of_calc=prereq)

    def _eval(self, context):
        return self._cache.Eval(context)

    def _calc_estimate(self, context, value):
        value.set_value(self._estimate(measurements(self._measurement_ports, context)))

