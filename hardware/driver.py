"""The rig's serial driver: the command vocabulary on top of a line link.

Every public call is one exchange (or, for TICK, a few) of the protocol in docs/protocol.md:
frame a request with the next sequence number, write it, and wait for the reply with that
sequence number. Replies with another number are stale (answers to an earlier, timed out
attempt) and are dropped. A timeout or a garbled reply re-sends the *same* line, so the
firmware, which remembers its last request, answers a repeat from memory instead of acting
twice. A lost port is reopened once. Safety limits are checked here before a byte is sent;
the firmware checks them again on its side, and `open` refuses host limits wider than the
firmware's.

Exchanges are serialised by the exchange lock, except VENT: `vent` writes its line at once
from the calling thread (hardware.link routes its reply back by seq), so an e-stop never waits
behind a TICK, a retry or a slow reply. While the driver is open a keepalive thread sends
STATUS whenever the link has been idle for a quarter of the firmware's watchdog time.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from hardware.errors import (
    ConfigError,
    ConsoleError,
    DeviceConnectionError,
    DeviceError,
    DeviceTimeoutError,
    EStopLatchedError,
    FirmwareRestartedError,
    ProtocolError,
    SafetyLimitError,
    SensorFaultError,
    StageBusyError,
    StageNotHomedError,
)
from hardware.limits import SafetyLimits
from hardware.link import Link, UnreadableRequestError
from hardware.protocol import (
    KPA_DECIMALS,
    MAX_TICK_MS,
    MM_DECIMALS,
    PROTOCOL_VERSION,
    CommandArgumentError,
    ErrorCode,
    FirmwareInfo,
    FirmwareLimits,
    FirmwareStatus,
    Reply,
    Request,
    StageState,
    Verb,
    format_number,
    format_values,
    parse_values,
)
from hardware.transport import SerialTransport, Transport

log = logging.getLogger(__name__)

BOOT_WAIT_S = 2.5
"""How long open() and a reconnect wait for the first reply: an Uno reboots when its port opens."""

FaultKind = Literal["timeout", "garbled", "reconnect", "camera"]


@dataclass(frozen=True, slots=True)
class FaultEvent:
    """A fault that was recovered (a retried exchange or frame, a reopened port): `time_s` on
    the session's clock."""

    kind: FaultKind
    message: str
    time_s: float


class FirmwareError(DeviceError):
    """The firmware failed internally or does not know a command (a firmware/driver mismatch)."""


_ERROR_TYPES: dict[ErrorCode, type[ConsoleError]] = {
    ErrorCode.CHECKSUM: UnreadableRequestError,
    ErrorCode.MALFORMED: UnreadableRequestError,
    ErrorCode.UNKNOWN_COMMAND: FirmwareError,
    ErrorCode.BAD_ARGUMENT: CommandArgumentError,
    ErrorCode.LIMIT_EXCEEDED: SafetyLimitError,
    ErrorCode.ESTOP_LATCHED: EStopLatchedError,
    ErrorCode.BUSY: StageBusyError,
    ErrorCode.NOT_HOMED: StageNotHomedError,
    ErrorCode.INTERNAL: FirmwareError,
    ErrorCode.SENSOR_FAULT: SensorFaultError,
}


def error_for_reply(verb: str, reply: Reply) -> ConsoleError:
    """The typed exception for an ERR reply, carrying the firmware's own message."""
    code = reply.code if reply.code is not None else ErrorCode.INTERNAL
    return _ERROR_TYPES[code](f"firmware refused {verb} ({code.name}): {reply.message}")


def limits_outside_firmware(host: SafetyLimits, firmware: FirmwareLimits) -> list[str]:
    """Each way the host's limits reach beyond the firmware's hard limits (empty: inside)."""
    problems = []
    for name, low in (("min_pressure_kpa", True), ("max_pressure_kpa", False),
                      ("stage_min_mm", True), ("stage_max_mm", False)):
        mine, theirs = getattr(host, name), getattr(firmware, name)
        if (mine < theirs) if low else (mine > theirs):
            problems.append(f"{name} {mine} is {'below' if low else 'above'} the firmware's "
                            f"{theirs}")
    return problems


