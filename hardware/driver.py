"""The rig's serial driver: the command vocabulary on top of a line transport.

Every public call is one exchange (or, for TICK, a few) of the protocol in docs/protocol.md:
frame a request with the next sequence number, write it, and read until the reply with that
sequence number arrives. Replies with another number are stale (answers to an earlier, timed
out attempt) and are dropped. A timeout or a garbled reply re-sends the *same* line, so the
firmware, which remembers its last request, answers a repeat from memory instead of acting
twice. A lost port is reopened once. Safety limits are checked here before a byte is sent;
the firmware checks them again on its side.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Sequence

import numpy as np

from hardware.errors import (
    ConfigError,
    ConsoleError,
    DeviceConnectionError,
    DeviceError,
    DeviceTimeoutError,
    EStopLatchedError,
    ProtocolError,
    SafetyLimitError,
    StageBusyError,
    StageNotHomedError,
)
from hardware.limits import SafetyLimits
from hardware.protocol import (
    KPA_DECIMALS,
    MAX_REPLY_BYTES,
    MAX_TICK_MS,
    MM_DECIMALS,
    PROTOCOL_VERSION,
    SEQ_MAX,
    UNTRUSTED_SEQ,
    CommandArgumentError,
    ErrorCode,
    FirmwareInfo,
    FirmwareStatus,
    Reply,
    Request,
    StageState,
    Verb,
    format_number,
    format_values,
    next_seq,
    parse_values,
)
from hardware.transport import SerialTransport, Transport

log = logging.getLogger(__name__)

BOOT_WAIT_S = 2.5
"""How long open() and a reconnect wait for the first reply: an Uno reboots when its port opens."""


class FirmwareError(DeviceError):
    """The firmware failed internally or does not know a command (a firmware/driver mismatch)."""


class UnreadableRequestError(ProtocolError):
    """The firmware answered ERR with seq 0: our line reached it garbled."""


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
}


def error_for_reply(verb: str, reply: Reply) -> ConsoleError:
    """The typed exception for an ERR reply, carrying the firmware's own message."""
    code = reply.code if reply.code is not None else ErrorCode.INTERNAL
    return _ERROR_TYPES[code](f"firmware refused {verb} ({code.name}): {reply.message}")


