"""When is the tip stable? When its pose stays put over a time window.

The paper measures the final pose "after the robot reaches a stable state"; creep in a
pneumatic catheter lasts seconds, so the final pose is taken only once every pose seen over
the last ``window_s`` lies within the thresholds of the newest one.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from hardware.errors import ConfigError
from hardware.pose import Pose

DEFAULT_WINDOW_S = 3.0
DEFAULT_POSITION_TOL_MM = 0.3
DEFAULT_ORIENTATION_TOL_DEG = 1.0


@dataclass
class StableDetector:
    """Feed (time, pose) samples in time order; ``add`` returns True once the tip is stable.

    ``stable_since_s`` is then the start of the window that proved it: the time at which
    the tip came to rest, to within the thresholds.
    """

    window_s: float = DEFAULT_WINDOW_S
    position_tol_mm: float = DEFAULT_POSITION_TOL_MM
    orientation_tol_deg: float = DEFAULT_ORIENTATION_TOL_DEG
    _samples: deque[tuple[float, Pose]] = field(default_factory=deque, init=False, repr=False)
    stable_since_s: float | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        for name in ("window_s", "position_tol_mm", "orientation_tol_deg"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0:
                raise ConfigError(f"StableDetector {name} must be positive, got {value}")

    def add(self, time_s: float, pose: Pose) -> bool:
        if self._samples and time_s < self._samples[-1][0]:
            raise ConfigError(f"samples must come in time order: {time_s} s after "
                              f"{self._samples[-1][0]} s")
        self._samples.append((time_s, pose))
        # keep the newest sample at or before the window's start, and everything after it
        while len(self._samples) > 1 and self._samples[1][0] <= time_s - self.window_s:
            self._samples.popleft()
        start_s = self._samples[0][0]
        covered = time_s - start_s >= self.window_s - 1e-9
        still = all(
            p.position_error_mm(pose) <= self.position_tol_mm
            and p.orientation_error_deg(pose) <= self.orientation_tol_deg
            for _, p in self._samples
        )
        self.stable_since_s = start_s if covered and still else None
        return self.stable_since_s is not None
