"""The driver against listed exchanges: wire forms, retries, stale replies, errors, safety."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from hardware.driver import FirmwareError, RigDriver
from hardware.errors import (
    ConfigError,
    DeviceConnectionError,
    DeviceTimeoutError,
    EStopLatchedError,
    ProtocolError,
    SafetyLimitError,
    StageBusyError,
    StageNotHomedError,
)
from hardware.limits import SafetyLimits
from hardware.protocol import (
    MAX_REQUEST_BYTES,
    SEQ_MAX,
    SEQ_MIN,
    CommandArgumentError,
    FirmwareStatus,
    LatchReason,
    StageState,
    decode_frame,
    encode_frame,
)
from hardware.transport import PORT_LOST, ReplayTransport

# a long watchdog: the keepalive (every watchdog_ms / 4 of silence) stays out of the listings
HANDSHAKE = (("VERSION", "OK test-fw-1.2 2 2 60000"),
             ("LIMITS", "OK 0.000 60.000 -5.0000 40.0000"))


_OPENED: list[RigDriver] = []


@pytest.fixture(autouse=True)
def _close_drivers() -> Iterator[None]:
    """Close every driver a test opened, so no keepalive outlives its test."""
    yield
    while _OPENED:
        _OPENED.pop().close()


def open_driver(*exchanges, retries: int = 2, limits: SafetyLimits | None = None
                ) -> tuple[RigDriver, ReplayTransport]:
    """A driver opened on a replayed exchange (the VERSION + LIMITS handshake first)."""
    transport = ReplayTransport([*HANDSHAKE, *exchanges])
    driver = RigDriver("replay", limits or SafetyLimits(), timeout_s=0.05, retries=retries,
                       transport=transport)
    driver.open()
    _OPENED.append(driver)
    return driver, transport


def seqs(transport: ReplayTransport) -> list[int]:
    return [decode_frame(line, MAX_REQUEST_BYTES).seq for line in transport.written]


def test_open_learns_the_firmware_and_its_chamber_count() -> None:
    driver, transport = open_driver()
    assert driver.is_open and driver.version() == "test-fw-1.2" and driver.n_chambers == 2
    assert driver.watchdog_ms == 60000
    assert driver.firmware_limits.max_pressure_kpa == 60.0
    assert transport.written == [encode_frame(SEQ_MIN, ("VERSION",), MAX_REQUEST_BYTES),
                                 encode_frame(SEQ_MIN + 1, ("LIMITS",), MAX_REQUEST_BYTES)]
    driver.close()
    assert not driver.is_open and not transport.is_open
    transport.assert_all_used()


def test_every_command_has_its_wire_form_and_parsed_reply() -> None:
    status = FirmwareStatus(False, True, False, 2.5, 10.0, (10.0, 20.5), (9.9, 20.1), False,
                            LatchReason.NONE, 0)
    driver, transport = open_driver(
        ("PSET 10.000 20.500", "OK 10.000 20.500"),
        ("PREAD", "OK 9.900 20.125"),
        ("MOVE 12.3457", "OK 12.3450"),
        ("HOME", "OK"),
        ("SREAD", " ".join(("OK", *StageState(3.0, 12.345, True, True).to_words()))),
        ("STATUS", " ".join(("OK", *status.to_words()))),
        ("VENT", "OK"),
        ("RESET", "OK"),
        ("TICK 500", "OK 3.000"),
    )
    driver.set_pressures_kpa(np.array([10.0, 20.5]))
    np.testing.assert_array_equal(driver.read_pressures_kpa(), [9.9, 20.125])
    driver.move_stage_mm(12.34567)
    driver.home_stage()
    assert driver.read_stage() == StageState(3.0, 12.345, True, True)
    assert driver.status() == status
    driver.vent()
    driver.reset_estop()
    assert driver.advance_sim_time_s(0.5) == 3.0
    transport.assert_all_used()
    assert seqs(transport) == list(range(1, 12))


def test_long_waits_go_out_as_several_ticks() -> None:
    driver, transport = open_driver(("TICK 1000", "OK 1.000"), ("TICK 1000", "OK 2.000"),
                                    ("TICK 501", "OK 2.501"))
    assert driver.advance_sim_time_s(2.5007) == pytest.approx(2.501)
    transport.assert_all_used()


def test_a_zero_wait_reads_the_clock() -> None:
    driver, transport = open_driver(("TICK 0", "OK 7.250"))
    assert driver.advance_sim_time_s(0.0) == 7.25
    transport.assert_all_used()


@pytest.mark.parametrize("dt_s", [-0.1, float("nan"), float("inf")])
def test_bad_waits_are_refused_before_sending(dt_s: float) -> None:
    driver, transport = open_driver()
    with pytest.raises(CommandArgumentError, match="dt_s"):
        driver.advance_sim_time_s(dt_s)
    assert len(transport.written) == 2


def test_stale_replies_are_dropped_and_read_again() -> None:
    stale = encode_frame(SEQ_MIN, ("OK", "55.000", "55.000"))  # the handshake's seq
    fresh = encode_frame(SEQ_MIN + 2, ("OK", "1.000", "2.000"))
    driver, transport = open_driver(("PREAD", stale + fresh))
    np.testing.assert_array_equal(driver.read_pressures_kpa(), [1.0, 2.0])
    assert len(transport.written) == 3  # no retry was needed


def test_a_timeout_resends_the_same_line() -> None:
    driver, transport = open_driver(("PREAD", None), ("PREAD", "OK 1.000 2.000"))
    np.testing.assert_array_equal(driver.read_pressures_kpa(), [1.0, 2.0])
    assert transport.written[2] == transport.written[3]
    transport.assert_all_used()


def test_timeouts_beyond_the_retries_raise() -> None:
    driver, transport = open_driver(*[("PSET 1.000 2.000", None)] * 3, retries=2)
    with pytest.raises(DeviceTimeoutError, match="PSET failed after 3 attempts"):
        driver.set_pressures_kpa([1.0, 2.0])
    transport.assert_all_used()


def test_no_retries_means_one_attempt() -> None:
    driver, transport = open_driver(("PREAD", None), retries=0)
    with pytest.raises(DeviceTimeoutError, match="after 1 attempts"):
        driver.read_pressures_kpa()
    transport.assert_all_used()


@pytest.mark.parametrize(
    "bad_reply",
    [
        b"2 OK 1.000 2.000*00\n",  # wrong checksum
        encode_frame(0, ("ERR", "1", "checksum", "mismatch")),  # our line reached it garbled
        encode_frame(0, ("ERR", "2", "no", "checksum")),
    ],
)
def test_garbled_replies_and_unreadable_requests_are_retried(bad_reply: bytes) -> None:
    driver, transport = open_driver(("PREAD", bad_reply), ("PREAD", "OK 1.000 2.000"))
    np.testing.assert_array_equal(driver.read_pressures_kpa(), [1.0, 2.0])
    transport.assert_all_used()


def test_a_reply_cut_by_the_deadline_is_kept_and_completed_on_the_retry() -> None:
    """A slow link delivers part of a line before the deadline and the rest after it: the
    part is kept, and the retry (the same seq) takes the whole line, not a garbled tail."""
    whole = encode_frame(3, ("OK", "1.000", "2.000"))  # PREAD is the third request
    driver, transport = open_driver(("PREAD", whole[:7]), ("PREAD", whole[7:]))
    np.testing.assert_array_equal(driver.read_pressures_kpa(), [1.0, 2.0])
    transport.assert_all_used()


def test_persistently_garbled_replies_raise_a_protocol_error() -> None:
    driver, _ = open_driver(*[("PREAD", b"2 OK*00\n")] * 3)
    with pytest.raises(ProtocolError, match="checksum mismatch"):
        driver.read_pressures_kpa()


def test_a_reply_with_the_wrong_number_of_values_is_a_protocol_error() -> None:
    driver, _ = open_driver(("PREAD", "OK 1.000"))
    with pytest.raises(ProtocolError, match="PREAD reply needs 2 fields"):
        driver.read_pressures_kpa()


def test_a_lost_port_is_reopened_once_and_the_request_resent() -> None:
    driver, transport = open_driver(("PREAD", PORT_LOST), ("PREAD", "OK 1.000 2.000"))
    np.testing.assert_array_equal(driver.read_pressures_kpa(), [1.0, 2.0])
    assert transport.opens == 2
    assert transport.written[2] == transport.written[3]


def test_a_port_lost_twice_raises() -> None:
    driver, transport = open_driver(("PREAD", PORT_LOST), ("PREAD", PORT_LOST))
    with pytest.raises(DeviceConnectionError, match="lost again after reconnecting"):
        driver.read_pressures_kpa()
    assert transport.opens == 2


@pytest.mark.parametrize(
    ("reply", "error", "match"),
    [
        ("ERR 5 target 70.0 above 60.0", SafetyLimitError, "LIMIT_EXCEEDED.*70.0 above 60.0"),
        ("ERR 6 e-stop latched", EStopLatchedError, "ESTOP_LATCHED.*e-stop latched"),
        ("ERR 7 stage is homing", StageBusyError, "BUSY"),
        ("ERR 8 stage not homed", StageNotHomedError, "NOT_HOMED"),
        ("ERR 3 unknown command", FirmwareError, "UNKNOWN_COMMAND"),
        ("ERR 9 ZeroDivisionError", FirmwareError, "INTERNAL.*ZeroDivisionError"),
        ("ERR 4 wrong count", CommandArgumentError, "BAD_ARGUMENT"),
    ],
)
def test_error_replies_raise_typed_errors_with_the_firmware_message(
        reply: str, error: type[Exception], match: str) -> None:
    driver, transport = open_driver(("MOVE 1.0000", reply))
    with pytest.raises(error, match=match):
        driver.move_stage_mm(1.0)
    transport.assert_all_used()  # an error reply is an answer: never retried


@pytest.mark.parametrize(
    "targets",
    [[60.5, 0.0], [10.0, -0.1], [float("nan"), 1.0], [1.0, float("inf")], [1e9, 1e9]],
)
def test_pressure_targets_beyond_the_limits_are_refused_before_a_byte_is_sent(
        targets: list[float]) -> None:
    driver, transport = open_driver()
    with pytest.raises(SafetyLimitError):
        driver.set_pressures_kpa(targets)
    assert len(transport.written) == 2  # only the handshake


def test_the_driver_uses_its_own_limits() -> None:
    driver, transport = open_driver(limits=SafetyLimits(max_pressure_kpa=30.0))
    with pytest.raises(SafetyLimitError, match=r"\[0.0, 30.0\] kPa"):
        driver.set_pressures_kpa([35.0, 0.0])
    assert len(transport.written) == 2


def test_the_wrong_number_of_targets_is_refused_before_sending() -> None:
    driver, transport = open_driver()
    with pytest.raises(CommandArgumentError, match="3 pressure targets given"):
        driver.set_pressures_kpa([1.0, 2.0, 3.0])
    assert len(transport.written) == 2


@pytest.mark.parametrize("x_mm", [-5.5, 40.5, float("nan")])
def test_stage_targets_beyond_the_limits_are_refused_before_sending(x_mm: float) -> None:
    driver, transport = open_driver()
    with pytest.raises(SafetyLimitError):
        driver.move_stage_mm(x_mm)
    assert len(transport.written) == 2


def test_commands_before_open_are_refused() -> None:
    driver = RigDriver("replay", SafetyLimits(), transport=ReplayTransport([]))
    with pytest.raises(DeviceConnectionError, match="call open"):
        driver.read_pressures_kpa()


def test_a_firmware_speaking_another_protocol_is_refused_and_the_port_closed() -> None:
    transport = ReplayTransport([("VERSION", "OK old-fw 1 2")])  # a version-1 reply
    driver = RigDriver("replay", SafetyLimits(), timeout_s=0.05, transport=transport)
    with pytest.raises(FirmwareError, match="old-fw speaks protocol 1, this driver 2"):
        driver.open()
    assert not transport.is_open and not driver.is_open


def test_a_silent_device_fails_to_open_with_a_timeout() -> None:
    transport = ReplayTransport([("VERSION", None)] * 2)
    driver = RigDriver("replay", SafetyLimits(), timeout_s=0.05, retries=1, transport=transport)
    with pytest.raises(DeviceTimeoutError, match="VERSION failed after 2 attempts"):
        driver.open()
    assert not transport.is_open


def test_sequence_numbers_increment_and_wrap() -> None:
    n = SEQ_MAX + 2
    driver, transport = open_driver(*[("TICK 0", "OK 0.000")] * n)
    for _ in range(n):
        driver.advance_sim_time_s(0.0)
    numbers = seqs(transport)
    assert numbers[:3] == [1, 2, 3]
    assert numbers[SEQ_MAX - 1:SEQ_MAX + 3] == [SEQ_MAX, SEQ_MIN, SEQ_MIN + 1, SEQ_MIN + 2]
    assert min(numbers) == SEQ_MIN


def test_a_pyserial_url_is_accepted_as_the_port() -> None:
    # loop:// echoes what the driver writes: a port that answers with the request itself
    driver = RigDriver("loop://", SafetyLimits(), timeout_s=0.05, retries=1)
    with pytest.raises(ProtocolError, match="neither 'OK ...' nor 'ERR"):
        driver.open()


def test_an_unopenable_port_is_a_connection_error() -> None:
    driver = RigDriver("/dev/does-not-exist", SafetyLimits())
    with pytest.raises(DeviceConnectionError, match="cannot open serial port"):
        driver.open()


@pytest.mark.parametrize(("timeout_s", "retries"), [(0.0, 2), (float("nan"), 2), (0.5, -1)])
def test_bad_driver_settings_are_refused(timeout_s: float, retries: int) -> None:
    with pytest.raises(ConfigError):
        RigDriver("loop://", SafetyLimits(), timeout_s=timeout_s, retries=retries)
