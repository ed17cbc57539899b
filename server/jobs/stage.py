"""Where every trial starts and ends: the stage at home.

A fresh firmware refuses MOVE until the stage has homed, and a trial needs the stage where
it knows it to convert poses into the model's frame. So the worker homes the stage when it
starts, and every job ends with the stage back home (unless the e-stop latched: then
nothing moves). The stage is therefore home whenever a trial starts, whatever ran or was
queued before it: the offset the API checked and the outline the scene draws, both taken
from home, are the ones the trial runs with. A trial that finds the stage elsewhere (after
an e-stop, or when homing at start-up was refused) homes it or returns it first.

Why home and not "carry the offset forward": a carried offset makes every offset relative
to whatever the last trial left, so a job queued behind a trial with an offset would be
checked against one stage position and run from another.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from hardware.errors import DeviceTimeoutError

log = logging.getLogger(__name__)

STAGE_MOVE_MAX_S = 60.0  # a move or homing longer than this, on the rig's clock, is a fault
AT_HOME_MM = 0.01  # closer than this counts as home (the bench's microstep is 0.0025 mm)


def wait_while_moving(rig: Any, period_s: float,
                      stop: Callable[[], bool] | None = None) -> None:
    """Wait in steps of `period_s` until the stage stands (or `stop()` says so)."""
    started = rig.now_s()
    while rig.stage_moving():
        if stop is not None and stop():
            return
        if rig.now_s() - started > STAGE_MOVE_MAX_S:
            raise DeviceTimeoutError(f"the stage still moves {STAGE_MOVE_MAX_S:.0f} s after "
                                     f"it was sent to {rig.stage_mm():.1f} mm")
        rig.wait_s(period_s)


class StageHome:
    """The stage's home as the worker knows it: found by homing, forgotten on a reconnect
    (the firmware may have restarted and lost it)."""

    def __init__(self, period_s: float) -> None:
        self.period_s = float(period_s)
        self.position_mm: float | None = None

    def home(self, rig: Any) -> float:
        """HOME, wait until it ends, and remember where the stage stands."""
        rig.home_stage()
        wait_while_moving(rig, self.period_s)
        self.position_mm = float(rig.stage_mm())
        log.info("stage homed at %.2f mm", self.position_mm)
        return self.position_mm

    def forget(self) -> None:
        self.position_mm = None

    def start_trial(self, rig: Any) -> float:
        """Bring the stage home before a trial (homing first if need be); where it stands."""
        if self.position_mm is None:
            return self.home(rig)
        self.return_home(rig)
        return float(rig.stage_mm())

    def return_home(self, rig: Any, stop: Callable[[], bool] | None = None) -> bool:
        """Move back home and wait, when home is known and the stage is not there; whether
        it moved."""
        if self.position_mm is None or abs(rig.stage_mm() - self.position_mm) <= AT_HOME_MM:
            return False
        rig.move_stage_mm(self.position_mm)
        wait_while_moving(rig, self.period_s, stop)
        return True
