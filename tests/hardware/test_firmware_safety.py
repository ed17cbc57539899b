"""Protocol version 2 in the emulated firmware: vent valves, the watchdog, sensor and pump
faults, the latch kept across a reset, the two clocks, and a VENT that acts mid-TICK."""

from __future__ import annotations

import time

import numpy as np
import pytest
import serial

from hardware.errors import ConfigError
from hardware.firmware import ClockMode, FirmwareEmulator
from hardware.limits import SafetyLimits
from hardware.protocol import (
    MAX_REQUEST_BYTES,
    ErrorCode,
    FirmwareStatus,
    LatchReason,
    Reply,
    Request,
    StageState,
    encode_frame,
)
from hardware.stage import LinearStage, StageConfig
from tests.hardware.test_firmware import FakeClock, FakePlant, Host, make_firmware


def status(host: Host) -> FirmwareStatus:
    return FirmwareStatus.from_words(host.ok("STATUS"))


# ----------------------------------------------------------------- vent valves
def test_power_up_vents_a_pset_closes_the_valves_and_zero_is_a_normal_target() -> None:
    host = Host(make_firmware())
    first = status(host)
    assert first.vented and first.latch_reason is LatchReason.NONE and not first.estop_latched
    host.ok("PSET", "0.000", "0.000")
    assert not status(host).vented  # zero targets regulate with the valves closed
    host.ok("PSET", "20.000", "10.000")
    host.ok("VENT")
    vented = status(host)
    assert vented.vented and vented.latch_reason is LatchReason.ESTOP
    host.ok("RESET")
    after_reset = status(host)
    assert after_reset.vented and not after_reset.estop_latched  # RESET re-pressurises nothing
    host.ok("PSET", "5.000", "5.000")
    assert not status(host).vented


# ----------------------------------------------------------------- watchdog
def watched(watchdog_ms: int = 300) -> tuple[Host, FakeClock]:
    clock = FakeClock()
    return Host(make_firmware(watchdog_ms=watchdog_ms, clock=clock)), clock


def test_the_watchdog_vents_stops_and_latches_after_silence_while_energised() -> None:
    host, clock = watched()
    firmware = host.firmware
    host.ok("HOME")
    host.ok("TICK", "1000")
    host.ok("MOVE", "30.0")
    host.ok("PSET", "40.000", "20.000")
    clock.now += 0.29
    firmware.service()
    assert not firmware.estop_latched  # 290 ms of silence: not yet
    clock.now += 0.02
    firmware.service()
    assert firmware.latch_reason is LatchReason.WATCHDOG
    assert firmware.targets_kpa == (0.0, 0.0) and firmware.plant.targets_kpa.tolist() == [0, 0]
    assert not firmware.stage.moving and firmware.vented
    latched = status(host)
    assert latched.estop_latched and latched.latch_reason is LatchReason.WATCHDOG
    assert host.send("PSET", "1.000", "1.000").code is ErrorCode.ESTOP_LATCHED
    host.ok("RESET")
    assert not status(host).estop_latched


def test_the_watchdog_sleeps_while_the_rig_is_not_energised() -> None:
    host, clock = watched()
    host.ok("PSET", "0.000", "0.000")
    clock.now += 60.0
    host.firmware.service()
    assert not host.firmware.estop_latched


def test_a_moving_stage_arms_the_watchdog() -> None:
    host, clock = watched()
    host.ok("HOME")  # homing from 0 mm: back off the switch first, so it moves for a while
    clock.now += 0.31
    host.firmware.service()
    assert host.firmware.latch_reason is LatchReason.WATCHDOG
    assert not host.firmware.stage.moving and not host.firmware.stage.homed


def test_any_decodable_line_feeds_the_watchdog_but_a_garbled_one_does_not() -> None:
    host, clock = watched()
    firmware = host.firmware
    host.ok("PSET", "10.000", "10.000")
    for _ in range(5):
        clock.now += 0.2
        assert host.send("FLY").code is ErrorCode.UNKNOWN_COMMAND  # answered ERR: still heard
        firmware.service()
    assert not firmware.estop_latched
    clock.now += 0.2
    firmware.receive(b"7 STATUS*00\n")  # bad CRC
    firmware.respond(b"7 STATUS*00\n")
    clock.now += 0.2
    firmware.service()
    assert firmware.latch_reason is LatchReason.WATCHDOG


def test_the_watchdog_time_is_checked() -> None:
    with pytest.raises(ConfigError, match="watchdog_ms"):
        make_firmware(watchdog_ms=0)


