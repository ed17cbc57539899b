"""The firmware in simavr speaks protocol version 2: every read, the framing rules, CRC
errors, over-long lines and garbage, each answered as docs/protocol.md says."""

from __future__ import annotations

import random
from collections.abc import Iterator

import pytest

from hardware.limits import SafetyLimits
from hardware.protocol import (
    MAX_REQUEST_BYTES,
    ErrorCode,
    Reply,
    crc8,
    encode_frame,
)
from hardware.simavr import LineLink, SimulatedUno


@pytest.fixture
def link(shared_link: LineLink) -> LineLink:
    """These tests change nothing lasting: they share one board (see conftest.py)."""
    return shared_link


@pytest.fixture
def fresh_link(board: SimulatedUno) -> Iterator[LineLink]:
    line_link = LineLink(board.port or "")
    yield line_link
    line_link.close()


def framed(body: bytes) -> bytes:
    return body + b"*%02X\n" % crc8(body)


def test_version_names_the_firmware_protocol_2_and_the_watchdog(link: LineLink) -> None:
    firmware_id, protocol, chambers, watchdog_ms = link.values("VERSION")
    assert firmware_id.startswith("catheter-uno-fw-")
    assert (protocol, chambers, watchdog_ms) == ("2", "2", "2000")


def test_limits_are_the_compiled_in_ones_and_hold_the_hosts(link: LineLink) -> None:
    values = link.values("LIMITS")
    assert values == ("0.000", "60.000", "-5.0000", "40.0000")
    host = SafetyLimits()
    low_kpa, high_kpa, low_mm, high_mm = (float(v) for v in values)
    assert low_kpa <= host.min_pressure_kpa and host.max_pressure_kpa <= high_kpa
    assert low_mm <= host.stage_min_mm and host.stage_max_mm <= high_mm


def test_power_up_is_vented_unlatched_unhomed(fresh_link: LineLink,
                                             board: SimulatedUno) -> None:
    link = fresh_link
    v = link.values("STATUS")
    assert len(v) == 13
    estop, homed, moving, clock_s, stage_mm, m = v[:6]
    assert (estop, homed, moving, stage_mm, m) == ("0", "0", "0", "0.0000", "2")
    assert 0.0 < float(clock_s) < 5.0
    assert v[6:8] == ("0.000", "0.000")
    assert all(abs(float(p)) < 1.0 for p in v[8:10])
    assert v[10:] == ("1", "none", "0")
    assert board.state().valves_open == (True, True)
    sread = link.values("SREAD")
    assert sread == ("0.0000", "0.0000", "0", "0")


@pytest.mark.parametrize("verb", ["VERSION", "LIMITS", "STATUS", "PREAD", "SREAD", "HOME",
                                  "VENT", "RESET"])
def test_a_verb_without_arguments_refuses_one(link: LineLink, verb: str) -> None:
    reply = link.ask(verb, "x")
    assert reply.code is ErrorCode.BAD_ARGUMENT
    assert reply.message == f"{verb} needs 0 fields, got 1: 'x'"


def test_unknown_verbs_and_tick_are_unknown_commands(link: LineLink) -> None:
    reply = link.ask("FLY")
    assert (reply.seq, reply.code, reply.message) == (link.seq, ErrorCode.UNKNOWN_COMMAND,
                                                      "unknown command FLY")
    # TICK is the emulator's ticked clock: the real firmware has no such verb
    reply = link.ask("TICK", "500")
    assert (reply.code, reply.message) == (ErrorCode.UNKNOWN_COMMAND, "unknown command TICK")


def test_the_documented_checksum_example_byte_for_byte(link: LineLink) -> None:
    assert link.send_bytes(b"3 PREAD*00\n") == \
        b"0 ERR 1 checksum mismatch: line says 00, computed D6*EF\n"


