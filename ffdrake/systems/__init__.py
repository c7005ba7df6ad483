"""Drake systems (LeafSystem blocks) of ffdrake, each with named ports; see each class's docstring."""

from ffdrake.systems.controllers import (FeedbackLinearizationController, GeneralizedJacobianPD,
                                         MomentumDecouplingController)
from ffdrake.systems.estimator import MomentumEstimator
from ffdrake.systems.monitor import TruthMonitor
from ffdrake.systems.sensors import EndEffectorCamera, JointSensors, pose_from_port

__all__ = ["EndEffectorCamera", "FeedbackLinearizationController", "GeneralizedJacobianPD", "JointSensors", "MomentumDecouplingController",
           "MomentumEstimator", "TruthMonitor", "pose_from_port"]
