"""The rig session as the server uses it: the session contract of protocol version 2.

``hardware.session.RigSession`` implements it once the hardware side of the safety work is
merged; tests use tests/server/server_fakes.FakeSession, and until the merge
:mod:`server.rig_v1` adapts today's session. The server calls nothing else on a session:
the worker (server/jobs/worker.py) calls ``claim``, ``status``, ``zero_targets``,
``reconnect``, ``take_fault_events``, ``reset_estop`` and ``backbone_mm``; the e-stop's vent
thread calls ``vent``; jobs command the rig through server.guard.GuardedRig.
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from hardware.limits import SafetyLimits
from hardware.pose import Pose


@dataclass(frozen=True)
class RigStatusView:
    """The fields of ``RigSession.status()`` the server reads (hardware.session.RigStatus
    has them all); the protocol-1 adapter and the tests' fake session build this one.

    `latch_reason` is none, estop, watchdog or sensor; `sensor_faults` a bit mask (bit i:
    chamber i+1's sensor failed its last read).
    """

    connected: bool
    pressures_kpa: tuple[float, ...]
    commanded_kpa: tuple[float, ...]
    stage_mm: float
    estop_latched: bool
    latch_reason: str
    vented: bool
    sensor_faults: int
    time_s: float
    last_pose: Pose | None


class FaultEventView(Protocol):
    """One fault the driver recovered: kind timeout, garbled, reconnect or camera."""

    kind: str
    message: str
    time_s: float


class ConsoleRig(Protocol):
    """What the console needs of a rig session."""

    limits: SafetyLimits

    @property
    def n_inputs(self) -> int: ...
    @property
    def is_simulated(self) -> bool: ...
    def claim(self, owner: str) -> AbstractContextManager[Any]: ...
    def vent(self) -> None:
        """Immediate, from any thread: VENT goes to the transport at once."""
    def reset_estop(self) -> None: ...
    def zero_targets(self) -> None:
        """PSET 0 for every chamber unless latched; the normal end of every job."""
    def reconnect(self) -> None: ...
    def take_fault_events(self) -> list[FaultEventView]: ...
    def status(self) -> RigStatusView: ...
    def set_pressures_kpa(self, targets_kpa: np.ndarray | list[float]) -> None: ...
    def read_pressures_kpa(self) -> np.ndarray: ...
    def move_stage_mm(self, position_mm: float) -> None: ...
    def home_stage(self) -> None: ...
    def stage_mm(self) -> float: ...
    def measure_pose(self) -> Pose: ...
    def wait_s(self, dt_s: float) -> None: ...
    def now_s(self) -> float: ...
    def backbone_mm(self) -> np.ndarray | None: ...
    def provenance(self) -> dict: ...
    def close(self) -> None: ...
