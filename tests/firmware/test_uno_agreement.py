"""Byte for byte: the emulator (on its pty, in real time) and the firmware in simavr answer
the same request lines with the same bytes, except the lines docs/protocol.md ("Where the
two firmwares differ") names, whose answers are asserted here exactly as they differ.

Lines whose answers depend on neither noise nor timing, replayed in order through both."""

from __future__ import annotations

from pathlib import Path

from hardware.protocol import FirmwareInfo, crc8, encode_frame
from hardware.stage import StageConfig
from tests.firmware.rigs import EmulatorRig, UnoRig
from tests.hardware.test_firmware import doc_rows


def framed(body: bytes) -> bytes:
    return body + b"*%02X\n" % crc8(body)


LINES = [
    b"3 PREAD*00\n", b"3 PREAD\n", b"3 PREAD*d6\n", b"3 PR\x01EAD*00\n", framed(b"3  PREAD"),
    framed(b"3"), framed(b"3a PREAD"), framed(b"0 PREAD"), framed(b"9 " + b"X" * 91),
    framed(b"5 FLY"), framed(b"6 PSET 25"), framed(b"7 PSET nan 1"), framed(b"8 PSET 1 1e3"),
    framed(b"9 MOVE 5"), framed(b"10 MOVE"), framed(b"11 SREAD x"), framed(b"12 STATUS x"),
    framed(b"13 PSET 75.000 10.000"), framed(b"14 MOVE 45"), framed(b"15 PSET 1 " + b"y" * 80),
    framed(b"16 HOME"), framed(b"16 HOME"), framed(b"17 HOME"), framed(b"18 MOVE 3"),
    framed(b"19 VENT"), framed(b"20 PSET 1 1"), framed(b"21 MOVE 1"), framed(b"22 HOME"),
    framed(b"23 RESET"), framed(b"24 PSET +5 .5"), framed(b"25 PSET 5. -0"),
    framed(b"26 PSET 00 1."), framed(b"27 PSET --1 0"), framed(b"28 PSET 1.0015 0.0025"),
    framed(b"29 PSET 60.00000000000000001 0"), framed(b"30 MOVE -0"),
    framed(b"31 VERSION " + b"x" * 81), framed(b"32 PREAD " + b"x" * 84),
    framed(b"33 VERSION it's"),
]

def reply(seq: int, text: str) -> bytes:
    return encode_frame(seq, text.split())


# (emulator, firmware in simavr) for the lines whose answers differ, and why
DIFFERENT = {
    # limit messages: Python's floats against the words as sent
    LINES[17]: (reply(13, "ERR 5 pressure targets [75.0, 10.0] kPa outside the safety limits "
                          "[0.0, 60.0] kPa (chamber 1)"),
                reply(13, "ERR 5 pressure targets [75.000, 10.000] kPa outside the safety "
                          "limits [0.000, 60.000] kPa (chamber 1)")),
    LINES[18]: (reply(14, "ERR 5 stage target 45.0 mm outside the soft limits [-5.0, 40.0] mm"),
                reply(14, "ERR 5 stage target 45 mm outside the soft limits [-5.0000, 40.0000] "
                          "mm")),
    LINES[34]: (reply(29, "ERR 5 pressure targets [60.00000000000001, 0.0] kPa outside the "
                          "safety limits [0.0, 60.0] kPa (chamber 1)"),
                reply(29, "ERR 5 pressure targets [60.00000000000000001, 0] kPa outside the "
                          "safety limits [0.000, 60.000] kPa (chamber 1)")),
    # a tie beyond the wire's 3 decimals: the emulator rounds the binary float (0.0025 is
    # stored a hair above the tie), the firmware the decimal as sent, ties to even
    LINES[33]: (reply(28, "OK 1.002 0.003"), reply(28, "OK 1.002 0.002")),
    # a quote inside a quoted word: Python's repr switches to double quotes
    LINES[38]: (reply(33, "ERR 4 VERSION needs 0 fields, got 1: \"it's\""),
                reply(33, "ERR 4 VERSION needs 0 fields, got 1: 'it's'")),
}


def test_both_firmwares_answer_alike(firmware_build: tuple[Path, Path], tmp_path: Path) -> None:
    # the stage starts 30 mm out: homing takes 6 s, so HOME and MOVE meet a homing stage on
    # both sides
    stage = StageConfig(power_on_mm=30.0)
    rigs = (EmulatorRig(stage=stage), UnoRig(firmware_build, tmp_path, stage=stage))
    links = tuple(rig.link() for rig in rigs)
    try:
        for line in LINES:
            answers = tuple(link.send_bytes(line) for link in links)
            assert answers == DIFFERENT.get(line, (answers[0], answers[0])), line
    finally:
        for link in links:
            link.close()
        for rig in rigs:
            rig.stop()


def test_the_spec_examples_are_what_the_uno_answers(uno: UnoRig) -> None:
    """docs/protocol.md's example rows that depend on no plant state, through the firmware in
    simavr (tests/hardware/test_firmware.py replays them through the emulator). Not here: the
    emulator's own rows (a pump fault, TICK in its real clock, its VERSION id) and the
    limit message, whose words differ (above)."""
    rows = doc_rows()
    by_request = {row.split("*")[0]: row for row in rows}
    link = uno.link()

    def replay(request: str) -> None:
        line = by_request.get(request, request)
        assert link.send_bytes(line.encode() + b"\n").decode() == rows[line] + "\n", request

    try:
        for request in ("2 LIMITS", "15 MOVE 5.0000", "16 FLY", "21 TICK 500", "5 HOME",
                        "7 VENT", "14 PSET 1.000 1.000", "8 RESET", "3 PREAD*00", "3 PREAD"):
            replay(request)
        uno.fail_sensor(2)
        uno.wait(0.05)
        replay("17 PREAD")
        replay("18 RESET")
        info = FirmwareInfo.from_words(link.values("VERSION"))
        assert (info.protocol_version, info.n_chambers, info.watchdog_ms) == (2, 2, 2000)
    finally:
        link.close()
