"""Today's RigSession (protocol version 1) seen through the session contract (server/rig.py).

Temporary, until the hardware side of the safety work (issue 10) is merged: it gives
hardware/session.py ``zero_targets``, ``reconnect``, ``take_fault_events`` and the version 2
fields of ``status()``. After that merge delete this module, its one use in server/app.py
(``open_console_rig``) and tests/server/test_rig_v1.py, whose test fails as soon as
RigSession has the contract, to say so.

What version 1 cannot report is what this process knows: `commanded_kpa` is the last target
sent through this adapter, `vented` whether its last command was the vent, `latch_reason`
"estop" whenever latched, `sensor_faults` 0; it recovers no faults and cannot reconnect.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from hardware.errors import DeviceConnectionError, EStopLatchedError
from hardware.session import RigConfig, RigSession, open_session
from server.rig import ConsoleRig, FaultEventView, RigStatusView

log = logging.getLogger(__name__)


class RigSessionV1:
    """Delegates everything to the wrapped session; adds what the contract has beyond it."""

    def __init__(self, session: RigSession) -> None:
        self._session = session
        self._commanded = (0.0,) * session.n_inputs
        self._vented = False

    def __getattr__(self, name: str) -> Any:
        return getattr(self._session, name)

    def set_pressures_kpa(self, targets_kpa: np.ndarray | list[float]) -> None:
        self._session.set_pressures_kpa(targets_kpa)
        self._commanded = tuple(float(p) for p in np.asarray(targets_kpa, dtype=float).ravel())
        self._vented = False

    def vent(self) -> None:
        self._session.vent()
        self._commanded = (0.0,) * self._session.n_inputs
        self._vented = True

    def zero_targets(self) -> None:
        try:
            self.set_pressures_kpa(np.zeros(self._session.n_inputs))
        except EStopLatchedError:
            log.info("zero targets skipped: latched, the chambers are vented")
            return
        log.info("targets zeroed")

    def reconnect(self) -> None:
        raise DeviceConnectionError("this build's rig session (protocol 1) cannot reconnect; "
                                    "restart the console")

    def take_fault_events(self) -> list[FaultEventView]:
        return []

    def status(self) -> RigStatusView:
        s = self._session.status()
        return RigStatusView(
            connected=s.connected, pressures_kpa=tuple(s.pressures_kpa),
            commanded_kpa=self._commanded, stage_mm=s.stage_mm,
            estop_latched=s.estop_latched, latch_reason="estop" if s.estop_latched else "none",
            vented=self._vented or s.estop_latched, sensor_faults=0, time_s=s.time_s,
            last_pose=s.last_pose)


def open_session_v1(config: RigConfig) -> ConsoleRig:
    """`hardware.session.open_session` behind the adapter (the app's default opener)."""
    return RigSessionV1(open_session(config))