class RigDriver:
    """Pumps and stage of the rig behind one serial port (device path or pyserial URL).

    `timeout_s` bounds each attempt; `retries` is how many times a timed-out or garbled
    exchange is re-sent before DeviceTimeoutError or ProtocolError. `transport` replaces the
    serial port (tests replay an exchange through it, or wrap it to inject faults). Threads
    may share a driver. `on_fault(kind, message)` hears every recovered fault.
    """

    def __init__(
        self,
        port: str,
        limits: SafetyLimits,
        baudrate: int = 115200,
        timeout_s: float = 0.5,
        retries: int = 2,
        *,
        transport: Transport | None = None,
        on_fault: Callable[[FaultKind, str], None] | None = None,
    ) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0.0):
            raise ConfigError(f"timeout_s must be a positive number of seconds, got {timeout_s}")
        if retries < 0:
            raise ConfigError(f"retries must be >= 0, got {retries}")
        self.port = port
        self.limits = limits
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.on_fault = on_fault
        self._transport = transport if transport is not None else SerialTransport(port, baudrate)
        self._link = Link(self._transport, port)
        self._lock = threading.RLock()  # the exchange lock
        self._info: FirmwareInfo | None = None
        self._firmware_limits: FirmwareLimits | None = None
        self._clock_s: float | None = None  # the firmware clock last reported
        self._restart: FirmwareRestartedError | None = None  # noticed by the keepalive
        self._keepalive: threading.Thread | None = None
        self._keepalive_stop = threading.Event()

    # ----------------------------------------------------------------- lifetime
    @property
    def is_open(self) -> bool:
        return self._info is not None

    def open(self) -> None:
        """Open the port, check the firmware's protocol (VERSION) and that the host's limits
        lie inside the firmware's (LIMITS), then start the keepalive."""
        self._stop_keepalive()
        with self._lock:
            self._transport.open()
            self._transport.discard_input()
            try:
                words = self._exchange(Verb.VERSION, (), wait_s=max(self.timeout_s, BOOT_WAIT_S))
                if len(words) >= 2 and words[1].isdigit() and int(words[1]) != PROTOCOL_VERSION:
                    raise FirmwareError(f"{self.port}: firmware {words[0]} speaks protocol "
                                        f"{words[1]}, this driver {PROTOCOL_VERSION}")
                self._info = FirmwareInfo.from_words(words)
                limits = FirmwareLimits.from_words(self._exchange(Verb.LIMITS))
                problems = limits_outside_firmware(self.limits, limits)
                if problems:
                    raise SafetyLimitError(f"{self.port}: the host's safety limits reach beyond "
                                           f"the firmware's hard limits: {'; '.join(problems)}")
            except ConsoleError:
                self._info = None
                self._transport.close()
                raise
            self._firmware_limits = limits
            self._clock_s, self._restart = None, None
            log.info("%s: firmware %s, %d chambers, watchdog %d ms", self.port,
                     self._info.firmware_id, self._info.n_chambers, self._info.watchdog_ms)
        self._start_keepalive()

    def close(self) -> None:
        """Stop the keepalive and release the port (the firmware keeps its state). Safe to
        call twice."""
        self._stop_keepalive()
        with self._lock:
            self._info = None
            self._transport.close()

    def __enter__(self) -> RigDriver:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def n_chambers(self) -> int:
        return self._require_open().n_chambers

    @property
    def watchdog_ms(self) -> int:
        """The firmware's watchdog timeout, as VERSION reported it."""
        return self._require_open().watchdog_ms

    @property
    def firmware_limits(self) -> FirmwareLimits:
        """The firmware's hard limits, as LIMITS reported them when the port opened."""
        self._require_open()
        assert self._firmware_limits is not None  # set together with _info
        return self._firmware_limits

    # ----------------------------------------------------------------- pumps
    def set_pressures_kpa(self, targets_kpa: np.ndarray | Sequence[float]) -> None:
        """Set every chamber's pressure target (kPa); refused before sending if out of limits."""
        targets = self.limits.check_pressures(targets_kpa)
        if targets.size != self.n_chambers:
            raise CommandArgumentError(f"{targets.size} pressure targets given, the rig has "
                                       f"{self.n_chambers} chambers")
        words = self._exchange(Verb.PSET, format_values(targets, KPA_DECIMALS))
        parse_values(words, self.n_chambers, "PSET reply")

    def read_pressures_kpa(self) -> np.ndarray:
        """The pressure sensors' readings (kPa), one per chamber."""
        words = self._exchange(Verb.PREAD)
        return np.array(parse_values(words, self.n_chambers, "PREAD reply"), dtype=float)

    def vent(self) -> None:
        """E-stop: open both chambers to air and stop the stage; the firmware latches.

        Written at once from the calling thread, whatever exchange another thread is in
        (only the short write lock is taken); returns when the reply arrived. Retried like any
        exchange; a lost port raises DeviceConnectionError at once (no reopening from here).
        """
        self.send_vent()()

    def send_vent(self) -> Callable[[], None]:
        """The e-stop in two halves, for a caller that must not block (an event loop): the
        VENT line is written now from the calling thread, unless another thread is writing a
        line this very instant (then the first half waits for nothing and the second sends
        it); the callable returned, run on any thread, waits for the reply (retries, the
        errors of :meth:`vent`)."""
        self._require_open()
        request = self._link.new_request(Verb.VENT)
        sent = self._link.send(request.encode(), request.seq, wait=False)

        def confirm() -> None:
            self._transact(request, self.timeout_s, may_reconnect=False, sent=sent)
            log.warning("%s: vented, e-stop latched", self.port)

        return confirm

    def reset_estop(self) -> None:
        """Clear the e-stop latch; the chambers stay vented until the next target."""
        self._exchange(Verb.RESET)
        log.info("%s: e-stop latch cleared", self.port)

    # ----------------------------------------------------------------- stage
    def move_stage_mm(self, position_mm: float) -> None:
        """Start an absolute stage move (mm, step-counter frame); refused beyond the limits."""
        target = self.limits.check_stage(position_mm)
        words = self._exchange(Verb.MOVE, (format_number(target, MM_DECIMALS),))
        parse_values(words, 1, "MOVE reply")

    def home_stage(self) -> None:
        """Start homing against the switch; absolute moves are refused until it finishes."""
        self._exchange(Verb.HOME)

    def read_stage(self) -> StageState:
        return StageState.from_words(self._exchange(Verb.SREAD))

    # ----------------------------------------------------------------- firmware
    def status(self) -> FirmwareStatus:
        """STATUS; FirmwareRestartedError when the firmware's clock went back since the last."""
        return self._status()

    def _status(self, *, keepalive: bool = False) -> FirmwareStatus:
        with self._lock:  # clocks are compared in the order the firmware reported them
            status = FirmwareStatus.from_words(self._exchange(Verb.STATUS, keepalive=keepalive))
            self._observe_clock(status.time_s)
        return status

    def version(self) -> str:
        """The firmware's identifier, as it answered VERSION when the port opened."""
        return self._require_open().firmware_id

    def advance_sim_time_s(self, dt_s: float) -> float:
        """Simulator only: advance the firmware's virtual clock; returns it in s.

        `dt_s` is rounded to whole ms and sent as TICKs of at most MAX_TICK_MS. The exchange
        lock is released between TICKs (a VENT never needs it anyway).
        """
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise CommandArgumentError(f"dt_s must be a finite, non-negative time, got {dt_s}")
        left_ms = round(dt_s * 1000.0)
        while True:
            chunk_ms = min(left_ms, MAX_TICK_MS)
            # the simulator runs at least as fast as real time: allow the ticked span on top
            with self._lock:
                words = self._exchange(Verb.TICK, (str(chunk_ms),),
                                       wait_s=self.timeout_s + chunk_ms / 1000.0)
                (time_s,) = parse_values(words, 1, "TICK reply")
                self._observe_clock(time_s)
            left_ms -= chunk_ms
            if left_ms <= 0:
                return time_s

    def _observe_clock(self, time_s: float) -> None:
        """Called under the exchange lock, right after the reply that reported `time_s`."""
        last, self._clock_s = self._clock_s, time_s
        if last is not None and time_s < last:
            raise FirmwareRestartedError(
                f"{self.port}: the firmware restarted (its clock went back from {last:.3f} s "
                f"to {time_s:.3f} s): its targets are 0, its valves open and its stage "
                "unhomed")

    # ----------------------------------------------------------------- exchange
    def _require_open(self) -> FirmwareInfo:
        if self._info is None:
            raise DeviceConnectionError(f"{self.port}: driver not open; call open() first")
        return self._info

    def _exchange(self, verb: Verb, args: Sequence[str] = (), wait_s: float | None = None,
                  *, keepalive: bool = False) -> tuple[str, ...]:
        """Send one request under the exchange lock and return its OK values; typed errors
        for ERR replies. A restart the keepalive noticed is raised first, once."""
        with self._lock:
            if verb is not Verb.VERSION:
                self._require_open()
            if self._restart is not None and not keepalive:
                restart, self._restart = self._restart, None
                raise restart
            request = self._link.new_request(verb, args)
            return self._transact(request, self.timeout_s if wait_s is None else wait_s,
                                  may_reconnect=True)

    def _transact(self, request: Request, attempt_s: float, *, may_reconnect: bool,
                  sent: bool = False) -> tuple[str, ...]:
        """Write `request` (unless `sent` already) and wait for its reply, re-sending the
        same line on a timeout or a garbled line, reopening a lost port once
        (`may_reconnect`)."""
        verb, line = request.verb, request.encode()
        failures: list[ConsoleError] = []
        reconnected = False
        try:
            while True:
                try:
                    if not sent:
                        self._link.send(line, request.seq)
                    sent = False  # a retry sends it again
                    reply = self._link.await_reply(request.seq, time.monotonic() + attempt_s)
                except DeviceConnectionError as e:
                    if not may_reconnect:
                        raise DeviceConnectionError(f"{self.port}: {verb} not sent, port lost: "
                                                    f"{e}") from e
                    if reconnected:
                        raise DeviceConnectionError(f"{self.port}: lost again after reconnecting "
                                                    f"during {verb}: {e}") from e
                    self._reconnect(e)
                    reconnected = True
                    attempt_s = max(attempt_s, BOOT_WAIT_S)
                    continue
                except (DeviceTimeoutError, ProtocolError) as e:
                    failures.append(e)
                    if len(failures) > self.retries:
                        kind = (DeviceTimeoutError if isinstance(e, DeviceTimeoutError)
                                else ProtocolError)
                        raise kind(f"{self.port}: {verb} failed after {len(failures)} attempts: "
                                   f"{'; '.join(map(str, failures))}") from e
                    log.warning("%s: %s attempt %d failed (%s); re-sending", self.port, verb,
                                len(failures), e)
                    continue
                break
        finally:
            self._link.forget(request.seq)
        for failure in failures:
            kind = "timeout" if isinstance(failure, DeviceTimeoutError) else "garbled"
            self._report(kind, f"{verb}: {failure} (recovered by re-sending)")
        if reconnected:
            self._report("reconnect", f"{verb}: port lost and reopened")
        if not reply.ok:
            raise error_for_reply(verb, reply)
        return reply.values

    def _report(self, kind: FaultKind, message: str) -> None:
        log.warning("%s: recovered %s: %s", self.port, kind, message)
        if self.on_fault is not None:
            self.on_fault(kind, message)

    def _reconnect(self, cause: DeviceConnectionError) -> None:
        log.warning("%s: port lost (%s); reopening once", self.port, cause)
        with self._link.write_lock:
            self._transport.close()
            try:
                self._transport.open()
                self._transport.discard_input()
            except DeviceConnectionError as e:
                self._info = None
                raise DeviceConnectionError(f"{self.port}: port lost ({cause}) and reopening "
                                            f"failed: {e}") from e

    # ----------------------------------------------------------------- keepalive
    def _start_keepalive(self) -> None:
        self._keepalive_stop.clear()
        self._keepalive = threading.Thread(target=self._keep_alive, name=f"keepalive {self.port}",
                                           daemon=True)
        self._keepalive.start()

    def _stop_keepalive(self) -> None:
        thread, self._keepalive = self._keepalive, None
        if thread is not None:
            self._keepalive_stop.set()
            if thread is not threading.current_thread():
                thread.join(timeout=5.0)

    def _keep_alive(self) -> None:
        """STATUS whenever no line went out for watchdog_ms / 4, while the driver is open; it
        never waits for the exchange lock (a running exchange is traffic already)."""
        info = self._info
        if info is None:
            return
        period_s = info.watchdog_ms / 4000.0
        failing = False
        wait_s = period_s
        while not self._keepalive_stop.wait(wait_s):
            idle_s = time.monotonic() - self._link.last_write_monotonic
            if idle_s < period_s:
                wait_s = period_s - idle_s
                continue
            wait_s = period_s
            if not self.is_open:
                return
            if not self._lock.acquire(blocking=False):
                continue
            try:
                self._status(keepalive=True)
                failing = False
            except FirmwareRestartedError as e:
                log.error("%s", e)
                self._restart = e
            except ConsoleError as e:
                log.log(logging.DEBUG if failing else logging.WARNING,
                        "%s: keepalive STATUS failed: %s", self.port, e)
                failing = True
            finally:
                self._lock.release()


__all__ = ["BOOT_WAIT_S", "FaultEvent", "FaultKind", "FirmwareError", "RigDriver",
           "UnreadableRequestError", "error_for_reply", "limits_outside_firmware"]
