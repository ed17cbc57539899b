"""Conformance, part 1: both firmwares (the emulator on a pty in real time, the firmware in
simavr) speak protocol version 2 alike: every read, every verb's argument checks, the
number forms, the limits, the framing rules, CRC errors, over-long lines and garbage,
repeats answered from memory. Each test runs once per firmware (see rigs.py)."""

from __future__ import annotations

import random
import re

import pytest

from hardware.limits import SafetyLimits
from hardware.protocol import (
    MAX_REQUEST_BYTES,
    ErrorCode,
    FirmwareInfo,
    FirmwareLimits,
    FirmwareStatus,
    LatchReason,
    Reply,
    StageState,
    crc8,
    encode_frame,
)
from hardware.simavr import LineLink
from hardware.stage import StageConfig
from tests.firmware.rigs import Rig, home


def framed(body: bytes) -> bytes:
    return body + b"*%02X\n" % crc8(body)


def status(link: LineLink) -> FirmwareStatus:
    return FirmwareStatus.from_words(link.values("STATUS"))


# ----------------------------------------------------------------- reads
def test_version_names_the_firmware_protocol_2_and_the_watchdog(shared_rig: Rig,
                                                                shared_link: LineLink) -> None:
    info = FirmwareInfo.from_words(shared_link.values("VERSION"))
    assert info.firmware_id.startswith(shared_rig.firmware_id_prefix)  # a difference: the id
    assert (info.protocol_version, info.n_chambers, info.watchdog_ms) == (2, 2, 2000)


def test_limits_are_the_same_hard_limits_and_hold_the_hosts(shared_link: LineLink) -> None:
    values = shared_link.values("LIMITS")
    assert values == ("0.000", "60.000", "-5.0000", "40.0000")
    fw, host = FirmwareLimits.from_words(values), SafetyLimits()
    assert fw.min_pressure_kpa <= host.min_pressure_kpa <= host.max_pressure_kpa \
        <= fw.max_pressure_kpa
    assert fw.stage_min_mm <= host.stage_min_mm < host.stage_max_mm <= fw.stage_max_mm


def test_power_up_is_vented_unlatched_unhomed(rig: Rig, link: LineLink) -> None:
    words = link.values("STATUS")
    assert len(words) == 13
    s = FirmwareStatus.from_words(words)
    assert (s.estop_latched, s.stage_homed, s.stage_moving, s.stage_mm) == (False, False,
                                                                           False, 0.0)
    assert 0.0 <= s.time_s < 5.0 and s.targets_kpa == (0.0, 0.0)
    assert all(abs(p) < 1.0 for p in s.pressures_kpa)
    assert (s.vented, s.latch_reason, s.sensor_faults) == (True, LatchReason.NONE, 0)
    assert rig.valves_open() == (True, True)
    assert link.values("SREAD") == ("0.0000", "0.0000", "0", "0")
    assert len(link.values("PREAD")) == 2


# ----------------------------------------------------------------- verbs and arguments
@pytest.mark.parametrize("verb", ["VERSION", "LIMITS", "STATUS", "PREAD", "SREAD", "HOME",
                                  "VENT", "RESET"])
def test_a_verb_without_arguments_refuses_one(shared_link: LineLink, verb: str) -> None:
    reply = shared_link.ask(verb, "x")
    assert (reply.seq, reply.code) == (shared_link.seq, ErrorCode.BAD_ARGUMENT)
    assert reply.message == f"{verb} needs 0 fields, got 1: 'x'"


@pytest.mark.parametrize(("verb", "args", "message"), [
    ("PSET", ("25",), "PSET target_kpa needs 2 fields, got 1: '25'"),
    ("PSET", ("1", "2", "3"), "PSET target_kpa needs 2 fields, got 3: '1 2 3'"),
    ("PSET", ("nan", "1"), "field PSET target_kpa is not a decimal number: 'nan'"),
    ("PSET", ("1", "1e3"), "field PSET target_kpa is not a decimal number: '1e3'"),
    ("PSET", ("-", "1"), "field PSET target_kpa is not a decimal number: '-'"),
    ("PSET", ("1.2.3", "1"), "field PSET target_kpa is not a decimal number: '1.2.3'"),
    ("PSET", ("inf", "1"), "field PSET target_kpa is not a decimal number: 'inf'"),
    ("PSET", ("0x10", "1"), "field PSET target_kpa is not a decimal number: '0x10'"),
    ("MOVE", (), "MOVE position_mm needs 1 fields, got 0: ''"),
    ("MOVE", ("1e1",), "field MOVE position_mm is not a decimal number: '1e1'"),
])
def test_bad_arguments_are_refused_with_the_same_words(shared_link: LineLink, verb: str,
                                                       args: tuple[str, ...],
                                                       message: str) -> None:
    reply = shared_link.ask(verb, *args)
    assert (reply.code, reply.message) == (ErrorCode.BAD_ARGUMENT, message)
    assert status(shared_link).targets_kpa == (0.0, 0.0)