def test_the_watchdog_fires_on_wall_time_in_the_ticked_clock_over_the_pty() -> None:
    firmware = make_firmware(watchdog_ms=200)
    path = firmware.start()
    try:
        with serial.Serial(path, 115200, timeout=2.0) as port:
            port.write(Request(1, "PSET", ("30.000", "30.000")).encode())
            assert Reply.decode(port.readline()).ok
            deadline = time.monotonic() + 5.0
            while not firmware.estop_latched and time.monotonic() < deadline:
                time.sleep(0.01)
            assert firmware.latch_reason is LatchReason.WATCHDOG
            assert firmware.clock_s == 0.0  # no TICK came: the ticked clock stood still
    finally:
        firmware.stop()


# ----------------------------------------------------------------- sensor and pump faults
def test_a_failed_sensor_vents_latches_and_blocks_reset_until_it_reads_again() -> None:
    host = Host(make_firmware())
    firmware = host.firmware
    host.ok("PSET", "30.000", "20.000")
    host.ok("TICK", "1000")
    good = status(host).pressures_kpa
    firmware.fail_sensor(2)
    reply = host.send("PREAD")
    assert reply.code is ErrorCode.SENSOR_FAULT
    assert reply.message == "pressure sensor of chamber 2 not answering"
    host.ok("TICK", "10")  # the control loop's next read fails
    latched = status(host)
    assert latched.latch_reason is LatchReason.SENSOR and latched.vented
    assert latched.sensor_faults == 0b10 and latched.targets_kpa == (0.0, 0.0)
    assert latched.pressures_kpa[1] == good[1]  # the last good reading, marked stale
    assert latched.pressures_kpa[0] != good[0]  # chamber 1 still reads (and is venting)
    assert host.send("RESET").code is ErrorCode.SENSOR_FAULT
    assert status(host).estop_latched
    firmware.restore_sensor(2)
    host.ok("TICK", "10")
    assert status(host).sensor_faults == 0
    host.ok("RESET")
    assert not status(host).estop_latched
    assert len(host.ok("PREAD")) == 2


def test_sensor_hooks_name_a_chamber() -> None:
    with pytest.raises(ConfigError, match="chamber must be 1..2"):
        make_firmware().fail_sensor(3)


def test_a_pump_fault_is_answered_internal_and_leaves_the_targets() -> None:
    host = Host(make_firmware())
    host.ok("PSET", "10.000", "10.000")
    host.firmware.inject_pump_fault(message="chamber 2 pump stalled")
    reply = host.send("PSET", "50.000", "50.000")
    assert reply.code is ErrorCode.INTERNAL
    assert reply.message == "pump fault: chamber 2 pump stalled"
    assert host.firmware.targets_kpa == (10.0, 10.0)
    assert host.ok("PSET", "0.000", "0.000") == ("0.000", "0.000")  # the next one goes through
    assert host.firmware.target_extremes_kpa == (0.0, 10.0)


# ----------------------------------------------------------------- power cycle
def test_power_cycle_keeps_the_latch_and_its_reason_and_restarts_the_rest() -> None:
    host = Host(make_firmware(power_on_mm=3.0))
    firmware = host.firmware
    host.ok("HOME")
    host.ok("TICK", "1000")
    host.ok("MOVE", "10.0")
    host.ok("PSET", "40.000", "40.000")
    host.ok("TICK", "500")
    host.ok("VENT")
    carriage = firmware.stage.carriage_mm
    firmware.power_cycle()
    after = status(host)
    assert after.estop_latched and after.latch_reason is LatchReason.ESTOP and after.vented
    assert after.time_s == 0.0 and after.targets_kpa == (0.0, 0.0)
    assert StageState.from_words(host.ok("SREAD")) == StageState(0.0, 0.0, False, False)
    assert firmware.stage.carriage_mm == carriage  # the carriage stays where it stood
    host.ok("RESET")
    firmware.power_cycle()
    assert not status(host).estop_latched  # the cleared latch was written through too


def test_a_repeat_after_a_power_cycle_is_a_new_request() -> None:
    firmware = make_firmware()
    line = Request(7, "TICK", ("100",)).encode()
    firmware.respond(line)
    firmware.power_cycle()
    firmware.respond(line)
    assert firmware.clock_s == 0.1


