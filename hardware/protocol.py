"""The rig's serial line protocol: framing, sequence numbers, CRC-8 and the message fields.

One module is the single source of the wire format for both ends (the driver and the simulated
firmware), so they cannot drift apart. docs/protocol.md is the human-readable specification.

A line is ``<seq> <WORD> [<word> ...]*<CC>\\n``: ASCII words separated by single spaces, then
``*`` and the CRC-8 of every byte before the ``*`` as two upper-case hex digits. Replies echo
the request's ``seq`` and start with ``OK`` or ``ERR <code>``; seq 0 is reserved for error
replies to lines whose seq cannot be trusted (bad checksum, malformed frame).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum, StrEnum

from hardware.errors import ConsoleError, ProtocolError

PROTOCOL_VERSION = 2
MAX_REQUEST_BYTES = 96  # the Arduino's receive buffer, newline included
MAX_REPLY_BYTES = 192
SEQ_MIN, SEQ_MAX = 1, 9999
UNTRUSTED_SEQ = 0
MAX_TICK_MS = 1_000  # one TICK stays short, so a VENT from another thread waits little
WATCHDOG_MS_MIN, WATCHDOG_MS_MAX = 1, 60_000
DEFAULT_WATCHDOG_MS = 2_000


class LineError(ProtocolError):
    """A line that cannot be read; `reason` says why without quoting the line (the firmware
    sends it back in its ERR reply), the message adds the offending bytes for the logs."""

    def __init__(self, reason: str, line: bytes | None = None) -> None:
        super().__init__(reason if line is None else f"{reason}: {line!r}")
        self.reason = reason


class ChecksumError(LineError):
    """A line's CRC-8 does not match its contents (garbled in transit)."""


class MalformedLineError(LineError):
    """A line breaks the framing rules: no newline, no checksum, bad bytes, too long."""


class CommandArgumentError(ConsoleError, ValueError):
    """A command argument cannot be sent: wrong count, not finite, or out of the wire's range."""


class Verb(StrEnum):
    """Every command the firmware knows. TICK exists only on the simulator (the real firmware
    answers it with UNKNOWN_COMMAND)."""

    VERSION = "VERSION"
    LIMITS = "LIMITS"
    STATUS = "STATUS"
    PSET = "PSET"
    PREAD = "PREAD"
    MOVE = "MOVE"
    HOME = "HOME"
    SREAD = "SREAD"
    VENT = "VENT"
    RESET = "RESET"
    TICK = "TICK"


class ErrorCode(IntEnum):
    """The code after ``ERR`` in an error reply."""

    CHECKSUM = 1
    MALFORMED = 2
    UNKNOWN_COMMAND = 3
    BAD_ARGUMENT = 4
    LIMIT_EXCEEDED = 5
    ESTOP_LATCHED = 6
    BUSY = 7
    NOT_HOMED = 8
    INTERNAL = 9
    SENSOR_FAULT = 10


class LatchReason(StrEnum):
    """Why the e-stop latch is set (STATUS's `latch_reason` word)."""

    NONE = "none"
    ESTOP = "estop"  # a VENT request
    WATCHDOG = "watchdog"  # no valid request for watchdog_ms while energised
    SENSOR = "sensor"  # the control loop could not read a pressure sensor


def _crc8_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8 = _crc8_table()


def crc8(data: bytes) -> int:
    """CRC-8/SMBUS (poly 0x07, init 0, no reflection): cheap on an Uno, catches bit flips."""
    crc = 0
    for byte in data:
        crc = _CRC8[crc ^ byte]
    return crc


@dataclass(frozen=True, slots=True)
class Frame:
    """One decoded line: its sequence number and the words after it."""

    seq: int
    words: tuple[str, ...]


def _check_word(word: str) -> None:
    if not word or any(c in " *" or not 0x21 <= ord(c) <= 0x7E for c in word):
        raise CommandArgumentError(f"protocol word {word!r} is empty or holds a space, '*' or "
                                   "a non-printable character")