def test_unknown_verbs_keep_their_seq_and_tick_is_refused_by_both(
        shared_rig: Rig, shared_link: LineLink) -> None:
    reply = shared_link.ask("FLY")
    assert (reply.seq, reply.code, reply.message) == (shared_link.seq,
                                                      ErrorCode.UNKNOWN_COMMAND,
                                                      "unknown command FLY")
    # A difference: TICK is the emulator's ticked clock; in real time the emulator refuses it
    # in its own words, the real firmware has no such verb. Both answer ERR 3.
    reply = shared_link.ask("TICK", "500")
    assert (reply.seq, reply.code, reply.message) == (shared_link.seq,
                                                      ErrorCode.UNKNOWN_COMMAND,
                                                      shared_rig.tick_message)


def test_messages_are_cut_at_120_characters(shared_link: LineLink) -> None:
    assert shared_link.ask("F" * 80).message == "unknown command " + "F" * 80
    reply = shared_link.ask("PSET", "1", "y" * 80)
    full = "field PSET target_kpa is not a decimal number: '" + "y" * 80 + "'"
    assert reply.message == full[:120]


# ----------------------------------------------------------------- numbers and limits
def test_pset_numbers_as_the_protocol_writes_them(link: LineLink) -> None:
    for args, accepted in [
        (("60", "0"), ("60.000", "0.000")), (("+5", ".5"), ("5.000", "0.500")),
        (("5.", "-0"), ("5.000", "0.000")), (("0012.50", "1.0005"), ("12.500", "1.000")),
        (("1.0015", "0.00049"), ("1.002", "0.000")), (("-0.000", "0"), ("0.000", "0.000")),
    ]:
        assert link.values("PSET", *args) == accepted
    assert status(link).targets_kpa == (0.0, 0.0)


LIMIT_MESSAGE = re.compile(r"pressure targets \[.+\] kPa outside the safety limits "
                           r"\[0\.0+, 60\.0+\] kPa \(chamber [12]\)")


@pytest.mark.parametrize("args", [("60.001", "0"), ("0", "-0.001"), ("75.000", "10.000"),
                                  ("60.0000001", "0"), ("-0.0000001", "0"),
                                  ("60.00000000000000001", "0"), ("0", "-0.0000000000000001"),
                                  ("99999999999999999999", "0")])
def test_pset_outside_the_hard_limits_is_refused_without_acting(
        shared_rig: Rig, shared_link: LineLink, args: tuple[str, str]) -> None:
    reply = shared_link.ask("PSET", *args)
    assert reply.code is ErrorCode.LIMIT_EXCEEDED
    assert LIMIT_MESSAGE.fullmatch(reply.message), reply.message  # the numbers' form differs
    s = status(shared_link)
    assert s.targets_kpa == (0.0, 0.0) and s.vented
    assert shared_rig.valves_open() == (True, True)


def test_stage_soft_limits_exact_at_the_boundary(link: LineLink) -> None:
    home(link)
    for target in ("40.0001", "-5.0001", "45", "40.00000001", "40.00000000000000001"):
        reply = link.ask("MOVE", target)
        assert reply.code is ErrorCode.LIMIT_EXCEEDED
        assert re.fullmatch(r"stage target \S+ mm outside the soft limits "  # numbers' form
                            r"\[-5\.0+, 40\.0+\] mm", reply.message), reply.message  # differs
    assert link.values("SREAD") == ("0.0000", "0.0000", "0", "1")  # nothing moved
    assert link.values("MOVE", "40") == ("40.0000",)
    assert link.values("MOVE", "-5") == ("-5.0000",)
    link.values("VENT")


# ----------------------------------------------------------------- framing
def test_the_documented_checksum_example_byte_for_byte(shared_link: LineLink) -> None:
    assert shared_link.send_bytes(b"3 PREAD*00\n") == \
        b"0 ERR 1 checksum mismatch: line says 00, computed D6*EF\n"


def test_every_single_bit_flip_is_a_checksum_or_framing_error(shared_link: LineLink) -> None:
    line = bytearray(framed(b"7 PSET 12.500 30.000"))
    rng = random.Random(5)
    for position in rng.sample(range(len(line) - 1), 12):  # not the newline
        flipped = bytearray(line)
        flipped[position] ^= 1 << rng.randrange(7)
        reply = Reply.decode(shared_link.send_bytes(bytes(flipped)))
        assert reply.seq == 0 and reply.code in (ErrorCode.CHECKSUM, ErrorCode.MALFORMED)
    assert status(shared_link).targets_kpa == (0.0, 0.0)


