"""What a plan aims at: a tip position, or a full tip pose, in the world frame (mm, deg)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hardware.errors import ConfigError
from hardware.pose import Pose


@dataclass(frozen=True, slots=True)
class Target:
    """A tip position (theta_deg None) or pose; x along the insertion axis, y lateral."""

    x_mm: float
    y_mm: float
    theta_deg: float | None = None

    def __post_init__(self) -> None:
        values = (self.x_mm, self.y_mm) + (() if self.theta_deg is None else (self.theta_deg,))
        if not all(math.isfinite(v) for v in values):
            raise ConfigError(f"target components must be finite, got {values}")

    @property
    def is_pose(self) -> bool:
        return self.theta_deg is not None

    @property
    def position_mm(self) -> np.ndarray:
        return np.array([self.x_mm, self.y_mm])

    def position_error_mm(self, pose: Pose) -> float:
        return pose.position_error_mm(Pose(self.x_mm, self.y_mm))

    def orientation_error_deg(self, pose: Pose) -> float | None:
        """|theta - theta_target| (wrapped, as Pose does); None for a position target."""
        if self.theta_deg is None:
            return None
        return pose.orientation_error_deg(Pose(self.x_mm, self.y_mm, self.theta_deg))

    def as_dict(self) -> dict[str, float | None]:
        return {"x_mm": self.x_mm, "y_mm": self.y_mm, "theta_deg": self.theta_deg}

