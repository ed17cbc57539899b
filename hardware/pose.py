"""Tip poses in the world frame.

World frame (overhead camera, table plane): x_mm runs along the insertion axis (the linear
stage's axis, straight catheter pointing +x), y_mm is lateral (the wide direction of the
bending workspace). theta_deg is the tip tangent angle from +x, counter-clockwise, in
(-180, 180]; the catheter's own workspace keeps it far from the wrap (about -60 to +40 deg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hardware.errors import ConsoleError

STATE_NAMES: tuple[str, str, str] = ("x_mm", "y_mm", "theta_deg")


@dataclass(frozen=True, slots=True)
class Pose:
    """A planar tip pose: position in mm and orientation in degrees."""

    x_mm: float
    y_mm: float
    theta_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in STATE_NAMES:
            value = getattr(self, name)
            if not math.isfinite(value):
                raise PoseValueError(f"pose field {name} is not finite: {value!r}")

    def as_array(self, n_state: int = 3) -> np.ndarray:
        """The first `n_state` components (2: position only, 3: full pose)."""
        if n_state not in (2, 3):
            raise PoseValueError(f"a pose has 2 or 3 state components, not {n_state}")
        return np.array([self.x_mm, self.y_mm, self.theta_deg][:n_state], dtype=float)

    @classmethod
    def from_array(cls, values: np.ndarray | list[float]) -> Pose:
        """Build from (x, y) or (x, y, theta); a 2-vector gets theta 0."""
        arr = np.asarray(values, dtype=float).ravel()
        if arr.size not in (2, 3):
            raise PoseValueError(f"expected 2 or 3 values, got {arr.size}")
        return cls(*map(float, arr))

    def position_error_mm(self, other: Pose) -> float:
        return math.hypot(self.x_mm - other.x_mm, self.y_mm - other.y_mm)

    def orientation_error_deg(self, other: Pose) -> float:
        return abs(angle_difference_deg(self.theta_deg, other.theta_deg))


def angle_difference_deg(a_deg: float, b_deg: float) -> float:
    """a - b wrapped into [-180, 180), so headings either side of the wrap compare correctly."""
    return (a_deg - b_deg + 180.0) % 360.0 - 180.0


class PoseValueError(ConsoleError, ValueError):
    """A pose component is NaN, infinite or of the wrong dimension."""
