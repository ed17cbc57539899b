"""The firmware in simavr and the emulator answer the same request lines with the same bytes,
except where docs/firmware.md ("Where the two firmwares differ") names the difference.

A first slice of the conformance suite: lines whose answers do not depend on the plant's
state or on time, replayed in order through both."""

from __future__ import annotations

from pathlib import Path

from hardware.firmware import FirmwareEmulator
from hardware.limits import SafetyLimits
from hardware.plant import SimulatedPlant
from hardware.plant.config import load_plant_config
from hardware.protocol import crc8
from hardware.simavr import LineLink, SimulatedUno
from hardware.stage import LinearStage, StageConfig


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
]

# (emulator, firmware in simavr) for the lines whose answers differ, and why
DIFFERENT = {
    # limit messages: Python's float lists against the words as sent
    LINES[17]: (b"13 ERR 5 pressure targets [75.0, 10.0] kPa outside the safety limits "
                b"[0.0, 60.0] kPa (chamber 1)*FC\n",
                b"13 ERR 5 pressure targets [75.000, 10.000] kPa outside the safety limits "
                b"[0.000, 60.000] kPa (chamber 1)*EB\n"),
    LINES[18]: (b"14 ERR 5 stage target 45.0 mm outside the soft limits [-5.0, 40.0] mm*73\n",
                b"14 ERR 5 stage target 45 mm outside the soft limits [-5.0000, 40.0000] "
                b"mm*D9\n"),
    # Python formats the float -0.0 as -0.000
    LINES[30]: (b"25 OK 5.000 -0.000*0D\n", b"25 OK 5.000 0.000*B5\n"),
}


def test_both_firmwares_answer_alike(firmware_build: tuple[Path, Path], tmp_path: Path) -> None:
    # the stage starts 30 mm out: homing takes 6 s, so HOME and MOVE meet a homing stage on
    # both sides (the emulator's stage moves only on TICK)
    stage = StageConfig(power_on_mm=30.0)
    emulator = FirmwareEmulator(SimulatedPlant(load_plant_config(), 0), LinearStage(stage),
                                SafetyLimits())
    with SimulatedUno(*firmware_build, stage_config=stage, pty_file=tmp_path / "pty") as board:
        link = LineLink(board.port or "")
        try:
            for line in LINES:
                expected = DIFFERENT.get(line)
                answers = (emulator.respond(line), link.send_bytes(line))
                if expected is None:
                    assert answers[0] == answers[1], line
                else:
                    assert answers == expected, line
        finally:
            link.close()