@pytest.mark.parametrize(("line", "message"), [
    (b"3 PREAD\n", "no checksum field (truncated line?)"),
    (b"3 PREAD*d6\n", "checksum field is not two upper-case hex digits (truncated line?)"),
    (b"3 PREAD*D\n", "checksum field is not two upper-case hex digits (truncated line?)"),
    (b"3 PR\x01EAD*00\n", "non-printable byte 0x01 at column 4"),
    (b"3 PREAD\r*D6\n", "non-printable byte 0x0D at column 7"),
    (b"3 PR\xe9AD*00\n", "non-printable byte 0xE9 at column 4"),
    (framed(b"3  PREAD"), "empty field or stray asterisk"),
    (framed(b"3 PREAD "), "empty field or stray asterisk"),
    (framed(b"3 PR*EAD"), "empty field or stray asterisk"),
    (framed(b"3"), "no command word after the sequence number"),
    (framed(b"3a PREAD"), "sequence number '3a' is not an integer in 0..9999"),
    (framed(b"10000 PREAD"), "sequence number '10000' is not an integer in 0..9999"),
    (framed(b"0 PREAD"), "request sequence number 0 is reserved for error replies"),
    (framed(b"9 " + b"X" * 91), "line of 97 bytes exceeds 96"),
    (framed(b"9 " + b"X" * 92), "request longer than 96 bytes dropped"),
])
def test_malformed_lines_are_answered_with_seq_0(shared_link: LineLink, line: bytes,
                                                message: str) -> None:
    reply = Reply.decode(shared_link.send_bytes(line))
    assert (reply.seq, reply.code, reply.message) == (0, ErrorCode.MALFORMED, message)


def test_crlf_endings_are_accepted(shared_link: LineLink) -> None:
    line = encode_frame(4, ("VERSION",))
    reply = Reply.decode(shared_link.send_bytes(line[:-1] + b"\r\n"))
    assert reply.ok and reply.seq == 4


def test_an_over_long_line_is_dropped_once_and_the_next_line_answered(
        shared_link: LineLink) -> None:
    link = shared_link
    assert link.send_bytes(b"1 PSET " + b"9" * 200 + b"\n") == encode_frame(
        0, ("ERR", "2", "request", "longer", "than", "96", "bytes", "dropped"))
    assert link.ask("VERSION").ok  # nothing more came back for the dropped line's tail
    for piece in (b"1 PSET ", b"9" * 100, b"9" * 100 + b"\n"):  # the same line, in pieces
        link.serial.write(piece)
        link.serial.flush()
    assert Reply.decode(link.read_line()).message == "request longer than 96 bytes dropped"
    longest = encode_frame(8, ("VERSION", "x" * 82), MAX_REQUEST_BYTES)
    assert len(longest) == MAX_REQUEST_BYTES
    assert Reply.decode(link.send_bytes(longest)).code is ErrorCode.BAD_ARGUMENT


def test_garbage_bytes_then_a_request(shared_link: LineLink) -> None:
    rng = random.Random(11)
    for length in (20, 300):  # a short garbage line, then one longer than the buffer
        garbage = bytes(rng.randrange(256) for _ in range(length)).replace(b"\n", b"")
        reply = Reply.decode(shared_link.send_bytes(garbage + b"\n"))
        assert reply.seq == 0 and reply.code is ErrorCode.MALFORMED
    assert shared_link.values("VERSION")[1] == "2"


def test_a_line_in_pieces_is_one_request(shared_link: LineLink) -> None:
    line = encode_frame(4, ("PREAD",), MAX_REQUEST_BYTES)
    shared_link.serial.write(line[:3])
    shared_link.serial.flush()
    reply = Reply.decode(shared_link.send_bytes(line[3:]))
    assert (reply.seq, reply.ok, len(reply.values)) == (4, True, 2)


# ----------------------------------------------------------------- repeats
def test_a_repeated_line_is_answered_from_memory(make_rig) -> None:
    rig = make_rig(stage=StageConfig(power_on_mm=30.0))  # homing from 30 mm takes 6 s
    link = rig.link()
    try:
        home = link.request_line("HOME")
        first = link.send_bytes(home)
        assert Reply.decode(first).ok
        assert link.send_bytes(home) == first  # not BUSY: the retry is not acted on again
        busy = link.ask("HOME")  # a new request while homing is
        assert (busy.code, busy.message) == (ErrorCode.BUSY, "stage is already homing")
        stage = StageState.from_words(link.values("SREAD"))
        assert stage.moving and not stage.homed
        rig.reset()  # a repeat after a restart is a new request
        assert Reply.decode(link.send_bytes(home)).ok
        assert StageState.from_words(link.values("SREAD")).moving
    finally:
        link.close()