class RigDriver:
    """Pumps and stage of the rig behind one serial port (device path or pyserial URL).

    `timeout_s` bounds each attempt; `retries` is how many times a timed-out or garbled
    exchange is re-sent before DeviceTimeoutError or ProtocolError. `transport` replaces the
    serial port (tests replay an exchange through it). Calls are serialised by a lock, so
    threads may share a driver.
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
    ) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0.0):
            raise ConfigError(f"timeout_s must be a positive number of seconds, got {timeout_s}")
        if retries < 0:
            raise ConfigError(f"retries must be >= 0, got {retries}")
        self.port = port
        self.limits = limits
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self._transport = transport if transport is not None else SerialTransport(port, baudrate)
        self._lock = threading.RLock()
        self._seq = SEQ_MAX  # the first request gets SEQ_MIN
        self._info: FirmwareInfo | None = None

    # ----------------------------------------------------------------- lifetime
    @property
    def is_open(self) -> bool:
        return self._info is not None

    def open(self) -> None:
        """Open the port and check that the firmware speaks our protocol (VERSION)."""
        with self._lock:
            self._transport.open()
            self._transport.discard_input()
            try:
                words = self._exchange(Verb.VERSION, (), wait_s=max(self.timeout_s, BOOT_WAIT_S))
                info = FirmwareInfo.from_words(words)
                if info.protocol_version != PROTOCOL_VERSION:
                    raise FirmwareError(f"{self.port}: firmware {info.firmware_id} speaks protocol "
                                        f"{info.protocol_version}, this driver {PROTOCOL_VERSION}")
            except ConsoleError:
                self._transport.close()
                raise
            self._info = info
            log.info("%s: firmware %s, %d chambers", self.port, info.firmware_id,
                     info.n_chambers)

    def close(self) -> None:
        """Release the port (the firmware keeps its state). Safe to call twice."""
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
        """E-stop: open both chambers to air and stop the stage; the firmware latches."""
        self._exchange(Verb.VENT)
        log.warning("%s: vented, e-stop latched", self.port)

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
        return FirmwareStatus.from_words(self._exchange(Verb.STATUS))

    def version(self) -> str:
        """The firmware's identifier, as it answered VERSION when the port opened."""
        return self._require_open().firmware_id

    def advance_sim_time_s(self, dt_s: float) -> float:
        """Simulator only: advance the firmware's virtual clock; returns it in s.

        `dt_s` is rounded to whole ms and sent as TICKs of at most MAX_TICK_MS. The lock is
        released between TICKs so that a VENT from another thread goes out promptly.
        """
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise CommandArgumentError(f"dt_s must be a finite, non-negative time, got {dt_s}")
        left_ms = round(dt_s * 1000.0)
        while True:
            chunk_ms = min(left_ms, MAX_TICK_MS)
            # the simulator runs at least as fast as real time: allow the ticked span on top
            words = self._exchange(Verb.TICK, (str(chunk_ms),),
                                   wait_s=self.timeout_s + chunk_ms / 1000.0)
            left_ms -= chunk_ms
            if left_ms <= 0:
                (time_s,) = parse_values(words, 1, "TICK reply")
                return time_s

    # ----------------------------------------------------------------- exchange
    def _require_open(self) -> FirmwareInfo:
        if self._info is None:
            raise DeviceConnectionError(f"{self.port}: driver not open; call open() first")
        return self._info

    def _exchange(self, verb: Verb, args: Sequence[str] = (), wait_s: float | None = None
                  ) -> tuple[str, ...]:
        """Send one request and return its OK values; typed errors for ERR replies."""
        with self._lock:
            if verb is not Verb.VERSION:
                self._require_open()
            self._seq = next_seq(self._seq)
            request = Request(self._seq, verb.value, tuple(args))
            line = request.encode()
            attempt_s = self.timeout_s if wait_s is None else wait_s
            failures: list[str] = []
            reconnected = False
            while True:
                try:
                    reply = self._attempt(line, request.seq, attempt_s)
                except DeviceConnectionError as e:
                    if reconnected:
                        raise DeviceConnectionError(f"{self.port}: lost again after reconnecting "
                                                    f"during {verb}: {e}") from e
                    self._reconnect(e)
                    reconnected = True
                    attempt_s = max(attempt_s, BOOT_WAIT_S)
                    continue
                except (DeviceTimeoutError, ProtocolError) as e:
                    failures.append(str(e))
                    if len(failures) > self.retries:
                        kind = (DeviceTimeoutError if isinstance(e, DeviceTimeoutError)
                                else ProtocolError)
                        raise kind(f"{self.port}: {verb} failed after {len(failures)} attempts: "
                                   f"{'; '.join(failures)}") from e
                    log.warning("%s: %s attempt %d failed (%s); re-sending", self.port, verb,
                                len(failures), e)
                    continue
                if not reply.ok:
                    raise error_for_reply(verb, reply)
                return reply.values

    def _attempt(self, line: bytes, seq: int, wait_s: float) -> Reply:
        """Write `line` once and read until the reply with `seq` (stale replies dropped)."""
        self._transport.write_line(line)
        deadline = time.monotonic() + wait_s
        while True:
            raw = self._transport.read_line(deadline, MAX_REPLY_BYTES)
            reply = Reply.decode(raw)
            if reply.seq == seq:
                return reply
            if reply.seq == UNTRUSTED_SEQ and not reply.ok:
                raise UnreadableRequestError(f"firmware could not read a line "
                                             f"({reply.code.name}): {reply.message}")
            log.debug("%s: dropped stale reply %r (waiting for seq %d)", self.port, raw, seq)

    def _reconnect(self, cause: DeviceConnectionError) -> None:
        log.warning("%s: port lost (%s); reopening once", self.port, cause)
        self._transport.close()
        try:
            self._transport.open()
            self._transport.discard_input()
        except DeviceConnectionError as e:
            self._info = None
            raise DeviceConnectionError(f"{self.port}: port lost ({cause}) and reopening "
                                        f"failed: {e}") from e


__all__ = ["BOOT_WAIT_S", "FirmwareError", "RigDriver", "UnreadableRequestError",
           "error_for_reply"]
