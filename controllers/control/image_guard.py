"""How a trial uses its images: at rest, or while moving with a guard (beyond the paper).

docs/control.md ("Images at rest, and the image guard") states the criteria and the bound
against the open-loop twin; the planner (``run_open_loop_trial``) carries them out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.control.controller import Plan
from controllers.control.target import Target
from hardware.errors import ConfigError


@dataclass(frozen=True)
class ImageGuard:
    """How a trial checks its images' corrections, at rest or while moving (beyond the paper).

    The correction assumes (1) that the model's error is a slowly varying offset, so each
    image's estimate d_i = y_i - x_sim_i is about the last one, and (2) that the controller
    can put its model at the corrected aim. Both can be checked online, with what the
    controller knows at image i:

    * ``max_plan_miss_mm``: the re-plan's own predicted final position misses its
      (corrected) aim by more than this: the controller cannot place its model where the
      correction needs it, so moving the aim moves the plant unpredictably;
    * ``growth``: at image i >= 2, ``|d_i| > growth |d_{i-1}| + floor_mm`` (positions, mm):
      the estimates grow instead of settling.

    When either fires, the re-plan is dropped and no more images are taken: the chambers are
    vented, the tip waits at rest until stable, and the first, open-loop plan runs again from
    its start. The attempt then ends as its open-loop twin would (the same plan from rest),
    whatever the corrections did before: following the first plan from where they left the
    pressures instead ended up to 3.4 mm worse than the twin, the hysteresis branch of the
    corrections' path (docs/results.md). None switches a criterion off.

    ``at_rest`` images the settled tip instead, which checks the corrections by their
    outcome rather than by a sign of trouble: the first plan runs to its end and the tip
    settles; each image (k of them) measures the settled pose, and its correction is a
    re-plan of the whole horizon to the aim less that image's offset, after which the tip
    settles again. The first image measures exactly what the open-loop twin ends at; when
    the last correction has settled, the pose every attempt measures at its end decides: an
    error above the first image's means the corrections made it worse, and the attempt is
    restored as above (vent, rest, the first plan again). So an attempt ends at most the
    rig's repeatability worse than its twin, whatever the model (docs/control.md).
    """

    max_plan_miss_mm: float | None = None
    growth: float | None = None
    floor_mm: float = 0.5
    at_rest: bool = False

    def __post_init__(self) -> None:
        for name in ("max_plan_miss_mm", "growth"):
            value = getattr(self, name)
            if value is not None and (not np.isfinite(value) or value <= 0):
                raise ConfigError(f"the image guard's {name} must be positive, got {value}")
        if not np.isfinite(self.floor_mm) or self.floor_mm < 0:
            raise ConfigError(f"the image guard's floor must be >= 0 mm, got {self.floor_mm}")
        if self.at_rest and (self.max_plan_miss_mm is not None or self.growth is not None):
            raise ConfigError("images at rest are checked by their outcome; the plan-miss "
                              "and growth criteria belong to images taken while moving")

    @property
    def active(self) -> bool:
        return self.max_plan_miss_mm is not None or self.growth is not None or self.at_rest

    def estimates_grew(self, estimates: list[np.ndarray]) -> bool:
        """Whether the newest estimate grew beyond the one before (two images at least)."""
        if self.growth is None or len(estimates) < 2:
            return False
        new, old = (float(np.linalg.norm(d[:2])) for d in estimates[-1:-3:-1])
        return new > self.growth * old + self.floor_mm

    def plan_misses(self, replan: Plan, aim: Target) -> bool:
        """Whether the re-plan's predicted end misses its aim by more than allowed."""
        if self.max_plan_miss_mm is None:
            return False
        end = replan.predicted_states[-1][:2]
        return float(np.linalg.norm(end - aim.position_mm)) > self.max_plan_miss_mm


NO_GUARD = ImageGuard()
PLAN_MISS_GUARD = ImageGuard(max_plan_miss_mm=2.0)
"""The guard on the re-plan's miss of its aim (docs/control.md: the criterion and its bound)."""
REST_GUARD = ImageGuard(at_rest=True)
"""Images of the settled tip, each correction kept only if the end measures no worse than
the open loop (docs/control.md)."""
DEFAULT_GUARD = REST_GUARD
"""How every trial uses its images unless told otherwise: at rest, since on the selection
seeds (10, 11; five methods, k = 2) they beat the images while moving for every model (NNKM
0.11 against 0.24 to 0.28 mm) and no attempt ended more than 0.15 mm worse than its
open-loop twin, where images while moving, guarded or not, left attempts up to 8 mm worse
(docs/results.md)."""
