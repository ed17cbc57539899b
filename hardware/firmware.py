"""The rig's firmware, emulated behind a pseudo-terminal.

The driver opens the pty's slave device path with pyserial exactly as it opens the Arduino's
/dev/ttyACM0, so the simulator exercises the real serial path. The emulator answers every
command of docs/protocol.md, enforces the safety limits on its own (a buggy or foreign host
cannot overdrive the chambers), latches the e-stop, and advances the plant and the stage on
the virtual clock only when told to by TICK.

The plant is duck-typed: anything with ``set_pressure_targets_kpa``, ``vent``, ``step``,
``sensor_pressures_kpa``, ``true_pressures_kpa``, ``set_stage_carriage_mm`` and ``time_s``
(hardware.plant.SimulatedPlant in the bench, a small fake in tests).
"""

from __future__ import annotations

import errno
import logging
import math
import os
import select
import threading
import tty
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from hardware.errors import (
    ConfigError,
    DeviceConnectionError,
    EStopLatchedError,
    ProtocolError,
    SafetyLimitError,
    StageBusyError,
    StageNotHomedError,
)
from hardware.limits import SafetyLimits
from hardware.protocol import (
    KPA_DECIMALS,
    MAX_REQUEST_BYTES,
    MAX_TICK_MS,
    MM_DECIMALS,
    PROTOCOL_VERSION,
    S_DECIMALS,
    UNTRUSTED_SEQ,
    ChecksumError,
    CommandArgumentError,
    ErrorCode,
    FirmwareInfo,
    FirmwareStatus,
    LineError,
    Reply,
    Request,
    StageState,
    Verb,
    expect_count,
    format_number,
    format_values,
    parse_int,
    parse_values,
)
from hardware.stage import LinearStage
from hardware.version import software_version

log = logging.getLogger(__name__)

POLL_S = 0.05  # how often the serving thread looks at its stop flag


class Plant(Protocol):
    """What the firmware needs from the plant (hardware.plant.SimulatedPlant has it)."""

    @property
    def time_s(self) -> float: ...
    def set_pressure_targets_kpa(self, targets_kpa: np.ndarray) -> None: ...
    def vent(self) -> None: ...
    def step(self, dt_s: float) -> None: ...
    def sensor_pressures_kpa(self) -> np.ndarray: ...
    def true_pressures_kpa(self) -> np.ndarray: ...
    def set_stage_carriage_mm(self, x_mm: float) -> None: ...


# Exceptions a handler raises on purpose, and the error code each one is answered with.
_REFUSALS: tuple[tuple[type[Exception], ErrorCode], ...] = (
    (SafetyLimitError, ErrorCode.LIMIT_EXCEEDED),
    (EStopLatchedError, ErrorCode.ESTOP_LATCHED),
    (StageBusyError, ErrorCode.BUSY),
    (StageNotHomedError, ErrorCode.NOT_HOMED),
    (ProtocolError, ErrorCode.BAD_ARGUMENT),
    (CommandArgumentError, ErrorCode.BAD_ARGUMENT),
)


