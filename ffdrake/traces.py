"""Traces of a run: signals x time with names, saved to and loaded from .npz."""

from __future__ import annotations

import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ffdrake.errors import UsageError
from ffdrake.layouts import TARGET_STATE, Layout, plant_state, plant_state_with_target

_GIVE = "give an .npz written by `ffdrake run` or `ffdrake reproduce` (Traces.save)."
_META = ("t", "state", "state_names", "X_WT", "model_sdf", "ee_frame", "controller", "stop_reason", "t_stop")
_OPTIONAL = ("target_sdf", "grasp_frame", "scenario_yaml", "model_options")  # older traces load without them


@dataclass
class Traces:
    """A run's record. Every array is time first (one row per sample of `t`).

    Args:
        t: sample times [s] (the loggers' publish times: evenly spaced, plus the last one).
        state: the plant state per sample in Drake's order (`state_names`), so anything can be recomputed.
        X_WT: the 4x4 target pose in the world. model_sdf: the SDF text simulated. ee_frame: its EE frame name.
        controller: "decoupling" or "pd". stop_reason: why the run ended ("duration reached", "left Q ...", ...).
        t_stop: when it ended [s]. signals: the logged signals by name, as ffdrake.layouts.traced_signals declares
            them (their sizes, and the truth signals' units in layouts.truth).
        target_sdf: the target's SDF text ("" without a tumbling target); grasp_frame: its grasp frame's name. With
            a target, `state` is the state of a plant holding the robot and then the target (Drake's order, robot
            first: load model_sdf, then target_sdf, into one plant); `robot_state` is the robot's part.
        scenario_yaml: the scenario as run, every field (pydrake's yaml_dump_typed; "" in older traces).
        model_options: how model_sdf is added to a plant (plant.ModelOptions.to_json: its packages and the world
            weld; "" = the defaults).
    """

    t: np.ndarray
    state: np.ndarray
    state_names: list[str]
    X_WT: np.ndarray
    model_sdf: str
    ee_frame: str
    controller: str
    stop_reason: str
    t_stop: float
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    target_sdf: str = ""
    grasp_frame: str = ""
    scenario_yaml: str = ""
    model_options: str = ""

    def _with_target(self) -> Layout:
        """The layout of `state` with a target (layouts.plant_state_with_target), its n read from the width."""
        n = (self.state.shape[1] - plant_state(0).size - TARGET_STATE.size) // 2
        return plant_state_with_target(n)

    @property
    def robot_state(self) -> np.ndarray:
        """The robot's state per sample (its positions and velocities of `state`, without the target's)."""
        if not self.target_sdf:
            return self.state
        at = self._with_target()
        return np.hstack([self.state[:, at.span("base_quaternion", "q")],
                          self.state[:, at.span("base_angular_velocity", "qdot")]])

    @property
    def target_state(self) -> np.ndarray:
        """The target's Drake state per sample, [quat_WB; p_WBo; w_WB_W; v_WBo_W] (13); empty without a target."""
        if not self.target_sdf:
            return np.zeros((len(self.t), 0))
        at = self._with_target()
        return np.hstack([self.state[:, at.span("target_quaternion", "target_position")],
                          self.state[:, at.span("target_angular_velocity", "target_linear_velocity")]])

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    def save(self, path: str | Path) -> Path:
        """Write an .npz: the fields under their names and each signal under its own name."""
        path = Path(path)
        clash = set(self.signals) & set(_META + _OPTIONAL)
        if clash:
            raise ValueError(f"signal names {sorted(clash)} clash with trace fields.")
        np.savez_compressed(
            path, t=self.t, state=self.state, state_names=np.array(self.state_names), X_WT=self.X_WT,
            model_sdf=np.array(self.model_sdf), ee_frame=np.array(self.ee_frame),
            controller=np.array(self.controller), stop_reason=np.array(self.stop_reason),
            t_stop=np.array(self.t_stop), target_sdf=np.array(self.target_sdf),
            grasp_frame=np.array(self.grasp_frame), scenario_yaml=np.array(self.scenario_yaml),
            model_options=np.array(self.model_options), **self.signals)
        return path

    @staticmethod
    def load(path: str | Path) -> Traces:
        """Read an .npz written by `save`. A path that is not one raises UsageError (the message starts with it)."""
        path = Path(path)
        if not path.is_file():
            raise UsageError(f"{path} {'is a folder' if path.is_dir() else 'does not exist'}; {_GIVE}")
        if not zipfile.is_zipfile(path):
            raise UsageError(f"{path} is not an .npz archive; {_GIVE}")
        try:
            with np.load(path, allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
        except (OSError, EOFError, ValueError, zipfile.BadZipFile) as exc:  # a damaged archive or a member not ours
            raise UsageError(f"{path} cannot be read ({exc}); {_GIVE}") from None
        missing = [k for k in _META if k not in d]
        if missing:
            raise UsageError(f"{path} is an .npz but not traces written by ffdrake (no {', '.join(missing)}); {_GIVE}")
        return Traces(
            t=d.pop("t"), state=d.pop("state"), state_names=[str(s) for s in d.pop("state_names")],
            X_WT=d.pop("X_WT"), model_sdf=str(d.pop("model_sdf")), ee_frame=str(d.pop("ee_frame")),
            controller=str(d.pop("controller")), stop_reason=str(d.pop("stop_reason")),
            t_stop=float(d.pop("t_stop")), target_sdf=str(d.pop("target_sdf", "")),
            grasp_frame=str(d.pop("grasp_frame", "")), scenario_yaml=str(d.pop("scenario_yaml", "")),
            model_options=str(d.pop("model_options", "")), signals=d)

    def at(self, t: float) -> dict[str, np.ndarray]:
        """The signals at the last sample not after t."""
        k = int(np.searchsorted(self.t, t, side="right")) - 1
        if k < 0:
            raise ValueError(f"no sample at or before t = {t} s (traces start at {self.t[0]} s).")
        return {name: x[k] for name, x in self.signals.items()}
