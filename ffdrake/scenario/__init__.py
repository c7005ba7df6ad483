"""Scenarios as data and the Diagram that runs one.

- `schema`: the dataclasses a scenario YAML file is read into (`Scenario` and its configs);
- `loading`: `load_scenario` (a file or a packaged name), `packaged_scenarios`, `with_changes`;
- `checks`: every check before anything is built (`validate`, the sampled loop's stability);
- `start`: the models, the initial state, the target pose and the constants a Diagram is built from;
- `stages`: the stages of a Diagram, each declaring the ports it needs and provides;
- `build`: `build_diagram` (the plant, then the stages) and the `Setup` it returns.
"""

from ffdrake.scenario.build import Setup, build_diagram, holds_state
from ffdrake.scenario.checks import (CONTROLLERS, FIXED_STEP_INTEGRATORS, MAX_SAMPLING_RATIO, MOMENTUM_SOURCES,
                                     WARN_SAMPLING_RATIO, camera_loop_delay_ticks, check_camera_loop,
                                     check_sampling, validate)
from ffdrake.scenario.loading import load_scenario, packaged_scenarios, with_changes
from ffdrake.scenario.schema import (CameraConfig, GainsConfig, JointSensorConfig, ObserverConfig, SamplingConfig,
                                     Scenario, TargetConfig, TargetSensorConfig, ThrusterConfig)
from ffdrake.scenario.stages import STAGES, Stage, Wiring
from ffdrake.scenario.start import (Start, initial_state, initial_target_state, linear_target, observer_settings,
                                    scenario_gains, scenario_layout, scenario_robot_model, scenario_start,
                                    target_pose)

__all__ = ["CONTROLLERS", "FIXED_STEP_INTEGRATORS", "MAX_SAMPLING_RATIO", "MOMENTUM_SOURCES", "STAGES",
           "WARN_SAMPLING_RATIO", "CameraConfig", "GainsConfig", "JointSensorConfig", "ObserverConfig",
           "SamplingConfig", "Scenario", "Setup", "Stage", "Start", "TargetConfig", "TargetSensorConfig",
           "ThrusterConfig", "Wiring", "build_diagram", "camera_loop_delay_ticks", "check_camera_loop",
           "check_sampling", "holds_state", "initial_state", "initial_target_state", "linear_target",
           "load_scenario", "observer_settings", "packaged_scenarios", "scenario_gains", "scenario_layout",
           "scenario_robot_model", "scenario_start", "target_pose", "validate", "with_changes"]
