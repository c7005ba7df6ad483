"""Drake systems (LeafSystem blocks) of ffdrake, each with named ports; see each class's docstring."""

from ffdrake.systems.controllers import (FeedbackLinearizationController, GeneralizedJacobianPD,
                                         MomentumDecouplingController)
from ffdrake.systems.estimator import MomentumEstimator
from ffdrake.systems.monitor import TruthMonitor
from ffdrake.systems.common import pose_from_port, pose_to_port
from ffdrake.systems.sensors import EndEffectorCamera, JointSensors, add_sampling_and_delay
from ffdrake.systems.target import (GraspCamera, TargetStateSensor, TrackingController, TrackingEstimator,
                                    TrackingTruthMonitor)
from ffdrake.systems.thrusters import MomentumManager, ThrustCompensation, WrenchInTarget, add_thrusters

__all__ = ["EndEffectorCamera", "FeedbackLinearizationController", "GeneralizedJacobianPD", "GraspCamera",
           "JointSensors", "MomentumDecouplingController", "MomentumEstimator", "MomentumManager",
           "TargetStateSensor", "ThrustCompensation", "TrackingController", "TrackingEstimator",
           "TrackingTruthMonitor", "TruthMonitor", "WrenchInTarget", "add_sampling_and_delay", "add_thrusters",
           "pose_from_port", "pose_to_port"]