def encode_frame(seq: int, words: Sequence[str], max_bytes: int = MAX_REPLY_BYTES) -> bytes:
    """The framed line for `words`, checksum and newline included."""
    if not UNTRUSTED_SEQ <= seq <= SEQ_MAX:
        raise CommandArgumentError(f"sequence number {seq} outside 0..{SEQ_MAX}")
    for word in words:
        _check_word(word)
    body = " ".join((str(seq), *words)).encode("ascii")
    line = body + b"*%02X\n" % crc8(body)
    if len(line) > max_bytes:
        raise CommandArgumentError(f"line of {len(line)} bytes exceeds {max_bytes}: {line!r}")
    return line


def decode_frame(line: bytes, max_bytes: int = MAX_REPLY_BYTES) -> Frame:
    """Parse one line (newline included); ProtocolError subclasses name what is wrong."""
    if not line.endswith(b"\n"):
        raise MalformedLineError("partial line, no newline", line[:max_bytes])
    if len(line) > max_bytes:
        raise MalformedLineError(f"line of {len(line)} bytes exceeds {max_bytes}")
    text = line[:-2] if line.endswith(b"\r\n") else line[:-1]
    for column, byte in enumerate(text):
        if not 0x20 <= byte <= 0x7E:
            raise MalformedLineError(f"non-printable byte 0x{byte:02X} at column {column}", line)
    body, star, checksum = text.rpartition(b"*")
    if not star:
        raise MalformedLineError("no checksum field (truncated line?)", line)
    if len(checksum) != 2 or any(c not in b"0123456789ABCDEF" for c in checksum):
        raise MalformedLineError("checksum field is not two upper-case hex digits (truncated "
                                 "line?)", line)
    computed = crc8(body)
    if int(checksum, 16) != computed:
        raise ChecksumError(f"checksum mismatch: line says {checksum.decode()}, computed "
                            f"{computed:02X}", line)
    words = body.decode("ascii").split(" ")
    if b"*" in body or any(not w for w in words):
        raise MalformedLineError("empty field or stray asterisk", line)
    if len(words) < 2:
        raise MalformedLineError("no command word after the sequence number", line)
    seq_text = words[0]
    if not seq_text.isdigit() or not UNTRUSTED_SEQ <= int(seq_text) <= SEQ_MAX:
        raise MalformedLineError(f"sequence number {seq_text!r} is not an integer in "
                                 f"0..{SEQ_MAX}", line)
    return Frame(int(seq_text), tuple(words[1:]))


@dataclass(frozen=True, slots=True)
class Reply:
    """A decoded reply: OK with values, or ERR with a code and the firmware's message."""

    seq: int
    values: tuple[str, ...] = ()
    code: ErrorCode | None = None
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.code is None

    @classmethod
    def error(cls, seq: int, code: ErrorCode, message: str) -> Reply:
        """An error reply; the message is made wire-safe (printable, no '*', bounded)."""
        safe = "".join(c if 0x21 <= ord(c) <= 0x7E and c != "*" else " " for c in message)
        return cls(seq, (), code, " ".join(safe.split())[:120] or code.name)

    def encode(self) -> bytes:
        if self.code is None:
            return encode_frame(self.seq, ("OK", *self.values))
        return encode_frame(self.seq, ("ERR", str(int(self.code)), *self.message.split()))

    @classmethod
    def decode(cls, line: bytes) -> Reply:
        frame = decode_frame(line, MAX_REPLY_BYTES)
        head, rest = frame.words[0], frame.words[1:]
        if head == "OK":
            return cls(frame.seq, rest)
        if head == "ERR" and rest and rest[0].isdigit():
            try:
                code = ErrorCode(int(rest[0]))
            except ValueError as e:
                raise MalformedLineError(f"unknown error code {rest[0]}", line) from e
            return cls(frame.seq, (), code, " ".join(rest[1:]))
        raise MalformedLineError("reply is neither 'OK ...' nor 'ERR <code> ...'", line)


def format_number(value: float, decimals: int) -> str:
    """A finite number with a fixed number of decimals, as it travels on the wire."""
    if not math.isfinite(value):
        raise CommandArgumentError(f"cannot send a non-finite number: {value}")
    return f"{value:.{decimals}f}"