# ----------------------------------------------------------------- clocks
def test_the_real_clock_advances_in_substeps_by_wall_time_and_refuses_tick() -> None:
    clock = FakeClock()
    host = Host(make_firmware(clock=clock, clock_mode=ClockMode.REAL))
    firmware = host.firmware
    reply = host.send("TICK", "500")
    assert reply.code is ErrorCode.UNKNOWN_COMMAND and "needs the ticked clock" in reply.message
    host.ok("PSET", "30.000", "0.000")
    clock.now += 0.255
    firmware.service()
    assert firmware.plant.steps_s == pytest.approx([0.01] * 25)
    assert firmware.clock_s == 0.25
    clock.now += 0.005  # the 5 ms left over are kept for the next beat
    firmware.service()
    assert firmware.clock_s == 0.26
    firmware.set_clock_mode(ClockMode.TICKED)
    clock.now += 10.0  # wall time while ticked does not count
    firmware.service()
    assert firmware.clock_s == 0.26
    assert host.ok("TICK", "40") == ("0.300",)
    firmware.set_clock_mode(ClockMode.REAL)
    clock.now += 0.1
    firmware.service()
    assert firmware.clock_s == pytest.approx(0.4)


def test_switching_to_ticked_applies_the_real_time_that_passed() -> None:
    clock = FakeClock()
    firmware = make_firmware(clock=clock, clock_mode=ClockMode.REAL)
    clock.now += 0.5
    firmware.set_clock_mode(ClockMode.TICKED)
    assert firmware.clock_s == 0.5


def test_the_real_clock_runs_by_itself_over_the_pty() -> None:
    firmware = make_firmware(clock_mode=ClockMode.REAL)
    firmware.start()
    try:
        time.sleep(0.3)
        assert 0.1 < firmware.clock_s < 5.0
    finally:
        firmware.stop()


# ----------------------------------------------------------------- VENT during a long TICK
class SlowPlant(FakePlant):
    """Each 10 ms substep costs 10 ms of wall time: a TICK 1000 takes about a second."""

    def step(self, dt_s: float) -> None:
        time.sleep(0.01)
        super().step(dt_s)


def test_a_vent_is_acted_on_and_answered_while_a_long_tick_runs() -> None:
    firmware = FirmwareEmulator(SlowPlant(), LinearStage(StageConfig()), SafetyLimits())
    path = firmware.start()
    try:
        with serial.Serial(path, 115200, timeout=5.0) as port:
            port.write(Request(1, "PSET", ("30.000", "30.000")).encode())
            assert Reply.decode(port.readline()).ok
            port.write(Request(2, "TICK", ("1000",)).encode())
            time.sleep(0.15)  # the TICK is running
            sent = time.monotonic()
            port.write(encode_frame(3, ("VENT",), MAX_REQUEST_BYTES))
            vent_reply = Reply.decode(port.readline())
            vent_answered = time.monotonic()
            latched_then = firmware.latch_reason
            tick_reply = Reply.decode(port.readline())
            tick_done = time.monotonic()
        assert (vent_reply.seq, vent_reply.ok, latched_then) == (3, True, LatchReason.ESTOP)
        assert (tick_reply.seq, tick_reply.ok) == (2, True)  # the TICK finished after it
        assert vent_answered < tick_done - 0.3  # vented and answered long before the TICK's end
        assert len(firmware.vent_arrivals_monotonic) == 1
        assert sent <= firmware.vent_arrivals_monotonic[0] <= vent_answered
        assert np.all(firmware.plant.targets_kpa == 0.0)  # the TICK went on with valves open
        assert firmware.clock_s == 1.0
    finally:
        firmware.stop()


def test_a_request_retried_across_a_vent_is_still_answered_from_memory() -> None:
    firmware = make_firmware()
    tick = Request(4, "TICK", ("100",)).encode()
    first = firmware.respond(tick)  # its reply is lost on the way
    assert firmware.receive(Request(5, "VENT").encode()) == Reply(5).encode()
    assert firmware.respond(tick) == first  # the retry: not a second 100 ms
    assert firmware.clock_s == 0.1 and firmware.estop_latched


def test_vent_arrivals_go_to_a_listener_too() -> None:
    heard: list[float] = []
    firmware = FirmwareEmulator(FakePlant(), LinearStage(StageConfig()), SafetyLimits(),
                                on_vent_arrival=heard.append)
    firmware.receive(Request(5, "VENT").encode())
    firmware.receive(Request(6, "STATUS").encode())
    assert heard == firmware.vent_arrivals_monotonic and len(heard) == 1


def test_a_vent_line_acts_once_and_leaves_no_pending_vent_behind() -> None:
    firmware = make_firmware()
    line = Request(5, "VENT").encode()
    firmware.receive(line)
    firmware.respond(line)
    firmware.respond(Request(6, "RESET").encode())
    firmware.respond(Request(7, "TICK", ("20",)).encode())
    assert not firmware.estop_latched  # the VENT acted once, RESET cleared it for good
