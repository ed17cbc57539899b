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

    def shifted_x(self, dx_mm: float) -> Target:
        """The same target moved dx_mm along the insertion axis (Exp 2's intermediate pose)."""
        return Target(self.x_mm + dx_mm, self.y_mm, self.theta_deg)

    def position_error_mm(self, pose: Pose) -> float:
        return math.hypot(pose.x_mm - self.x_mm, pose.y_mm - self.y_mm)

    def orientation_error_deg(self, pose: Pose) -> float | None:
        """|theta - theta_target| (no wrapping: headings stay in (-90, 90)); None for a position."""
        return None if self.theta_deg is None else abs(pose.theta_deg - self.theta_deg)

    def as_dict(self) -> dict[str, float | None]:
        return {"x_mm": self.x_mm, "y_mm": self.y_mm, "theta_deg": self.theta_deg}

    @classmethod
    def from_pose(cls, pose: Pose, with_orientation: bool = True) -> Target:
        return cls(pose.x_mm, pose.y_mm, pose.theta_deg if with_orientation else None)
