"""The rig's firmware as a Python object: state, safety logic and the answer to every line.

It answers every command of docs/protocol.md, enforces the safety limits on its own (a buggy
or foreign host cannot overdrive the chambers), latches the e-stop (VENT, the watchdog, a
failed pressure sensor) and keeps the latch in its "non-volatile memory" across
:meth:`FirmwareEmulator.power_cycle`. Serving it on a pseudo-terminal is
``hardware.firmware.serving``'s job; this module has no threads of its own.

Two clock modes. **ticked**: time advances only by TICK (and the bench's jobs run faster than
real time). **real**: :meth:`FirmwareEmulator.service`, called every ``tick_s`` by the serving
thread, advances plant and stage by the wall time that passed, and TICK is refused. The
watchdog measures silence in wall time in both modes.

PREAD and STATUS report the pressure sample the control loop took last (at the end of each
TICK, or of each timer beat in real time), as the real firmware reports its latest ADC
sample. Reads are therefore free of side effects: however often a host (or the driver's
keepalive) asks, the plant's seeded noise streams are consumed the same way.

The plant is duck-typed: anything with ``set_pressure_targets_kpa``, ``vent``, ``step``,
``sensor_pressures_kpa``, ``true_pressures_kpa``, ``set_stage_carriage_mm`` and ``time_s``
(hardware.plant.SimulatedPlant in the bench, a small fake in tests).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from decimal import Decimal
from enum import StrEnum
from typing import Protocol

import numpy as np

from hardware.errors import (
    ConfigError,
    DeviceConnectionError,
    EStopLatchedError,
    ProtocolError,
    SafetyLimitError,
    SensorFaultError,
    StageBusyError,
    StageNotHomedError,
)
from hardware.firmware.serving import PtyServer
from hardware.limits import SafetyLimits
from hardware.protocol import (
    DEFAULT_WATCHDOG_MS,
    KPA_DECIMALS,
    MAX_TICK_MS,
    MM_DECIMALS,
    PROTOCOL_VERSION,
    S_DECIMALS,
    UNTRUSTED_SEQ,
    WATCHDOG_MS_MAX,
    WATCHDOG_MS_MIN,
    ChecksumError,
    CommandArgumentError,
    ErrorCode,
    FirmwareInfo,
    FirmwareLimits,
    FirmwareStatus,
    LatchReason,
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

VENT_APPLY_WAIT_S = 5.0
"""How long an arriving VENT waits for the command loop to apply it before answering INTERNAL
(a substep takes milliseconds; only a hung plant gets near this)."""

MAX_CATCH_UP_S = 10.0
"""Real clock: the most wall time one `service` call replays (a thread starved longer loses
the excess, logged, rather than stalling the line for seconds)."""


class ClockMode(StrEnum):
    """How the emulator's time advances (not a protocol verb; the bench switches it)."""

    REAL = "real"
    TICKED = "ticked"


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


class PumpFaultError(Exception):
    """An injected pump failure; answered as ERR 9 INTERNAL with its message."""


class TickRefusedError(Exception):
    """TICK in the real clock mode; answered as ERR 3 UNKNOWN_COMMAND, as the real board does."""


# Exceptions a handler raises on purpose, and the error code each one is answered with.
_REFUSALS: tuple[tuple[type[Exception], ErrorCode], ...] = (
    (SafetyLimitError, ErrorCode.LIMIT_EXCEEDED),
    (EStopLatchedError, ErrorCode.ESTOP_LATCHED),
    (StageBusyError, ErrorCode.BUSY),
    (StageNotHomedError, ErrorCode.NOT_HOMED),
    (ProtocolError, ErrorCode.BAD_ARGUMENT),
    (CommandArgumentError, ErrorCode.BAD_ARGUMENT),
    (SensorFaultError, ErrorCode.SENSOR_FAULT),
    (PumpFaultError, ErrorCode.INTERNAL),
    (TickRefusedError, ErrorCode.UNKNOWN_COMMAND),
)