def parse_number(word: str, name: str) -> float:
    """A finite decimal number; ProtocolError names the field (float() would take 'nan')."""
    if not word or word.strip("+-.0123456789") or word.count(".") > 1:
        raise MalformedLineError(f"field {name} is not a decimal number: {word!r}")
    try:
        return float(word)
    except ValueError as e:
        raise MalformedLineError(f"field {name} is not a decimal number: {word!r}") from e


def parse_int(word: str, name: str, low: int, high: int) -> int:
    """A decimal integer in ``low..high`` (no sign, no leading '+')."""
    if not word.isdigit() or not low <= int(word) <= high:
        raise MalformedLineError(f"field {name} must be an integer in {low}..{high}, got {word!r}")
    return int(word)


def parse_flag(word: str, name: str) -> bool:
    if word not in ("0", "1"):
        raise MalformedLineError(f"field {name} must be 0 or 1, got {word!r}")
    return word == "1"


def expect_count(values: Sequence[str], count: int, what: str) -> None:
    if len(values) != count:
        raise MalformedLineError(f"{what} needs {count} fields, got {len(values)}: "
                                 f"{' '.join(values)!r}")


KPA_DECIMALS, MM_DECIMALS, S_DECIMALS = 3, 4, 3


def format_values(values: Sequence[float], decimals: int) -> tuple[str, ...]:
    return tuple(format_number(float(v), decimals) for v in values)


def parse_values(values: Sequence[str], count: int, name: str) -> tuple[float, ...]:
    """Exactly `count` decimal numbers (one per chamber, say)."""
    expect_count(values, count, name)
    return tuple(parse_number(w, name) for w in values)


def next_seq(seq: int) -> int:
    """The sequence number after `seq`: SEQ_MIN..SEQ_MAX, wrapping (0 is never used)."""
    return SEQ_MIN if seq >= SEQ_MAX or seq < SEQ_MIN else seq + 1


@dataclass(frozen=True, slots=True)
class Request:
    """A host -> firmware line: ``<seq> <VERB> [args]``; the verb stays a str so the firmware
    can answer an unknown one with UNKNOWN_COMMAND and the request's own seq."""

    seq: int
    verb: str
    args: tuple[str, ...] = ()

    def encode(self) -> bytes:
        if not SEQ_MIN <= self.seq <= SEQ_MAX:
            raise CommandArgumentError(f"request sequence number {self.seq} outside "
                                       f"{SEQ_MIN}..{SEQ_MAX}")
        return encode_frame(self.seq, (self.verb, *self.args), MAX_REQUEST_BYTES)

    @classmethod
    def decode(cls, line: bytes) -> Request:
        frame = decode_frame(line, MAX_REQUEST_BYTES)
        if frame.seq < SEQ_MIN:
            raise MalformedLineError(f"request sequence number {frame.seq} is reserved for "
                                     "error replies", line)
        return cls(frame.seq, frame.words[0], frame.words[1:])


@dataclass(frozen=True, slots=True)
class FirmwareInfo:
    """VERSION: who answers, which protocol it speaks, how many chambers it drives, and the
    watchdog's timeout (ms of silence while energised before it vents and latches)."""

    firmware_id: str
    protocol_version: int
    n_chambers: int
    watchdog_ms: int

    def to_words(self) -> tuple[str, ...]:
        return (self.firmware_id, str(self.protocol_version), str(self.n_chambers),
                str(self.watchdog_ms))

    @classmethod
    def from_words(cls, values: Sequence[str]) -> FirmwareInfo:
        expect_count(values, 4, "VERSION reply")
        return cls(values[0], parse_int(values[1], "protocol_version", 1, 999),
                   parse_int(values[2], "n_chambers", 1, 8),
                   parse_int(values[3], "watchdog_ms", WATCHDOG_MS_MIN, WATCHDOG_MS_MAX))


