"""The model frame: where the tip would be had the stage sat where the training data were
recorded.

A model learns tip poses with the catheter's base wherever the stage was during collection
(``training_stage_mm``, the median of the dataset's ``stage_mm`` column; 0 mm when it has
none). The stage only translates the base along x, so converting is a shift of x by
``stage_mm - training_stage_mm``; y and the heading do not change. Everything a controller
sees (the measured start pose, the target, its workspace) must be in this frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.control.target import Target
from hardware.dataset import Dataset
from hardware.pose import Pose

STAGE_COLUMN = "stage_mm"


def training_stage_mm(dataset: Dataset) -> float:
    """Where the stage sat while `dataset` was recorded (median; 0 mm without a column)."""
    if STAGE_COLUMN not in dataset.columns:
        return 0.0
    return float(np.median(dataset.column(STAGE_COLUMN)))


@dataclass(frozen=True)
class StageFrame:
    """World <-> model frame for a model trained with the stage at ``training_stage_mm``."""

    training_stage_mm: float = 0.0

    def shift_mm(self, stage_mm: float) -> float:
        """How far the base sits along +x from where the training data were recorded."""
        return float(stage_mm) - self.training_stage_mm

    def target_to_model(self, target: Target, stage_mm: float) -> Target:
        return Target(target.x_mm - self.shift_mm(stage_mm), target.y_mm, target.theta_deg)

    def target_to_world(self, target: Target, stage_mm: float) -> Target:
        return Target(target.x_mm + self.shift_mm(stage_mm), target.y_mm, target.theta_deg)

    def pose_to_model(self, pose: Pose, stage_mm: float) -> Pose:
        return Pose(pose.x_mm - self.shift_mm(stage_mm), pose.y_mm, pose.theta_deg)

    def points_to_world(self, points_mm: np.ndarray, stage_mm: float) -> np.ndarray:
        """(P, 2+) model-frame points (x first) in the world frame."""
        out = np.array(points_mm, dtype=float)
        out[:, 0] += self.shift_mm(stage_mm)
        return out

    def states_to_model(self, states: np.ndarray, stage_mm: np.ndarray | float) -> np.ndarray:
        """(S, n) world-frame states (x first) with the stage at `stage_mm` (S,) or scalar."""
        out = np.array(states, dtype=float)
        out[:, 0] -= np.asarray(stage_mm, dtype=float) - self.training_stage_mm
        return out