class FirmwareEmulator:
    """Pumps, valves, sensors, stage driver, watchdog and command loop of the rig's Uno."""

    def __init__(self, plant: Plant, stage: LinearStage, limits: SafetyLimits | None = None,
                 tick_s: float = 0.01, *, watchdog_ms: int = DEFAULT_WATCHDOG_MS,
                 clock_mode: ClockMode = ClockMode.TICKED,
                 monotonic: Callable[[], float] = time.monotonic,
                 on_vent_arrival: Callable[[float], None] | None = None) -> None:
        if not (math.isfinite(tick_s) and 0.0 < tick_s <= 1.0):
            raise ConfigError(f"tick_s must be in (0, 1] s, got {tick_s}")
        if not WATCHDOG_MS_MIN <= int(watchdog_ms) <= WATCHDOG_MS_MAX:
            raise ConfigError(f"watchdog_ms must be in {WATCHDOG_MS_MIN}..{WATCHDOG_MS_MAX}, "
                              f"got {watchdog_ms}")
        self.plant = plant
        self.stage = stage
        self.limits = limits if limits is not None else SafetyLimits()
        self.tick_s = float(tick_s)
        self.watchdog_ms = int(watchdog_ms)
        self.firmware_id = f"catheter-sim-fw-{software_version()}"
        self.n_chambers = int(np.asarray(plant.true_pressures_kpa()).size)
        self._monotonic = monotonic
        self._on_vent_arrival = on_vent_arrival
        self._lock = threading.RLock()
        self._handlers: dict[str, Callable[[Sequence[str]], tuple[str, ...]]] = {
            Verb.VERSION: self._version, Verb.LIMITS: self._limits, Verb.STATUS: self._status,
            Verb.PSET: self._pset, Verb.PREAD: self._pread, Verb.MOVE: self._move,
            Verb.HOME: self._home, Verb.SREAD: self._sread, Verb.VENT: self._vent,
            Verb.RESET: self._reset, Verb.TICK: self._tick,
        }
        self._mode = ClockMode(clock_mode)
        self._nvm_latch = LatchReason.NONE  # the Uno's EEPROM byte: survives power_cycle()
        self._failing_sensors: set[int] = set()  # 0-based chambers whose sensor is dead
        self._pump_faults_left = 0
        self._pump_fault_message = ""
        self._vent_requested = threading.Event()
        self._vent_applied = threading.Event()
        self.vent_arrivals_monotonic: list[float] = []
        self.target_extremes_kpa = (0.0, 0.0)
        """Lowest and highest target any accepted PSET ever set (kPa), for safety checks."""
        self._server: PtyServer | None = None
        plant.set_stage_carriage_mm(stage.carriage_mm)
        self._sensor_kpa = np.asarray(plant.sensor_pressures_kpa(), dtype=float).ravel()
        self._power_up()

    # ----------------------------------------------------------------- state
    @property
    def estop_latched(self) -> bool:
        return self._latch is not LatchReason.NONE

    @property
    def latch_reason(self) -> LatchReason:
        return self._latch

    @property
    def vented(self) -> bool:
        return self._vented

    @property
    def targets_kpa(self) -> tuple[float, ...]:
        """The accepted pressure targets now (0 after a vent or power-up)."""
        return tuple(float(q) for q in self._targets_kpa)

    @property
    def clock_s(self) -> float:
        """The firmware's clock since power-up: real time, plus the TICKs while ticked."""
        return self._clock_ms / 1000.0

    @property
    def clock_mode(self) -> ClockMode:
        return self._mode

    @property
    def watchdog_armed(self) -> bool:
        """Energised: a target above 0 kPa, or the stage moving or homing."""
        return bool(np.any(self._targets_kpa > 0.0)) or self.stage.moving

    def set_clock_mode(self, mode: ClockMode) -> None:
        """Switch between real time and TICKs; real time that passed so far is applied first."""
        mode = ClockMode(mode)
        with self._lock:
            if mode is self._mode:
                return
            if self._mode is ClockMode.REAL:
                self._advance_real_time(self._monotonic())
            self._real_last = self._monotonic()
            self._real_debt_us = 0
            self._mode = mode
        log.debug("firmware clock now %s", mode)

    # ----------------------------------------------------------------- power and faults
    def power_cycle(self) -> None:
        """A reset of the board: valves open, targets 0, stage stopped and unhomed where it
        stands, clock from 0, latch (and its reason) restored from non-volatile memory."""
        with self._lock:
            carriage = self.stage.carriage_mm
            self.stage = LinearStage(self.stage.config.model_copy(
                update={"power_on_mm": carriage}))
            self.plant.set_stage_carriage_mm(carriage)
            self._power_up()
        log.warning("firmware power-cycled (latch %s restored)", self._latch)

    def _power_up(self) -> None:
        self._targets_kpa = np.zeros(self.n_chambers)
        self.plant.vent()
        self._vented = True
        self._latch = self._nvm_latch
        self._sensor_faults = 0
        self._clock_ms = 0
        self._last_line: bytes | None = None
        self._last_reply = b""
        now = self._monotonic()
        self._last_valid_monotonic = now
        self._real_last = now
        self._real_debt_us = 0
        self._vent_requested.clear()

    def inject_pump_fault(self, count: int = 1, message: str = "chamber 1 pump stalled") -> None:
        """Test hook: the next `count` PSETs are answered ERR 9 INTERNAL naming the fault."""
        with self._lock:
            self._pump_faults_left = int(count)
            self._pump_fault_message = message

    def fail_sensor(self, chamber: int) -> None:
        """Test hook: chamber `chamber`'s (1-based) pressure sensor stops answering. The next
        control-loop read vents both chambers, stops the stage and latches ("sensor")."""
        with self._lock:
            self._failing_sensors.add(self._chamber_index(chamber))

    def restore_sensor(self, chamber: int) -> None:
        """Test hook: the sensor answers again (the latch stays until RESET)."""
        with self._lock:
            self._failing_sensors.discard(self._chamber_index(chamber))

    def _chamber_index(self, chamber: int) -> int:
        if not 1 <= chamber <= self.n_chambers:
            raise ConfigError(f"chamber must be 1..{self.n_chambers}, got {chamber}")
        return chamber - 1

    # ----------------------------------------------------------------- time
    def service(self) -> None:
        """One beat of the firmware's timer (the serving thread calls it every tick_s): a VENT
        that arrived is acted on, real time is applied in the real mode, the watchdog looks."""
        with self._lock:
            self._apply_pending_vent()
            now = self._monotonic()
            if self._mode is ClockMode.REAL:
                self._advance_real_time(now)
            silent_s = now - self._last_valid_monotonic
            if self.watchdog_armed and silent_s * 1000.0 > self.watchdog_ms:
                log.warning("watchdog: no valid request for %.0f ms while energised",
                            1e3 * silent_s)
                self._trip(LatchReason.WATCHDOG)

    def _advance_real_time(self, now: float) -> None:
        """Whole substeps for the wall time since the last beat (the rest waits, in us)."""
        self._real_debt_us += max(0, round((now - self._real_last) * 1e6))
        self._real_last = now
        if self._real_debt_us > MAX_CATCH_UP_S * 1e6:
            log.warning("firmware clock starved for %.1f s; %.1f s of it skipped",
                        self._real_debt_us / 1e6, self._real_debt_us / 1e6 - MAX_CATCH_UP_S)
            self._real_debt_us = round(MAX_CATCH_UP_S * 1e6)
        tick_ms = max(1, round(self.tick_s * 1000.0))
        if self._real_debt_us < tick_ms * 1000:
            return
        while self._real_debt_us >= tick_ms * 1000:
            self._control_step(tick_ms / 1000.0)
            self._clock_ms += tick_ms
            self._real_debt_us -= tick_ms * 1000
        self._sample_sensors()

    def _control_step(self, dt_s: float) -> None:
        """One substep of the control loop: stage and plant advance, the sensors are read."""
        self._apply_pending_vent()
        self.stage.step(dt_s)
        self.plant.set_stage_carriage_mm(self.stage.carriage_mm)
        self.plant.step(dt_s)
        if self._failing_sensors or self._sensor_faults:
            self._sensor_faults = sum(1 << i for i in self._failing_sensors)
            if self._sensor_faults and not self.estop_latched:
                log.warning("pressure sensor read failed (mask %d): venting",
                            self._sensor_faults)
                self._trip(LatchReason.SENSOR)

    def _sample_sensors(self) -> None:
        """The readings PREAD and STATUS report, taken once at the end of each TICK and
        timer beat (a failed sensor keeps its last good reading)."""
        readings = np.asarray(self.plant.sensor_pressures_kpa(), dtype=float).ravel()
        for i in range(self.n_chambers):
            if i not in self._failing_sensors:
                self._sensor_kpa[i] = readings[i]

    # ----------------------------------------------------------------- lines
    def receive(self, line: bytes) -> bytes | None:
        """A line has just arrived (the serving thread calls this first): the watchdog hears
        it, and a VENT is acted on and answered at once, even while a long TICK holds the
        command loop. Returns the reply to send now (a VENT's), or None: queue the line for
        `respond`. A VENT leaves the repeat memory alone, so a request retried across it is
        still answered from memory."""
        try:
            request = Request.decode(line)
        except LineError:
            return None
        now = self._monotonic()
        self._last_valid_monotonic = now
        if request.verb != Verb.VENT or request.args:
            return None
        self.vent_arrivals_monotonic.append(now)
        if self._on_vent_arrival is not None:
            self._on_vent_arrival(now)
        self._vent_applied.clear()
        self._vent_requested.set()
        if self._lock.acquire(blocking=False):
            try:
                self._apply_pending_vent()
            finally:
                self._lock.release()
        # else the command holding the loop applies it before its next 10 ms substep
        if not self._vent_applied.wait(VENT_APPLY_WAIT_S):
            log.error("VENT not applied within %.0f s", VENT_APPLY_WAIT_S)
            return Reply.error(request.seq, ErrorCode.INTERNAL, "vent not applied").encode()
        return Reply(request.seq).encode()

    def respond(self, line: bytes) -> bytes:
        """The reply line to one request line (the serving thread calls this; tests may too).

        A byte-identical repeat of the previous request (the host retrying after a lost reply)
        gets the previous reply again without acting twice.
        """
        with self._lock:
            self._apply_pending_vent()
            if line == self._last_line:
                log.debug("repeated request %r answered from memory", line)
                self._last_valid_monotonic = self._monotonic()
                return self._last_reply
            try:
                request = Request.decode(line)
            except ChecksumError as e:
                return Reply.error(UNTRUSTED_SEQ, ErrorCode.CHECKSUM, e.reason).encode()
            except LineError as e:
                return Reply.error(UNTRUSTED_SEQ, ErrorCode.MALFORMED, e.reason).encode()
            self._last_valid_monotonic = max(self._last_valid_monotonic, self._monotonic())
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
        if self.estop_latched:
            raise EStopLatchedError(f"e-stop latched: {verb} refused until RESET")

    def _apply_pending_vent(self) -> None:
        if self._vent_requested.is_set():
            self._vent_requested.clear()
            self._trip(LatchReason.ESTOP)
            self._vent_applied.set()

    def _trip(self, reason: LatchReason) -> None:
        """Vent both chambers, stop the stage, zero the targets, latch (first reason kept)."""
        self.stage.stop()
        self.plant.vent()
        self._targets_kpa = np.zeros(self.n_chambers)
        self._vented = True
        if not self.estop_latched:
            log.warning("%s: chambers vented, stage stopped, e-stop latched", reason)
            self._set_latch(reason)

    def _set_latch(self, reason: LatchReason) -> None:
        self._latch = reason
        self._nvm_latch = reason  # written through to EEPROM

    def _check_sensors(self) -> None:
        if self._failing_sensors:
            chamber = min(self._failing_sensors) + 1
            raise SensorFaultError(f"pressure sensor of chamber {chamber} not answering")

    # ----------------------------------------------------------------- handlers
    def _version(self, args: Sequence[str]) -> tuple[str, ...]:
        expect_count(args, 0, "VERSION")
        return FirmwareInfo(self.firmware_id, PROTOCOL_VERSION, self.n_chambers,
                            self.watchdog_ms).to_words()

    def _limits(self, args: Sequence[str]) -> tuple[str, ...]:
        expect_count(args, 0, "LIMITS")
        lim = self.limits
        return FirmwareLimits(lim.min_pressure_kpa, lim.max_pressure_kpa, lim.stage_min_mm,
                              lim.stage_max_mm).to_words()

    def _status(self, args: Sequence[str]) -> tuple[str, ...]:
        expect_count(args, 0, "STATUS")
        return FirmwareStatus(
            estop_latched=self.estop_latched,
            stage_homed=self.stage.homed,
            stage_moving=self.stage.moving,
            time_s=self.clock_s,
            stage_mm=self.stage.position_mm,
            targets_kpa=self.targets_kpa,
            pressures_kpa=tuple(float(p) for p in self._sensor_kpa),
            vented=self._vented,
            latch_reason=self._latch,
            sensor_faults=self._sensor_faults,
        ).to_words()

    def _pset(self, args: Sequence[str]) -> tuple[str, ...]:
        targets = parse_values(args, self.n_chambers, "PSET target_kpa")
        self._refuse_if_latched(Verb.PSET)
        lim = self.limits
        checked = lim.check_pressures(
            [_beyond_if_rounded(w, q, (lim.min_pressure_kpa, lim.max_pressure_kpa))
             for w, q in zip(args, targets, strict=True)]) + 0.0  # -0 is 0, as on the Uno
        if self._pump_faults_left > 0:
            self._pump_faults_left -= 1
            raise PumpFaultError(f"pump fault: {self._pump_fault_message}")
        self.plant.set_pressure_targets_kpa(checked.copy())
        self._targets_kpa = checked
        self._vented = False
        low, high = self.target_extremes_kpa
        self.target_extremes_kpa = (min(low, float(checked.min())),
                                    max(high, float(checked.max())))
        return format_values(checked, KPA_DECIMALS)

    def _pread(self, args: Sequence[str]) -> tuple[str, ...]:
        expect_count(args, 0, "PREAD")
        self._check_sensors()
        return format_values(self._sensor_kpa, KPA_DECIMALS)

    def _move(self, args: Sequence[str]) -> tuple[str, ...]:
        (x_mm,) = parse_values(args, 1, "MOVE position_mm")
        self._refuse_if_latched(Verb.MOVE)
        lim = self.limits
        x_mm = _beyond_if_rounded(args[0], x_mm, (lim.stage_min_mm, lim.stage_max_mm))
        self.stage.move_to_mm(lim.check_stage(x_mm))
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
        self._trip(LatchReason.ESTOP)
        return ()

    def _reset(self, args: Sequence[str]) -> tuple[str, ...]:
        expect_count(args, 0, "RESET")
        self._check_sensors()
        self._sensor_faults = 0
        if self.estop_latched:
            log.info("RESET: latch (%s) cleared", self._latch)
        self._set_latch(LatchReason.NONE)
        return ()

    def _tick(self, args: Sequence[str]) -> tuple[str, ...]:
        if self._mode is ClockMode.REAL:
            raise TickRefusedError("TICK needs the ticked clock (this emulator runs in real "
                                   "time)")
        expect_count(args, 1, "TICK")
        duration_ms = parse_int(args[0], "TICK duration_ms", 0, MAX_TICK_MS)
        left_s = duration_ms / 1000.0
        while left_s > 1e-12:
            dt_s = min(self.tick_s, left_s)
            self._control_step(dt_s)
            left_s -= dt_s
        if duration_ms:
            self._sample_sensors()
        self._clock_ms += duration_ms
        return (format_number(self.clock_s, S_DECIMALS),)

    # ----------------------------------------------------------------- pty
    def start(self) -> str:
        """Serve a new pty from daemon threads (see hardware.firmware.serving); its path."""
        if self._server is not None:
            raise DeviceConnectionError("firmware emulator already started")
        self._server = PtyServer(self)
        return self._server.start()

    def stop(self) -> None:
        """Stop serving and close the pty (the driver's port then reports it lost)."""
        if self._server is not None:
            self._server.stop()
            self._server: PtyServer | None = None

    def __enter__(self) -> FirmwareEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _beyond_if_rounded(word: str, value: float, limits: tuple[float, float]) -> float:
    """`value` (the float of `word`), moved one ulp off a limit it landed on only by
    rounding: 60.00000000000000001 kPa is then refused as beyond 60, as the Uno's exact
    decimal comparison refuses it. Every other value is left as it is."""
    if value not in limits or Decimal(word) == Decimal(value):
        return value
    return math.nextafter(value, math.inf if Decimal(word) > Decimal(value) else -math.inf)
