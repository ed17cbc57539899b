"""What only the real firmware has, on the firmware in simavr: the differences that
docs/protocol.md ("Where the two firmwares differ") names and that the emulator cannot show,
because it has no control loop to hang, no switch wire to break and no pump step pins."""

from __future__ import annotations

import pytest

from hardware.protocol import ErrorCode, FirmwareStatus, LatchReason
from tests.firmware.rigs import UnoRig, home, settle


def test_a_hung_control_loop_is_vented_then_reset_by_the_hardware_watchdog(uno: UnoRig) -> None:
    link = uno.link()
    try:
        link.values("PSET", "20", "20")
        uno.wait(0.5, keepalive=link)
        for _ in range(3):
            uno.board.hang()  # answered once the 30 ms stall guard has tripped
            assert uno.valves_open() == (True, True)  # the step interrupt vented on its own
            reply = link.ask("STATUS")
            if reply.code is ErrorCode.INTERNAL:
                break
            # a host slower than the 210 ms to the hardware watchdog meets the reset board
            assert reply.ok and FirmwareStatus.from_words(reply.values).time_s < 0.5
            link.values("RESET")
        else:
            pytest.fail("the stalled firmware never answered ERR 9")
        assert reply.message == "control loop stalled"
        resets = uno.board.state().resets
        uno.wait(0.4)
        assert uno.board.state().resets == resets + 1
        s = FirmwareStatus.from_words(link.values("STATUS"))
        assert (s.estop_latched, s.latch_reason, s.vented) == (True, LatchReason.WATCHDOG, True)
        assert s.time_s < 0.5 and s.targets_kpa == (0.0, 0.0)
    finally:
        link.close()


def test_homing_gives_up_on_a_switch_that_never_changes(uno: UnoRig) -> None:
    link = uno.link()
    try:
        uno.board.stick_switch(pressed=True)  # a broken wire to the normally-closed switch
        link.values("HOME")
        assert settle(link) == ("10.0000", "10.0000", "0", "0")  # 10 mm off it at most
        assert link.ask("MOVE", "1").code is ErrorCode.NOT_HOMED
        uno.board.stick_switch(pressed=None)
        home(link)  # from 10 mm out: straight onto the switch
        assert uno.carriage_mm() == pytest.approx(0.0)
    finally:
        link.close()


def test_after_a_reset_the_pumps_step_pins_stay_still(uno: UnoRig) -> None:
    link = uno.link()
    try:
        link.values("PSET", "30", "30")
        uno.wait(0.3, keepalive=link)
        uno.reset()
        before = uno.board.state()
        assert before.valves_open == (True, True)
        uno.wait(0.2)
        assert uno.board.state().pump_steps == before.pump_steps
    finally:
        link.close()