@dataclass(frozen=True, slots=True)
class FirmwareLimits:
    """LIMITS: the firmware's hard, compiled-in limits (kPa gauge, mm step-counter frame)."""

    min_pressure_kpa: float
    max_pressure_kpa: float
    stage_min_mm: float
    stage_max_mm: float

    def to_words(self) -> tuple[str, ...]:
        return (format_number(self.min_pressure_kpa, KPA_DECIMALS),
                format_number(self.max_pressure_kpa, KPA_DECIMALS),
                format_number(self.stage_min_mm, MM_DECIMALS),
                format_number(self.stage_max_mm, MM_DECIMALS))

    @classmethod
    def from_words(cls, values: Sequence[str]) -> FirmwareLimits:
        expect_count(values, 4, "LIMITS reply")
        return cls(parse_number(values[0], "min_pressure_kpa"),
                   parse_number(values[1], "max_pressure_kpa"),
                   parse_number(values[2], "stage_min_mm"),
                   parse_number(values[3], "stage_max_mm"))


@dataclass(frozen=True, slots=True)
class StageState:
    """SREAD: the firmware's step-counter position, its target, and the motion flags."""

    position_mm: float
    target_mm: float
    moving: bool
    homed: bool

    def to_words(self) -> tuple[str, ...]:
        return (format_number(self.position_mm, MM_DECIMALS),
                format_number(self.target_mm, MM_DECIMALS),
                str(int(self.moving)), str(int(self.homed)))

    @classmethod
    def from_words(cls, values: Sequence[str]) -> StageState:
        expect_count(values, 4, "SREAD reply")
        return cls(parse_number(values[0], "position_mm"), parse_number(values[1], "target_mm"),
                   parse_flag(values[2], "moving"), parse_flag(values[3], "homed"))


@dataclass(frozen=True, slots=True)
class FirmwareStatus:
    """STATUS: latch and stage flags, firmware clock, stage position, m targets, m pressures,
    then the vent valves' state, the latch's reason and the failed-sensor bit mask.

    Where a sensor failed (its bit set in `sensor_faults`), its pressure repeats the last
    good reading.
    """

    estop_latched: bool
    stage_homed: bool
    stage_moving: bool
    time_s: float
    stage_mm: float
    targets_kpa: tuple[float, ...]
    pressures_kpa: tuple[float, ...]
    vented: bool
    latch_reason: LatchReason
    sensor_faults: int

    @property
    def n_chambers(self) -> int:
        return len(self.targets_kpa)

    def to_words(self) -> tuple[str, ...]:
        return (str(int(self.estop_latched)), str(int(self.stage_homed)),
                str(int(self.stage_moving)), format_number(self.time_s, S_DECIMALS),
                format_number(self.stage_mm, MM_DECIMALS), str(self.n_chambers),
                *(format_number(q, KPA_DECIMALS) for q in self.targets_kpa),
                *(format_number(p, KPA_DECIMALS) for p in self.pressures_kpa),
                str(int(self.vented)), str(self.latch_reason), str(self.sensor_faults))

    @classmethod
    def from_words(cls, values: Sequence[str]) -> FirmwareStatus:
        if len(values) < 6 or not values[5].isdigit() or int(values[5]) < 1:
            raise MalformedLineError(f"STATUS reply needs 6 fields and a chamber count >= 1: "
                                     f"{' '.join(values)!r}")
        m = int(values[5])
        expect_count(values, 9 + 2 * m, "STATUS reply")
        kpa = [parse_number(w, "pressure_kpa") for w in values[6:6 + 2 * m]]
        vented, reason, faults = values[6 + 2 * m:]
        try:
            latch_reason = LatchReason(reason)
        except ValueError as e:
            raise MalformedLineError(f"field latch_reason must be one of "
                                     f"{', '.join(LatchReason)}, got {reason!r}") from e
        estop = parse_flag(values[0], "estop")
        if estop != (latch_reason is not LatchReason.NONE):
            raise MalformedLineError(f"STATUS says estop={int(estop)} with latch_reason "
                                     f"{reason!r}")
        return cls(estop, parse_flag(values[1], "homed"),
                   parse_flag(values[2], "moving"), parse_number(values[3], "time_s"),
                   parse_number(values[4], "stage_mm"), tuple(kpa[:m]), tuple(kpa[m:]),
                   parse_flag(vented, "vented"), latch_reason,
                   parse_int(faults, "sensor_faults", 0, (1 << m) - 1))
