"""The one choke point between a running job and the rig session.

Every command a job sends goes through :class:`GuardedRig`: it refuses to command once the
e-stop is latched or the job is cancelled (whatever the job's own code does), it records
when the job's first pressure command left (the speed goal: submit -> first command), and it
keeps the rig snapshot that health checks and the live stream read, so that nobody but the
worker thread has to talk to the hardware.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np

from hardware.errors import EStopLatchedError
from hardware.pose import Pose
from hardware.session import RigStatus
from server.errors import JobCancelledError
from server.rig import ConsoleRig

log = logging.getLogger(__name__)


class Latched(Protocol):
    """The console's e-stop latch as the guard sees it (server.jobs.estop.EStopLatch)."""

    def is_set(self) -> bool: ...


@dataclass(frozen=True)
class RigSnapshot:
    """What the rig last reported.

    `commanded_kpa` is the firmware's accepted targets (from STATUS when idle, the last
    target sent during a job); `vented` says the vent valves are open; `latch_reason` is
    the firmware's (none, estop, watchdog, sensor); `sensor_faults` is its bit mask of
    chambers whose pressure sensor failed its last read; `camera_available` says the rig
    has a camera whose last read did not find it gone.
    """

    connected: bool
    pressures_kpa: tuple[float, ...]
    commanded_kpa: tuple[float, ...]
    stage_mm: float
    estop_latched: bool
    time_s: float
    last_pose: Pose | None
    backbone_mm: np.ndarray | None = None
    vented: bool = False
    latch_reason: str = "none"
    sensor_faults: int = 0
    camera_available: bool = False


class SnapshotHolder:
    """A thread-safe holder of the latest RigSnapshot; `version` counts its updates (what
    is built from a snapshot is current while the version is)."""

    def __init__(self, n_inputs: int) -> None:
        self._lock = threading.Lock()
        zeros = (0.0,) * n_inputs
        self._snapshot = RigSnapshot(False, zeros, zeros, 0.0, False, 0.0, None, None)
        self.version = 0

    def get(self) -> RigSnapshot:
        with self._lock:
            return self._snapshot

    def update(self, **fields: Any) -> None:
        with self._lock:
            self._snapshot = replace(self._snapshot, **fields)
            self.version += 1

    def record_status(self, status: RigStatus, backbone_mm: np.ndarray | None) -> None:
        """Take over a RigStatus of the session contract (see server/rig.py)."""
        self.update(connected=status.connected, pressures_kpa=_floats(status.pressures_kpa),
                    commanded_kpa=_floats(status.commanded_kpa), stage_mm=status.stage_mm,
                    estop_latched=status.estop_latched, time_s=status.time_s,
                    last_pose=status.last_pose, backbone_mm=backbone_mm,
                    vented=bool(status.vented), latch_reason=str(status.latch_reason),
                    sensor_faults=int(status.sensor_faults),
                    camera_available=bool(status.camera_available))


def _floats(values: Any) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(values, dtype=float).ravel())


class GuardedRig:
    """A RigSession as one job sees it. Reads pass through; commands are checked first."""

    def __init__(
        self,
        rig: ConsoleRig,
        latched: Latched,
        cancel: threading.Event,
        snapshot: SnapshotHolder,
    ) -> None:
        self._rig = rig
        self._latched = latched
        self._cancel = cancel
        self._snapshot = snapshot
        self.first_command_monotonic: float | None = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self._rig, name)

    def _check(self) -> None:
        if self._latched.is_set():
            raise EStopLatchedError("the e-stop is latched: no command is sent")
        if self._cancel.is_set():
            raise JobCancelledError("the job was cancelled")

    def set_pressures_kpa(self, targets_kpa: np.ndarray | list[float]) -> None:
        self._check()
        self._rig.set_pressures_kpa(targets_kpa)
        if self.first_command_monotonic is None:
            self.first_command_monotonic = time.monotonic()
        self._snapshot.update(commanded_kpa=_floats(targets_kpa), vented=False)

    def move_stage_mm(self, position_mm: float) -> None:
        self._check()
        self._rig.move_stage_mm(position_mm)

    def home_stage(self) -> None:
        self._check()
        self._rig.home_stage()

    def measure_pose(self) -> Pose:
        pose = self._rig.measure_pose()
        self._snapshot.update(last_pose=pose)
        return pose

    def read_pressures_kpa(self) -> np.ndarray:
        pressures = self._rig.read_pressures_kpa()
        self._snapshot.update(pressures_kpa=tuple(float(p) for p in pressures))
        return pressures

    def wait_s(self, dt_s: float) -> None:
        self._check()
        self._rig.wait_s(dt_s)
        self._snapshot.update(time_s=self._rig.now_s(), backbone_mm=self._rig.backbone_mm(),
                              stage_mm=self._rig.stage_mm())
