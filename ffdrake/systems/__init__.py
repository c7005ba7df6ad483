"""Drake systems (LeafSystem blocks) of ffdrake, each with named ports; see each class's docstring."""

from ffdrake.systems.controllers import (FeedbackLinearizationController, GeneralizedJacobianPD,
                                         MomentumDecouplingController)
from ffdrake.systems.estimator import MomentumEstimator
from ffdrake.systems.monitor import TruthMonitor
from ffdrake.systems.common import pose_from_port, pose_to_port
from ffdrake.systems.sensors import EndEffectorCamera, JointSensors, add_sampling_and_delay

__all__ = ["EndEffectorCamera", "FeedbackLinearizationController", "GeneralizedJacobianPD", "JointSensors",
           "MomentumDecouplingController", "MomentumEstimator", "TruthMonitor", "add_sampling_and_delay",
           "pose_from_port", "pose_to_port"]
