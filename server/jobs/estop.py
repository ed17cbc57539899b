"""The e-stop's two parts that must never wait: the console's latch and the vent thread.

:class:`EStopLatch` is set in microseconds, from any thread, and only an operator's reset
clears it (a latch the firmware reports, e.g. its watchdog's, is taken over with its reason
and never cleared by the console on its own). :class:`Venter` writes the VENT line from the
caller's thread (``session.send_vent()``) and waits for its reply on a thread started for
that one call: not the worker (busy with the job), not a shared thread pool (that 50 clients
can exhaust), and never behind the database.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from datetime import datetime

from server.db.tables import utc_now

log = logging.getLogger(__name__)

NOT_LATCHED = "none"
ESTOP_REASON = "estop"  # the protocol's reason for a VENT request


@dataclass(frozen=True)
class LatchState:
    """Whether the console is latched, why (none, estop, watchdog, sensor) and since when."""

    latched: bool
    reason: str
    latched_at: datetime | None


class EStopLatch:
    """Thread-safe; ``is_set`` is what the guarded rig checks before every command."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self._lock = threading.Lock()
        self._state = LatchState(False, NOT_LATCHED, None)

    def is_set(self) -> bool:
        return self._event.is_set()

    def trip(self, reason: str) -> bool:
        """Latch with `reason` unless latched already (the first reason stays); True when
        this call latched it."""
        with self._lock:
            if self._state.latched:
                return False
            self._state = LatchState(True, reason, utc_now())
            self._event.set()
        return True

    def clear(self) -> None:
        """Only for an operator's reset, after the firmware cleared its latch."""
        with self._lock:
            self._state = LatchState(False, NOT_LATCHED, None)
            self._event.clear()

    def state(self) -> LatchState:
        with self._lock:
            return self._state


class Venter:
    """Sends the VENT line at once from the calling thread (``session.send_vent()``: it
    blocks on nothing), then waits for its reply on a fresh daemon thread per request; the
    future ends with the outcome.

    Written from the caller (the event loop, for the REST e-stop) because handing it to a
    thread first costs a round of the GIL, tens of ms on a loaded machine. A thread per
    press (not one shared thread) so that a second press never waits behind a first vent
    that is still waiting for its reply.
    """

    def __init__(self, send_vent: Callable[[], Callable[[], None]]) -> None:
        self._send_vent = send_vent

    def request(self) -> Future[None]:
        done: Future[None] = Future()
        done.set_running_or_notify_cancel()
        try:
            confirm = self._send_vent()
        except BaseException as e:  # e.g. the port is gone: nothing was sent
            self._failed(done, e)
            return done
        threading.Thread(target=self._run, args=(done, confirm), name="estop-vent",
                         daemon=True).start()
        return done

    def _run(self, done: Future[None], confirm: Callable[[], None]) -> None:
        try:
            confirm()
        except BaseException as e:
            self._failed(done, e)
        else:
            done.set_result(None)

    @staticmethod
    def _failed(done: Future[None], error: BaseException) -> None:
        """Handed to whoever waits; logged here in case nobody does."""
        log.error("VENT failed: %s: %s", type(error).__name__, error)
        done.set_exception(error)
