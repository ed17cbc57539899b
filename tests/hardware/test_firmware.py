"""The emulated firmware: every command, its own limit checks, the e-stop latch, and the
driver talking to it over a real pseudo-terminal."""

from __future__ import annotations

import dataclasses
import re
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from hardware.driver import RigDriver
from hardware.errors import (
    ConfigError,
    DeviceConnectionError,
    EStopLatchedError,
    SafetyLimitError,
    StageBusyError,
    StageNotHomedError,
)
from hardware.firmware import ClockMode, FirmwareEmulator, LineReader
from hardware.limits import SafetyLimits
from hardware.protocol import (
    MAX_REQUEST_BYTES,
    MAX_TICK_MS,
    ErrorCode,
    FirmwareInfo,
    FirmwareLimits,
    FirmwareStatus,
    LatchReason,
    Reply,
    Request,
    StageState,
    encode_frame,
)
from hardware.stage import LinearStage, StageConfig

DOC = Path(__file__).resolve().parents[2] / "docs" / "protocol.md"


class FakePlant:
    """The plant's firmware-facing API: first-order pumps and a record of every call."""

    def __init__(self, n_chambers: int = 2) -> None:
        self.targets_kpa = np.zeros(n_chambers)
        self.pressures_kpa = np.zeros(n_chambers)
        self.steps_s: list[float] = []
        self.carriage_mm: list[float] = []
        self.vents = 0

    @property
    def time_s(self) -> float:
        return float(sum(self.steps_s))

    def set_pressure_targets_kpa(self, targets_kpa: np.ndarray) -> None:
        self.targets_kpa = np.array(targets_kpa, dtype=float)

    def vent(self) -> None:
        self.vents += 1
        self.targets_kpa[:] = 0.0
        self.pressures_kpa[:] = 0.0

    def step(self, dt_s: float) -> None:
        self.steps_s.append(dt_s)
        self.pressures_kpa += (self.targets_kpa - self.pressures_kpa) * min(1.0, dt_s / 0.3)

    def sensor_pressures_kpa(self) -> np.ndarray:
        return self.pressures_kpa + 0.001

    def true_pressures_kpa(self) -> np.ndarray:
        return self.pressures_kpa.copy()

    def set_stage_carriage_mm(self, x_mm: float) -> None:
        self.carriage_mm.append(x_mm)


def make_firmware(plant: FakePlant | None = None, *, watchdog_ms: int = 2000,
                  clock: FakeClock | None = None, clock_mode: ClockMode = ClockMode.TICKED,
                  **stage: float) -> FirmwareEmulator:
    return FirmwareEmulator(plant or FakePlant(), LinearStage(StageConfig(**stage)),
                            SafetyLimits(), tick_s=0.01, watchdog_ms=watchdog_ms,
                            clock_mode=clock_mode, monotonic=clock or time.monotonic)


