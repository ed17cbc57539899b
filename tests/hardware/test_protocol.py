"""The wire format: framing, CRC-8, every message's round trip, and every way a line breaks."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware.protocol import (
    KPA_DECIMALS,
    MAX_REPLY_BYTES,
    MAX_REQUEST_BYTES,
    MM_DECIMALS,
    SEQ_MAX,
    SEQ_MIN,
    ChecksumError,
    CommandArgumentError,
    ErrorCode,
    FirmwareInfo,
    FirmwareLimits,
    FirmwareStatus,
    LatchReason,
    MalformedLineError,
    Reply,
    Request,
    StageState,
    Verb,
    crc8,
    decode_frame,
    encode_frame,
    format_number,
    next_seq,
    parse_int,
    parse_number,
)

DOC = Path(__file__).resolve().parents[2] / "docs" / "protocol.md"
# the same examples on every run, no timing flakes on a loaded machine, no .hypothesis/ folder
REPRODUCIBLE = settings(derandomize=True, deadline=None, database=None, max_examples=200)

# A word is printable ASCII without space or '*'.
WORD = st.text(st.characters(min_codepoint=0x21, max_codepoint=0x7E, exclude_characters="*"),
               min_size=1, max_size=8)


def test_crc8_matches_the_published_smbus_check_value() -> None:
    assert crc8(b"123456789") == 0xF4  # CRC-8/SMBUS catalogue check value
    assert crc8(b"") == 0


def test_a_known_line_is_framed_with_its_checksum() -> None:
    line = encode_frame(7, ("PSET", "12.500", "30.000"), MAX_REQUEST_BYTES)
    body = b"7 PSET 12.500 30.000"
    assert line == body + b"*%02X\n" % crc8(body)


@REPRODUCIBLE
@given(seq=st.integers(0, SEQ_MAX), words=st.lists(WORD, min_size=1, max_size=8))
def test_any_frame_round_trips(seq: int, words: list[str]) -> None:
    frame = decode_frame(encode_frame(seq, words))
    assert (frame.seq, frame.words) == (seq, tuple(words))


@REPRODUCIBLE
@given(seq=st.integers(0, SEQ_MAX), words=st.lists(WORD, min_size=1, max_size=6),
       data=st.data())
def test_any_single_bit_flip_is_caught(seq: int, words: list[str], data: st.DataObject) -> None:
    line = bytearray(encode_frame(seq, words))
    position = data.draw(st.integers(0, len(line) - 2))  # the newline stays
    line[position] ^= 1 << data.draw(st.integers(0, 7))
    with pytest.raises((ChecksumError, MalformedLineError)):
        decode_frame(bytes(line))


SAMPLE_ARGS: dict[Verb, tuple[str, ...]] = {
    Verb.PSET: ("12.500", "60.000"),
    Verb.MOVE: ("-4.2500",),
    Verb.TICK: ("500",),
}


@pytest.mark.parametrize("verb", list(Verb))
def test_every_request_round_trips(verb: Verb) -> None:
    request = Request(SEQ_MAX, verb.value, SAMPLE_ARGS.get(verb, ()))
    line = request.encode()
    assert len(line) <= MAX_REQUEST_BYTES
    assert Request.decode(line) == request


REPLY_VALUES = {
    "VERSION": FirmwareInfo("catheter-sim-fw-0.1.0", 2, 2, 2000).to_words(),
    "LIMITS": FirmwareLimits(0.0, 60.0, -5.0, 40.0).to_words(),
    "STATUS": FirmwareStatus(True, False, True, 12.5, -3.25, (10.0, 60.0),
                             (9.875, 59.5), True, LatchReason.WATCHDOG, 3).to_words(),
    "PSET": ("10.000", "20.000"),
    "PREAD": ("9.999", "19.500"),
    "MOVE": ("12.5000",),
    "SREAD": StageState(12.5, 20.0, True, True).to_words(),
    "TICK": ("3600.250",),
    "empty": (),
}


@pytest.mark.parametrize("name", list(REPLY_VALUES))
def test_every_ok_reply_round_trips(name: str) -> None:
    reply = Reply(SEQ_MAX, REPLY_VALUES[name])
    line = reply.encode()
    assert len(line) <= MAX_REPLY_BYTES
    assert Reply.decode(line) == reply


@pytest.mark.parametrize("code", list(ErrorCode))
def test_every_error_reply_round_trips_with_its_message(code: ErrorCode) -> None:
    reply = Reply.error(42, code, "pressure 70.0 kPa above  60.0*kPa\n")
    decoded = Reply.decode(reply.encode())
    assert (decoded.seq, decoded.code, decoded.ok) == (42, code, False)
    assert decoded.message == "pressure 70.0 kPa above 60.0 kPa"


def test_an_error_message_is_bounded_so_the_reply_fits() -> None:
    reply = Reply.error(SEQ_MAX, ErrorCode.INTERNAL, "x" * 500)
    assert len(reply.encode()) <= MAX_REPLY_BYTES


def status_of(estop: bool = False, reason: LatchReason = LatchReason.NONE, faults: int = 0,
              n: int = 2) -> FirmwareStatus:
    return FirmwareStatus(estop, True, False, 1.5, 10.0, tuple(float(i) for i in range(n)),
                          tuple(i + 0.5 for i in range(n)), estop, reason, faults)


def test_typed_replies_round_trip() -> None:
    status = status_of(n=3, faults=5)
    assert FirmwareStatus.from_words(status.to_words()) == status
    assert status.n_chambers == 3
    latched = status_of(True, LatchReason.SENSOR, 2)
    assert FirmwareStatus.from_words(latched.to_words()) == latched
    stage = StageState(-1.25, 39.9999, False, True)
    assert StageState.from_words(stage.to_words()) == stage
    info = FirmwareInfo("fw", 2, 2, 300)
    assert FirmwareInfo.from_words(info.to_words()) == info
    limits = FirmwareLimits(0.0, 55.5, -4.0, 39.0)
    assert FirmwareLimits.from_words(limits.to_words()) == limits


def test_status_ends_with_vent_state_latch_reason_and_sensor_mask() -> None:
    words = status_of(True, LatchReason.WATCHDOG, 1).to_words()
    assert words[-3:] == ("1", "watchdog", "1")
    assert status_of().to_words()[-3:] == ("0", "none", "0")


@pytest.mark.parametrize(
    ("tail", "match"),
    [
        (("0", "panic", "0"), "latch_reason must be one of none, estop, watchdog, sensor"),
        (("0", "none", "4"), r"sensor_faults must be an integer in 0..3"),
        (("2", "none", "0"), "vented must be 0 or 1"),
    ],
)
def test_bad_status_tails_are_refused(tail: tuple[str, str, str], match: str) -> None:
    words = (*status_of().to_words()[:-3], *tail)
    with pytest.raises(MalformedLineError, match=match):
        FirmwareStatus.from_words(words)


def test_a_latch_flag_that_contradicts_its_reason_is_refused() -> None:
    words = list(status_of().to_words())
    words[0] = "1"  # latched, but the reason says none
    with pytest.raises(MalformedLineError, match="estop=1 with latch_reason 'none'"):
        FirmwareStatus.from_words(words)


@pytest.mark.parametrize("watchdog", ["0", "60001", "-5", "2.5"])
def test_version_needs_a_watchdog_time_in_range(watchdog: str) -> None:
    with pytest.raises(MalformedLineError, match="watchdog_ms must be an integer in 1..60000"):
        FirmwareInfo.from_words(("fw", "2", "2", watchdog))
    with pytest.raises(MalformedLineError, match="VERSION reply needs 4 fields"):
        FirmwareInfo.from_words(("fw", "2", "2"))


@REPRODUCIBLE
@given(position=st.floats(-1e3, 1e3), target=st.floats(-1e3, 1e3), moving=st.booleans(),
       homed=st.booleans())
def test_stage_state_round_trips_to_the_wire_resolution(position: float, target: float,
                                                        moving: bool, homed: bool) -> None:
    decoded = StageState.from_words(StageState(position, target, moving, homed).to_words())
    assert decoded.position_mm == pytest.approx(position, abs=0.5 * 10**-MM_DECIMALS + 1e-12)
    assert decoded.target_mm == pytest.approx(target, abs=0.5 * 10**-MM_DECIMALS + 1e-12)
    assert (decoded.moving, decoded.homed) == (moving, homed)


def good_line() -> bytes:
    return encode_frame(3, ("PREAD",), MAX_REQUEST_BYTES)


@pytest.mark.parametrize(
    ("line", "match"),
    [
        (good_line()[:-1], "partial line"),
        (good_line()[:6], "partial line"),
        (b"3 PREAD\n", "no checksum field"),
        (good_line()[:-2] + b"\n", "two upper-case hex"),
        (b"3 PREAD*zz\n", "two upper-case hex"),
        (b"3 PR\x01AD*00\n", "non-printable"),
        (b"3 PREAD\r*00\n", "non-printable"),
        (encode_frame(3, ("PREAD",))[:-4] + b" *" + b"%02X\n" % crc8(b"3 PREAD "), "empty field"),
        (b"3*%02X\n" % crc8(b"3"), "no command word"),
        (b"x PREAD*%02X\n" % crc8(b"x PREAD"), "sequence number"),
        (b"10000 PREAD*%02X\n" % crc8(b"10000 PREAD"), "sequence number"),
        (b"3 PR*AD*%02X\n" % crc8(b"3 PR*AD"), "stray"),
    ],
)
def test_malformed_lines_are_refused_with_a_reason(line: bytes, match: str) -> None:
    with pytest.raises(MalformedLineError, match=match):
        decode_frame(line)


def test_a_crc_mismatch_names_both_checksums() -> None:
    line = bytearray(good_line())
    line[2] = ord("Q")  # "3 PQEAD": same length, wrong checksum
    with pytest.raises(ChecksumError, match="checksum mismatch: line says"):
        decode_frame(bytes(line))


def test_overlong_lines_are_refused() -> None:
    line = encode_frame(1, ("X" * 120,), MAX_REPLY_BYTES)
    with pytest.raises(MalformedLineError, match="exceeds 96"):
        Request.decode(line)
    with pytest.raises(CommandArgumentError, match="exceeds 96"):
        Request(1, "PSET", ("1" * 100,)).encode()


def test_a_crlf_line_is_accepted() -> None:
    assert Request.decode(good_line()[:-1] + b"\r\n") == Request(3, "PREAD")


def test_request_seq_zero_is_reserved_for_error_replies() -> None:
    with pytest.raises(MalformedLineError, match="reserved"):
        Request.decode(encode_frame(0, ("PREAD",)))
    with pytest.raises(CommandArgumentError, match="outside"):
        Request(0, "PREAD").encode()


@pytest.mark.parametrize("word", ["", "A B", "A*B", "é", "\t"])
def test_words_that_would_break_the_framing_cannot_be_sent(word: str) -> None:
    with pytest.raises(CommandArgumentError):
        encode_frame(1, ("PSET", word))


@pytest.mark.parametrize(
    ("line", "match"),
    [
        (encode_frame(1, ("HELLO",)), "neither"),
        (encode_frame(1, ("ERR", "77", "what")), "unknown error code 77"),
        (encode_frame(1, ("ERR",)), "neither"),
    ],
)
def test_replies_that_are_neither_ok_nor_err_are_refused(line: bytes, match: str) -> None:
    with pytest.raises(MalformedLineError, match=match):
        Reply.decode(line)


@pytest.mark.parametrize("word", ["nan", "inf", "-inf", "1e5", "", "1.2.3", "--1", "+-"])
def test_numbers_must_be_plain_finite_decimals(word: str) -> None:
    with pytest.raises(MalformedLineError, match="not a decimal number"):
        parse_number(word, "target_kpa")


def test_numbers_are_sent_with_fixed_decimals_and_never_as_nan() -> None:
    assert format_number(12.34567, KPA_DECIMALS) == "12.346"
    with pytest.raises(CommandArgumentError, match="non-finite"):
        format_number(float("nan"), KPA_DECIMALS)


@pytest.mark.parametrize("word", ["-1", "+5", "1001", "5.0", ""])
def test_integers_must_lie_in_their_range(word: str) -> None:
    with pytest.raises(MalformedLineError, match="integer in 0..1000"):
        parse_int(word, "duration_ms", 0, 1000)


def test_sequence_numbers_wrap_and_skip_zero() -> None:
    assert next_seq(SEQ_MIN) == SEQ_MIN + 1
    assert next_seq(SEQ_MAX) == SEQ_MIN
    assert next_seq(0) == SEQ_MIN


def test_status_reply_with_a_wrong_chamber_count_is_refused() -> None:
    words = status_of().to_words()
    with pytest.raises(MalformedLineError, match="STATUS reply needs 13 fields"):
        FirmwareStatus.from_words(words[:-1])
    with pytest.raises(MalformedLineError, match="chamber count"):
        FirmwareStatus.from_words(("0", "0", "0", "1.0", "0.0", "0"))


def test_every_example_line_in_the_spec_carries_a_correct_checksum() -> None:
    pattern = r"`(\d{1,4} [A-Z][^`*]*\*[0-9A-F]{2})`( \(wrong CRC\))?"
    examples = re.findall(pattern, DOC.read_text())
    assert len(examples) >= 20, "docs/protocol.md should show example lines"
    for example, marked_wrong in examples:
        if marked_wrong:
            with pytest.raises(ChecksumError):
                decode_frame(example.encode() + b"\n")
        else:
            decode_frame(example.encode() + b"\n")