def test_every_single_bit_flip_is_a_checksum_or_framing_error(link: LineLink) -> None:
    line = bytearray(framed(b"7 PSET 12.500 30.000"))
    rng = random.Random(5)
    for position in rng.sample(range(len(line) - 1), 12):  # not the newline
        flipped = bytearray(line)
        flipped[position] ^= 1 << rng.randrange(7)
        reply = Reply.decode(link.send_bytes(bytes(flipped)))
        assert reply.seq == 0 and reply.code in (ErrorCode.CHECKSUM, ErrorCode.MALFORMED)
    assert link.ask("STATUS").ok


@pytest.mark.parametrize(("line", "message"), [
    (b"3 PREAD\n", "no checksum field (truncated line?)"),
    (b"3 PREAD*d6\n", "checksum field is not two upper-case hex digits (truncated line?)"),
    (b"3 PREAD*D\n", "checksum field is not two upper-case hex digits (truncated line?)"),
    (b"3 PR\x01EAD*00\n", "non-printable byte 0x01 at column 4"),
    (b"3 PREAD\r*D6\n", "non-printable byte 0x0D at column 7"),
    (framed(b"3  PREAD"), "empty field or stray asterisk"),
    (framed(b"3 PREAD "), "empty field or stray asterisk"),
    (framed(b"3 PR*EAD"), "empty field or stray asterisk"),
    (framed(b"3"), "no command word after the sequence number"),
    (framed(b"3a PREAD"), "sequence number '3a' is not an integer in 0..9999"),
    (framed(b"10000 PREAD"), "sequence number '10000' is not an integer in 0..9999"),
    (framed(b"0 PREAD"), "request sequence number 0 is reserved for error replies"),
    (framed(b"9 " + b"X" * 91), "line of 97 bytes exceeds 96"),
])
def test_malformed_lines_are_answered_with_seq_0(link: LineLink, line: bytes,
                                                message: str) -> None:
    reply = Reply.decode(link.send_bytes(line))
    assert (reply.seq, reply.code, reply.message) == (0, ErrorCode.MALFORMED, message)


def test_crlf_endings_are_accepted(link: LineLink) -> None:
    line = encode_frame(4, ("VERSION",))
    reply = Reply.decode(link.send_bytes(line[:-1] + b"\r\n"))
    assert reply.ok and reply.seq == 4


def test_an_over_long_line_is_dropped_once_and_the_next_line_answered(link: LineLink) -> None:
    line = b"1 PSET " + b"9" * 200 + b"\n"
    assert link.send_bytes(line) == encode_frame(0, ("ERR", "2", "request", "longer", "than",
                                                     "96", "bytes", "dropped"))
    assert link.ask("VERSION").ok  # nothing more came back for the dropped line's tail
    longest = encode_frame(8, ("VERSION", "x" * 82), MAX_REQUEST_BYTES)
    assert len(longest) == MAX_REQUEST_BYTES
    assert Reply.decode(link.send_bytes(longest)).code is ErrorCode.BAD_ARGUMENT


def test_garbage_bytes_then_a_request(link: LineLink) -> None:
    rng = random.Random(11)
    for length in (20, 300):  # a short garbage line, then one longer than the buffer
        garbage = bytes(rng.randrange(256) for _ in range(length)).replace(b"\n", b"")
        reply = Reply.decode(link.send_bytes(garbage + b"\n"))
        assert reply.seq == 0 and reply.code is ErrorCode.MALFORMED
    assert link.values("VERSION")[1] == "2"


def test_a_repeated_line_is_answered_from_memory(fresh_link: LineLink) -> None:
    link = fresh_link
    home = link.request_line("HOME")
    first = link.send_bytes(home)
    assert Reply.decode(first).ok
    assert link.send_bytes(home) == first  # not BUSY: the retry is not acted on again
    busy = link.ask("HOME")  # a new request while homing is
    assert (busy.code, busy.message) == (ErrorCode.BUSY, "stage is already homing")


def test_messages_are_cut_at_120_characters_as_the_emulator_cuts_them(link: LineLink) -> None:
    reply = link.ask("F" * 80)
    assert reply.message == "unknown command " + "F" * 80
    reply = link.ask("PSET", "1", "y" * 80)
    full = "field PSET target_kpa is not a decimal number: '" + "y" * 80 + "'"
    assert reply.message == full[:120]