class FakeClock:
    """A monotonic clock that moves only when told to."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


class Host:
    """Sends framed requests straight to `respond` with increasing seq numbers."""

    def __init__(self, firmware: FirmwareEmulator) -> None:
        self.firmware = firmware
        self.seq = 0

    def send(self, verb: str, *args: str) -> Reply:
        self.seq += 1
        reply = Reply.decode(self.firmware.respond(Request(self.seq, verb, args).encode()))
        assert reply.seq == self.seq
        return reply

    def ok(self, verb: str, *args: str) -> tuple[str, ...]:
        reply = self.send(verb, *args)
        assert reply.ok, reply
        return reply.values


@pytest.fixture
def host() -> Host:
    return Host(make_firmware())


# ----------------------------------------------------------------- commands
def test_version_names_the_firmware_protocol_chambers_and_watchdog(host: Host) -> None:
    info = FirmwareInfo.from_words(host.ok("VERSION"))
    assert info.protocol_version == 2 and info.n_chambers == 2 and info.watchdog_ms == 2000
    assert info.firmware_id.startswith("catheter-sim-fw-")
    short = Host(make_firmware(watchdog_ms=300))
    assert FirmwareInfo.from_words(short.ok("VERSION")).watchdog_ms == 300


def test_limits_reports_the_firmwares_own_hard_limits(host: Host) -> None:
    assert FirmwareLimits.from_words(host.ok("LIMITS")) == FirmwareLimits(0.0, 60.0, -5.0, 40.0)
    own = SafetyLimits(max_pressure_kpa=45.0, stage_min_mm=-2.0, stage_max_mm=30.0)
    narrow = Host(FirmwareEmulator(FakePlant(), LinearStage(StageConfig()), own))
    assert FirmwareLimits.from_words(narrow.ok("LIMITS")) == FirmwareLimits(0.0, 45.0, -2.0, 30.0)


def test_pset_sets_the_plant_targets_and_status_reports_them(host: Host) -> None:
    assert host.ok("PSET", "12.500", "30.000") == ("12.500", "30.000")
    plant = host.firmware.plant
    np.testing.assert_array_equal(plant.targets_kpa, [12.5, 30.0])
    host.ok("TICK", "1000")
    status = FirmwareStatus.from_words(host.ok("STATUS"))
    assert status.targets_kpa == (12.5, 30.0)
    assert status.time_s == 1.0 and not status.estop_latched
    np.testing.assert_allclose(status.pressures_kpa, plant.sensor_pressures_kpa(), atol=5e-4)
    pread = np.array([float(w) for w in host.ok("PREAD")])
    np.testing.assert_allclose(pread, plant.sensor_pressures_kpa(), atol=5e-4)


def test_vent_latches_until_reset(host: Host) -> None:
    firmware = host.firmware
    host.ok("PSET", "40.000", "40.000")
    host.ok("HOME")
    vents = firmware.plant.vents  # power-up opened the valves once already
    host.ok("VENT")
    assert firmware.plant.vents == vents + 1 and firmware.estop_latched
    assert not firmware.stage.moving and not firmware.stage.homed  # homing interrupted
    for verb, args in (("PSET", ("1.000", "1.000")), ("MOVE", ("1.0",)), ("HOME", ())):
        reply = host.send(verb, *args)
        assert reply.code is ErrorCode.ESTOP_LATCHED, verb
    assert host.ok("TICK", "100")  # time still passes while latched
    status = FirmwareStatus.from_words(host.ok("STATUS"))
    assert status.estop_latched and status.targets_kpa == (0.0, 0.0)
    assert status.latch_reason is LatchReason.ESTOP and status.vented
    host.ok("VENT")  # venting again is always allowed
    host.ok("RESET")
    assert host.ok("PSET", "1.000", "2.000") == ("1.000", "2.000")


def test_the_stage_homes_moves_and_reports_through_the_firmware(host: Host) -> None:
    assert host.send("MOVE", "5.0").code is ErrorCode.NOT_HOMED
    host.ok("HOME")
    assert host.send("MOVE", "5.0").code is ErrorCode.BUSY
    host.ok("TICK", "1000")
    assert StageState.from_words(host.ok("SREAD")) == StageState(0.0, 0.0, False, True)
    assert host.ok("MOVE", "10.0013") == ("10.0025",)  # nearest of 400 microsteps per mm
    host.ok("TICK", "500")
    state = StageState.from_words(host.ok("SREAD"))
    assert state.moving and state.position_mm == pytest.approx(5.0)  # 10 mm/s
    host.ok("TICK", "1000")
    assert StageState.from_words(host.ok("SREAD")) == StageState(10.0025, 10.0025, False, True)
    # the plant's base follows the carriage, which lags the motor by the backlash
    assert host.firmware.plant.carriage_mm[-1] == pytest.approx(10.0025 - 0.1)


def test_tick_advances_plant_and_stage_in_substeps_on_the_virtual_clock(host: Host) -> None:
    plant = host.firmware.plant
    assert host.ok("TICK", "35") == ("0.035",)
    assert plant.steps_s == pytest.approx([0.01, 0.01, 0.01, 0.005])
    assert len(plant.carriage_mm) == 1 + 4  # synced at power-up and before every substep
    assert host.ok("TICK", str(MAX_TICK_MS)) == ("1.035",)
    assert plant.time_s == pytest.approx(1.035)
    assert host.send("TICK", str(MAX_TICK_MS + 1)).code is ErrorCode.BAD_ARGUMENT
    assert host.send("TICK", "-5").code is ErrorCode.BAD_ARGUMENT


def test_a_repeated_request_is_answered_from_memory_without_acting_twice() -> None:
    firmware = make_firmware()
    line = Request(7, "TICK", ("500",)).encode()
    first = firmware.respond(line)
    assert firmware.respond(line) == first
    assert firmware.clock_s == 0.5 and firmware.plant.time_s == pytest.approx(0.5)
    firmware.respond(Request(8, "TICK", ("500",)).encode())  # a new seq is a new request
    assert firmware.clock_s == 1.0


@pytest.mark.parametrize(
    ("line", "code"),
    [
        (b"5 PREAD*00\n", ErrorCode.CHECKSUM),
        (b"5 PREAD\n", ErrorCode.MALFORMED),
        (b"5 PR\x00AD*00\n", ErrorCode.MALFORMED),
        (encode_frame(0, ("PREAD",)), ErrorCode.MALFORMED),  # seq 0 is not a request's
        (b"5 PSET " + b"1" * 100 + b"*00\n", ErrorCode.MALFORMED),
    ],
)
def test_unreadable_lines_get_an_error_with_seq_zero(line: bytes, code: ErrorCode) -> None:
    firmware = make_firmware()
    reply = Reply.decode(firmware.respond(line))
    assert (reply.seq, reply.code) == (0, code)
    np.testing.assert_array_equal(firmware.plant.targets_kpa, [0.0, 0.0])


def test_a_handler_bug_is_answered_as_internal_and_the_firmware_goes_on() -> None:
    class BrokenPlant(FakePlant):
        def set_pressure_targets_kpa(self, targets_kpa: np.ndarray) -> None:
            raise ZeroDivisionError("pump bus")

    host = Host(make_firmware(BrokenPlant()))
    reply = host.send("PSET", "1.000", "1.000")
    assert reply.code is ErrorCode.INTERNAL and "ZeroDivisionError: pump bus" in reply.message
    assert host.ok("VERSION")


def test_bad_tick_lengths_are_refused() -> None:
    with pytest.raises(ConfigError, match="tick_s"):
        FirmwareEmulator(FakePlant(), LinearStage(StageConfig()), SafetyLimits(), tick_s=0.0)


# ----------------------------------------------------------------- line assembly
def test_line_reader_joins_partial_lines_and_splits_runs() -> None:
    reader = LineReader()
    assert reader.feed(b"1 VERS") == []
    assert reader.feed(b"ION*AB\n2 PRE") == [b"1 VERSION*AB\n"]
    assert reader.feed(b"AD*CD\n3 X*00\n") == [b"2 PREAD*CD\n", b"3 X*00\n"]


def test_line_reader_judges_a_line_in_one_chunk_as_the_uart_does() -> None:
    reader = LineReader()
    longest = b"7" * MAX_REQUEST_BYTES + b"\n"  # seen whole, refused by its length later
    assert reader.feed(longest) == [longest]
    assert reader.feed(b"7" + longest + b"1 PREAD*00\n") == [None, b"1 PREAD*00\n"]


def test_line_reader_drops_an_overlong_line_once_and_recovers() -> None:
    reader = LineReader()
    assert reader.feed(b"7" * (MAX_REQUEST_BYTES + 1)) == [None]
    assert reader.feed(b"7" * 500) == []
    assert reader.feed(b"777\n1 PREAD*00\n") == [b"1 PREAD*00\n"]


# ----------------------------------------------------------------- over the pty
@pytest.fixture
def pty_firmware() -> Iterator[tuple[FirmwareEmulator, str]]:
    firmware = make_firmware(power_on_mm=3.0)
    path = firmware.start()
    try:
        yield firmware, path
    finally:
        firmware.stop()


def test_driver_and_firmware_end_to_end(pty_firmware: tuple[FirmwareEmulator, str]) -> None:
    firmware, path = pty_firmware
    with RigDriver(path, SafetyLimits(), timeout_s=2.0) as driver:
        assert driver.version() == firmware.firmware_id and driver.n_chambers == 2
        driver.set_pressures_kpa([20.0, 45.0])
        assert driver.advance_sim_time_s(2.5) == 2.5
        np.testing.assert_allclose(driver.read_pressures_kpa(), [20.0, 45.0], atol=0.05)
        with pytest.raises(StageNotHomedError, match="NOT_HOMED"):
            driver.move_stage_mm(10.0)
        driver.home_stage()
        with pytest.raises(StageBusyError, match="BUSY"):
            driver.move_stage_mm(10.0)
        driver.advance_sim_time_s(1.0)
        driver.move_stage_mm(10.0)
        driver.advance_sim_time_s(2.0)
        assert driver.read_stage() == StageState(10.0, 10.0, False, True)
        assert firmware.plant.carriage_mm[-1] == pytest.approx(9.9)
        with pytest.raises(SafetyLimitError):
            driver.set_pressures_kpa([61.0, 0.0])  # refused by the driver itself
        driver.vent()
        with pytest.raises(EStopLatchedError, match="ESTOP_LATCHED"):
            driver.set_pressures_kpa([1.0, 1.0])
        with pytest.raises(EStopLatchedError):
            driver.move_stage_mm(5.0)
        assert driver.status().estop_latched
        driver.reset_estop()
        driver.set_pressures_kpa([1.0, 1.0])
        status = driver.status()
        assert status.targets_kpa == (1.0, 1.0) and status.time_s == 5.5
        assert status.stage_homed  # a vent during a move keeps the homing


def test_threads_share_one_driver(pty_firmware: tuple[FirmwareEmulator, str]) -> None:
    failures: list[BaseException] = []
    with RigDriver(pty_firmware[1], SafetyLimits(), timeout_s=2.0) as driver:
        def work(kpa: float) -> None:
            try:
                for _ in range(40):
                    driver.set_pressures_kpa([kpa, kpa])
                    assert driver.read_pressures_kpa().shape == (2,)
                    driver.advance_sim_time_s(0.01)
            except BaseException as e:  # collected: a thread's assert must fail the test
                failures.append(e)

        threads = [threading.Thread(target=work, args=(k,)) for k in (10.0, 20.0, 30.0)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        assert not failures
        assert driver.status().time_s == pytest.approx(1.2)


def test_a_stopped_firmware_is_a_lost_port(pty_firmware: tuple[FirmwareEmulator, str]) -> None:
    firmware, path = pty_firmware
    driver = RigDriver(path, SafetyLimits(), timeout_s=2.0)
    driver.open()
    firmware.stop()
    with pytest.raises(DeviceConnectionError, match="lost"):
        driver.status()
    driver.close()


def test_a_second_start_is_refused(pty_firmware: tuple[FirmwareEmulator, str]) -> None:
    with pytest.raises(DeviceConnectionError, match="already started"):
        pty_firmware[0].start()


def doc_rows() -> dict[str, str]:
    """The example table: the request without its CRC -> the reply line, as on the page."""
    rows = re.findall(r"^\| `([^`]+)`[^|]*\| `([^`]+)` \|$", DOC.read_text(), re.MULTILINE)
    return {request: reply for request, reply in rows}


def test_the_spec_examples_are_what_the_firmware_answers() -> None:
    rows = doc_rows()
    firmware = make_firmware()  # fresh: not homed, not latched
    by_verb = {r.split("*")[0]: r for r in rows}

    def replay(request: str) -> None:
        line = by_verb[request]
        assert firmware.respond(line.encode() + b"\n").decode() == rows[line] + "\n", request

    replay("2 LIMITS")
    for request in ("13 PSET 75.000 10.000", "15 MOVE 5.0000", "16 FLY", "5 HOME", "7 VENT",
                    "14 PSET 1.000 1.000", "8 RESET", "9 TICK 500"):
        replay(request)
    assert firmware.respond(b"3 PREAD*00\n").decode() == rows["3 PREAD*00"] + "\n"
    assert firmware.respond(b"3 PREAD\n").decode() == rows["3 PREAD"] + "\n"
    firmware.fail_sensor(2)
    replay("17 PREAD")
    replay("18 RESET")
    firmware.restore_sensor(2)
    firmware.inject_pump_fault()
    replay("19 PSET 10.000 10.000")
    firmware.set_clock_mode(ClockMode.REAL)
    replay("20 TICK 500")
    # VERSION: the same fields (the id carries the installed software version)
    version = Reply.decode(rows[by_verb["1 VERSION"]].encode() + b"\n")
    mine = Reply.decode(firmware.respond(by_verb["1 VERSION"].encode() + b"\n"))
    assert FirmwareInfo.from_words(version.values) == dataclasses.replace(
        FirmwareInfo.from_words(mine.values), firmware_id="catheter-sim-fw-0.1.0")
    # the STATUS examples parse, and the watchdog one says what it shows
    latched = FirmwareStatus.from_words(Reply.decode(rows[by_verb["4 STATUS"]].encode()
                                                     + b"\n").values)
    assert latched.latch_reason is LatchReason.WATCHDOG and latched.vented
    assert latched.targets_kpa == (0.0, 0.0)


class DropsFirstTickReply(FirmwareEmulator):
    """Acts on every request but loses the reply to the first TICK, as a noisy line would."""

    lost = 0

    def respond(self, line: bytes) -> bytes:
        reply = super().respond(line)
        if b" TICK " in line and not self.lost:
            self.lost += 1
            return b""
        return reply


def test_a_retried_tick_after_a_lost_reply_advances_the_clock_once() -> None:
    firmware = DropsFirstTickReply(FakePlant(), LinearStage(StageConfig()), SafetyLimits())
    path = firmware.start()
    try:
        with RigDriver(path, SafetyLimits(), timeout_s=0.2, retries=1) as driver:
            assert driver.advance_sim_time_s(0.3) == pytest.approx(0.3)
            assert firmware.lost == 1 and firmware.clock_s == pytest.approx(0.3)
            assert firmware.plant.time_s == pytest.approx(0.3)
    finally:
        firmware.stop()
