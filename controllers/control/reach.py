"""Where a model can take the tip: one workspace per model, in the model frame.

The workspace is sampled once from the model's rest state, the vented pose each trial of
its training data starts from (collection rests vented before every trial), so it does not
depend on where the tip happens to be when someone asks. :class:`ModelReach` bundles it
with the model frame and answers in world coordinates, for a stage at a given position: is
a target reachable, where is the outline, which stage offset does a target need. The
server keeps one per model (``ModelRegistry.reach``) and its controller uses the same
workspace object, so what is drawn, what the API accepts and what the controller plans
agree.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from controllers.control.controller import Controller
from controllers.control.frame import StageFrame, training_stage_mm
from controllers.control.stage_offset import StageOffset, stage_offset_for
from controllers.control.target import Target
from controllers.control.workspace import Workspace
from hardware.dataset import Dataset
from hardware.errors import UnreachableTargetError


def rest_state_of(dataset: Dataset, state_columns: Sequence[str], frame: StageFrame
                  ) -> np.ndarray:
    """The median over trials of each trial's first sample, in the model frame."""
    data = dataset.with_states(tuple(state_columns))
    trials = data.trials
    first = np.array([int(np.flatnonzero(trials == t)[0]) for t in data.trial_ids()])
    states = data.states[first]
    if data.state_columns[0] == "x_mm" and "stage_mm" in data.columns:
        states = frame.states_to_model(states, data.column("stage_mm")[first])
    return np.median(states, axis=0)


@dataclass(frozen=True)
class ModelReach:
    """A model's workspace (model frame), its frame and the rest state it was sampled from."""

    workspace: Workspace
    frame: StageFrame
    rest_state: np.ndarray

    @classmethod
    def of(cls, controller: Controller, dataset: Dataset,
           state_columns: Sequence[str]) -> ModelReach:
        """Sample `controller`'s workspace from the rest state of its training `dataset`
        (and build what else it needs once, e.g. the MPC's QP)."""
        frame = StageFrame(training_stage_mm(dataset))
        rest = rest_state_of(dataset, state_columns, frame)
        controller.prepare(rest)
        return cls(controller.workspace(rest), frame, rest)

    def outline_mm(self, stage_mm: float) -> np.ndarray:
        """The closed outline (P, 2) of reachable tip positions, world frame."""
        return self.frame.points_to_world(self.workspace.outline(), stage_mm)

    def check(self, target: Target, stage_mm: float, offset_mm: float = 0.0) -> None:
        """UnreachableTargetError (world frame, with the nearest point) unless the tip can
        reach `target` with the stage at `stage_mm` and then moved by `offset_mm`.

        The rule is the controller's own (Workspace.check: within its tolerance)."""
        shift = self.frame.shift_mm(stage_mm) + float(offset_mm)
        where = self.workspace.locate(target.position_mm - np.array([shift, 0.0]))
        if where.distance > self.workspace.tolerance_mm:
            nearest = (round(float(where.point[0]) + shift, 2), round(float(where.point[1]), 2))
            raise UnreachableTargetError(
                f"target ({target.x_mm:.2f}, {target.y_mm:.2f}) mm is {where.distance:.1f} mm "
                f"outside the model's reachable workspace with the stage at "
                f"{stage_mm + offset_mm:.1f} mm; the nearest reachable point is "
                f"({nearest[0]:.2f}, {nearest[1]:.2f}) mm", nearest=nearest)

    def propose_offset(self, target: Target, stage_mm: float,
                       stage_limits_mm: tuple[float, float]) -> StageOffset:
        """The shared stage-offset rule for a world target with the stage at `stage_mm`;
        the aim is in the world frame (before the stage moves)."""
        limits = (stage_limits_mm[0] - stage_mm, stage_limits_mm[1] - stage_mm)
        model_target = self.frame.target_to_model(target, stage_mm)
        try:
            found = stage_offset_for(model_target, self.workspace, limits)
        except UnreachableTargetError as e:
            shift = self.frame.shift_mm(stage_mm)
            nearest = (round(e.nearest[0] + shift, 2), e.nearest[1])
            raise UnreachableTargetError(
                f"target ({target.x_mm:.2f}, {target.y_mm:.2f}) mm: no stage move within "
                f"{stage_limits_mm[0]:.1f} to {stage_limits_mm[1]:.1f} mm brings it into the "
                f"model's reachable workspace; the nearest reachable point is "
                f"({nearest[0]:.2f}, {nearest[1]:.2f}) mm", nearest=nearest) from e
        return StageOffset(found.offset_mm, self.frame.target_to_world(found.aim, stage_mm),
                           found.retargeted)
