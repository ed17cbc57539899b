"""The stage on the firmware in simavr: homing against the switch, absolute moves in the
step-counter frame, the soft limits, and backlash left uncompensated (as the emulator)."""

from __future__ import annotations

import time

import pytest

from hardware.protocol import ErrorCode
from hardware.simavr import LineLink, SimulatedUno


def settle(link: LineLink, timeout_s: float = 30.0) -> tuple[str, ...]:
    """SREAD until the stage stops (each SREAD also feeds the link watchdog)."""
    deadline = time.monotonic() + timeout_s
    while (sread := tuple(link.values("SREAD")))[2] == "1":
        assert time.monotonic() < deadline, "the stage never stopped"
        time.sleep(0.05)
    return sread


def home(link: LineLink) -> None:
    assert link.values("HOME") == ()
    assert settle(link) == ("0.0000", "0.0000", "0", "1")


def test_absolute_moves_wait_for_homing(link: LineLink, board: SimulatedUno) -> None:
    reply = link.ask("MOVE", "5")
    assert (reply.code, reply.message) == (ErrorCode.NOT_HOMED,
                                           "stage not homed: send HOME before an absolute move")
    assert board.state().switch_pressed  # powered up on the switch, as StageConfig's default
    assert link.values("HOME") == ()
    assert link.values("SREAD")[2:] == ("1", "0")  # moving, not homed
    reply = link.ask("MOVE", "5")
    assert (reply.code, reply.message) == (ErrorCode.BUSY,
                                           "stage is homing; wait until it finishes")
    assert settle(link) == ("0.0000", "0.0000", "0", "1")
    state = board.state()
    assert state.switch_pressed and state.motor_mm == 0.0 and state.carriage_mm == 0.0


def test_moves_round_to_microsteps_and_leave_backlash_uncompensated(
        link: LineLink, board: SimulatedUno) -> None:
    home(link)
    assert link.values("MOVE", "10.0013") == ("10.0025",)
    assert link.values("SREAD")[1:3] == ("10.0025", "1")
    assert settle(link) == ("10.0025", "10.0025", "0", "1")
    state = board.state()
    assert state.motor_mm == pytest.approx(10.0025)
    assert state.carriage_mm == pytest.approx(10.0025 - 0.1)  # +x lands a backlash short
    assert link.values("MOVE", "5") == ("5.0000",)
    settle(link)
    assert board.state().carriage_mm == pytest.approx(5.0)  # -x lands exactly
    # ties go to the even microstep, as Python's round() in the emulator
    assert link.values("MOVE", "0.00125") == ("0.0000",)
    assert link.values("MOVE", "0.00375") == ("0.0050",)


def test_homing_from_off_the_switch_and_an_interrupted_homing(link: LineLink,
                                                              board: SimulatedUno) -> None:
    home(link)
    link.values("MOVE", "3")
    settle(link)
    assert not board.state().switch_pressed
    home(link)
    assert board.state().carriage_mm == pytest.approx(0.0)
    link.values("MOVE", "3")
    settle(link)
    link.values("HOME")
    link.values("VENT")  # stops the stage at once
    assert link.values("SREAD")[2:] == ("0", "0")  # stopped, unhomed
    link.values("RESET")
    assert link.ask("MOVE", "1").code is ErrorCode.NOT_HOMED


def test_homing_gives_up_on_a_switch_that_never_changes(link: LineLink,
                                                       board: SimulatedUno) -> None:
    board.stick_switch(pressed=True)  # a broken wire to the normally-closed switch
    link.values("HOME")
    assert settle(link) == ("10.0000", "10.0000", "0", "0")  # 10 mm off it at most, unhomed
    assert link.ask("MOVE", "1").code is ErrorCode.NOT_HOMED
    board.stick_switch(pressed=None)
    home(link)  # from 10 mm out: straight onto the switch
    assert board.state().carriage_mm == pytest.approx(0.0)


def test_soft_limits(link: LineLink) -> None:
    home(link)
    for target in ("40.0001", "-5.0001", "45", "40.00000001"):
        reply = link.ask("MOVE", target)
        assert (reply.code, reply.message) == (
            ErrorCode.LIMIT_EXCEEDED,
            f"stage target {target} mm outside the soft limits [-5.0000, 40.0000] mm")
    assert link.values("SREAD") == ("0.0000", "0.0000", "0", "1")  # nothing moved
    assert link.values("MOVE", "40") == ("40.0000",)
    assert link.values("MOVE", "-5") == ("-5.0000",)
    assert link.ask("MOVE", "1e1").code is ErrorCode.BAD_ARGUMENT
    link.values("VENT")


def test_move_argument_count(shared_link: LineLink) -> None:
    reply = shared_link.ask("MOVE")
    assert (reply.code, reply.message) == (ErrorCode.BAD_ARGUMENT,
                                           "MOVE position_mm needs 1 fields, got 0: ''")