class FirmwareEmulator:
    """Pumps, valves, stage driver and the command loop of the rig's microcontroller."""

    def __init__(self, plant: Plant, stage: LinearStage, limits: SafetyLimits,
                 tick_s: float = 0.01) -> None:
        if not (math.isfinite(tick_s) and 0.0 < tick_s <= 1.0):
            raise ConfigError(f"tick_s must be in (0, 1] s, got {tick_s}")
        self.plant = plant
        self.stage = stage
        self.limits = limits
        self.tick_s = float(tick_s)
        self.firmware_id = f"catheter-sim-fw-{software_version()}"
        self.n_chambers = int(np.asarray(plant.true_pressures_kpa()).size)
        self._targets_kpa = np.zeros(self.n_chambers)
        self._estop_latched = False
        self._clock_ms = 0
        self._last_line: bytes | None = None
        self._last_reply = b""
        self._lock = threading.Lock()
        self._handlers: dict[str, Callable[[Sequence[str]], tuple[str, ...]]] = {
            Verb.VERSION: self._version, Verb.STATUS: self._status, Verb.PSET: self._pset,
            Verb.PREAD: self._pread, Verb.MOVE: self._move, Verb.HOME: self._home,
            Verb.SREAD: self._sread, Verb.VENT: self._vent, Verb.RESET: self._reset,
            Verb.TICK: self._tick,
        }
        self._fds: tuple[int, int] | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        plant.set_stage_carriage_mm(stage.carriage_mm)

    # ----------------------------------------------------------------- state
    @property
    def estop_latched(self) -> bool:
        return self._estop_latched

    @property
    def clock_s(self) -> float:
        """The firmware's virtual clock: the sum of every TICK so far."""
        return self._clock_ms / 1000.0

    # ----------------------------------------------------------------- pty
    def start(self) -> str:
        """Open the pty, serve it from a daemon thread, and return the slave device path."""
        if self._thread is not None:
            raise DeviceConnectionError("firmware emulator already started")
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no line editing, no CR/LF translation
        os.set_blocking(master, False)
        path = os.ttyname(slave)
        self._fds = (master, slave)
        self._stop.clear()
        self._thread = threading.Thread(target=self._serve, args=(master,),
                                        name=f"firmware {path}", daemon=True)
        self._thread.start()
        log.info("firmware emulator serving %s", path)
        return path

    def stop(self) -> None:
        """Stop serving and close the pty (the driver's port then reports it lost)."""
        if self._thread is None:
            return
        self._stop.set()
        self._thread.join(timeout=5.0)
        self._thread = None
        if self._fds is not None:
            for fd in self._fds:
                os.close(fd)
            self._fds = None
        log.info("firmware emulator stopped")

    def __enter__(self) -> FirmwareEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _serve(self, master: int) -> None:
        reader = LineReader()
        while not self._stop.is_set():
            ready, _, _ = select.select([master], [], [], POLL_S)
            if not ready:
                continue
            try:
                chunk = os.read(master, 4096)
            except BlockingIOError:
                continue
            except OSError as e:
                if e.errno != errno.EIO:  # EIO: no slave side open right now
                    log.error("firmware pty read failed: %s", e)
                    return
                self._stop.wait(POLL_S)
                continue
            for line in reader.feed(chunk):
                self._send(master, OVERLONG_REPLY if line is None else self.respond(line))

    def _send(self, master: int, data: bytes) -> None:
        while data:
            try:
                data = data[os.write(master, data):]
            except BlockingIOError:
                log.warning("host is not reading; reply dropped: %r", data)
                return

    # ----------------------------------------------------------------- requests
    def respond(self, line: bytes) -> bytes:
        """The reply line to one request line (the serving thread calls this; tests may too).

        A byte-identical repeat of the previous request (the host retrying after a lost reply)
        gets the previous reply again without acting twice.
        """
        with self._lock:
            if line == self._last_line:
                log.debug("repeated request %r answered from memory", line)
                return self._last_reply
            try:
                request = Request.decode(line)
            except ChecksumError as e:
                return Reply.error(UNTRUSTED_SEQ, ErrorCode.CHECKSUM, e.reason).encode()
            except LineError as e:
                return Reply.error(UNTRUSTED_SEQ, ErrorCode.MALFORMED, e.reason).encode()
            reply = self._execute(request).encode()
            self._last_line, self._last_reply = line, reply
            return reply

    def _execute(self, request: Request) -> Reply:
        handler = self._handlers.get(request.verb)
        if handler is None:
            return Reply.error(request.seq, ErrorCode.UNKNOWN_COMMAND,
                               f"unknown command {request.verb}")
        try:
            values = handler(request.args)
        except Exception as e:  # a firmware bug must still answer, never kill the loop
            code = next((c for kind, c in _REFUSALS if isinstance(e, kind)), None)
            if code is None:
                log.exception("firmware failed on %s", request.verb)
                return Reply.error(request.seq, ErrorCode.INTERNAL, f"{type(e).__name__}: {e}")
            log.info("refused %s %s: %s", request.verb, " ".join(request.args), e)
            return Reply.error(request.seq, code, str(e))
        return Reply(request.seq, values)

    def _refuse_if_latched(self, verb: Verb) -> None:
        if self._estop_latched:
            raise EStopLatchedError(f"e-stop latched: {verb} refused until RESET")

    # ----------------------------------------------------------------- handlers
    def _version(self, args: Sequence[str]) -> tuple[str, ...]:
        expect_count(args, 0, "VERSION")
        return FirmwareInfo(self.firmware_id, PROTOCOL_VERSION, self.n_chambers).to_words()

    def _status(self, args: Sequence[str]) -> tuple[str, ...]:
        expect_count(args, 0, "STATUS")
        return FirmwareStatus(
            estop_latched=self._estop_latched,
            stage_homed=self.stage.homed,
            stage_moving=self.stage.moving,
            time_s=self.clock_s,
            stage_mm=self.stage.position_mm,
            targets_kpa=tuple(float(q) for q in self._targets_kpa),
            pressures_kpa=tuple(float(p) for p in self._sensor_kpa()),
        ).to_words()

    def _pset(self, args: Sequence[str]) -> tuple[str, ...]:
        targets = parse_values(args, self.n_chambers, "PSET target_kpa")
        self._refuse_if_latched(Verb.PSET)
        checked = self.limits.check_pressures(targets)
        self.plant.set_pressure_targets_kpa(checked.copy())
        self._targets_kpa = checked
        return format_values(checked, KPA_DECIMALS)

    def _pread(self, args: Sequence[str]) -> tuple[str, ...]:
        expect_count(args, 0, "PREAD")
        return format_values(self._sensor_kpa(), KPA_DECIMALS)

    def _move(self, args: Sequence[str]) -> tuple[str, ...]:
        (x_mm,) = parse_values(args, 1, "MOVE position_mm")
        self._refuse_if_latched(Verb.MOVE)
        self.stage.move_to_mm(self.limits.check_stage(x_mm))
        return (format_number(self.stage.commanded_mm, MM_DECIMALS),)

    def _home(self, args: Sequence[str]) -> tuple[str, ...]:
        expect_count(args, 0, "HOME")
        self._refuse_if_latched(Verb.HOME)
        self.stage.home()
        return ()

    def _sread(self, args: Sequence[str]) -> tuple[str, ...]:
        expect_count(args, 0, "SREAD")
        stage = self.stage
        return StageState(stage.position_mm, stage.commanded_mm, stage.moving,
                          stage.homed).to_words()

    def _vent(self, args: Sequence[str]) -> tuple[str, ...]:
        expect_count(args, 0, "VENT")
        self.stage.stop()
        self.plant.vent()
        self._targets_kpa = np.zeros(self.n_chambers)
        if not self._estop_latched:
            log.warning("VENT: chambers vented, stage stopped, e-stop latched")
        self._estop_latched = True
        return ()

    def _reset(self, args: Sequence[str]) -> tuple[str, ...]:
        expect_count(args, 0, "RESET")
        self._estop_latched = False
        return ()

    def _tick(self, args: Sequence[str]) -> tuple[str, ...]:
        expect_count(args, 1, "TICK")
        duration_ms = parse_int(args[0], "TICK duration_ms", 0, MAX_TICK_MS)
        left_s = duration_ms / 1000.0
        while left_s > 1e-12:
            dt_s = min(self.tick_s, left_s)
            self.stage.step(dt_s)
            self.plant.set_stage_carriage_mm(self.stage.carriage_mm)
            self.plant.step(dt_s)
            left_s -= dt_s
        self._clock_ms += duration_ms
        return (format_number(self.clock_s, S_DECIMALS),)

    def _sensor_kpa(self) -> np.ndarray:
        return np.asarray(self.plant.sensor_pressures_kpa(), dtype=float).ravel()


class LineReader:
    """Splits the incoming byte stream into request lines, as the Uno's 96-byte buffer does.

    A line that outgrows MAX_REQUEST_BYTES before its newline is dropped up to that newline;
    `feed` reports it once as None, which the firmware answers with ERR MALFORMED (seq 0).
    """

    def __init__(self) -> None:
        self._buffer = bytearray()
        self._dropping = False

    def feed(self, chunk: bytes) -> list[bytes | None]:
        """The lines completed by `chunk`, newline included; None for a dropped overlong line."""
        self._buffer += chunk
        lines: list[bytes | None] = []
        while (end := self._buffer.find(b"\n")) >= 0:
            line = bytes(self._buffer[: end + 1])
            del self._buffer[: end + 1]
            if self._dropping:
                self._dropping = False
            else:
                lines.append(line)
        if len(self._buffer) > MAX_REQUEST_BYTES:
            self._buffer.clear()
            if not self._dropping:
                self._dropping = True
                lines.append(None)
        return lines


OVERLONG_REPLY = Reply.error(UNTRUSTED_SEQ, ErrorCode.MALFORMED,
                             f"request longer than {MAX_REQUEST_BYTES} bytes dropped").encode()
