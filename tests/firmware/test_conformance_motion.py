"""Conformance, part 3: actuation alike on both firmwares: the pressure loop on the same
chamber model (pump, leak, vent of default_plant.json), the vent valves, homing against the
switch, absolute moves in microsteps, the soft limits and backlash left uncompensated. Each
test runs once per firmware (rigs.py)."""

from __future__ import annotations

import numpy as np
import pytest

from hardware.protocol import ErrorCode, FirmwareStatus
from hardware.simavr import LineLink
from tests.firmware.rigs import Rig, home, on_both, settle


def step_response(samples: list[tuple[float, float, float]], chamber: int,
                  target_kpa: float) -> tuple[float, float]:
    """(10-90 % rise time in s, overshoot in % of the step) of a step from 0 kPa."""
    t = np.array([s[0] for s in samples])
    p = np.array([s[chamber] for s in samples])
    rise = t[np.argmax(p >= 0.9 * target_kpa)] - t[np.argmax(p >= 0.1 * target_kpa)]
    return float(rise), float(max(p.max() - target_kpa, 0.0) / target_kpa * 100.0)


def test_pressure_steps_regulate_down_with_the_valves_closed_and_vent_empties(
        both_rigs: tuple[Rig, Rig]) -> None:
    def scenario(rig: Rig, link: LineLink) -> None:
        assert link.values("PSET", "25.000", "40.000") == ("25.000", "40.000")
        s = FirmwareStatus.from_words(link.values("STATUS"))
        assert s.targets_kpa == (25.0, 40.0) and not s.vented
        assert rig.valves_open() == (False, False)
        samples = rig.wait(2.5, keepalive=link)
        for chamber, target in ((1, 25.0), (2, 40.0)):
            rise_s, overshoot_pct = step_response(samples, chamber, target)
            assert 0.7 < rise_s < 1.3 and overshoot_pct < 3.0  # both measure 0.97 s, < 1 %
        assert rig.true_pressures_kpa() == pytest.approx((25.0, 40.0), abs=0.5)
        assert [float(p) for p in link.values("PREAD")] == pytest.approx([25.0, 40.0], abs=1.0)
        # down again with the valves closed: the pumps draw the chambers out
        assert link.values("PSET", "10", "20") == ("10.000", "20.000")
        rig.wait(2.0, keepalive=link)
        assert rig.valves_open() == (False, False)
        assert rig.true_pressures_kpa() == pytest.approx((10.0, 20.0), abs=0.5)
        assert link.values("VENT") == ()
        assert rig.valves_open() == (True, True)
        rig.wait(0.5)
        assert max(rig.true_pressures_kpa()) < 0.5  # vent time constant 0.08 s

    on_both(both_rigs, scenario)


def test_absolute_moves_wait_for_homing(rig: Rig, link: LineLink) -> None:
    reply = link.ask("MOVE", "5")
    assert (reply.code, reply.message) == (ErrorCode.NOT_HOMED,
                                           "stage not homed: send HOME before an absolute move")
    assert rig.switch_pressed()  # powered up on the switch, as StageConfig's default
    assert link.values("HOME") == ()
    assert link.values("SREAD")[2:] == ("1", "0")  # moving, not homed
    reply = link.ask("MOVE", "5")
    assert (reply.code, reply.message) == (ErrorCode.BUSY,
                                           "stage is homing; wait until it finishes")
    assert settle(link) == ("0.0000", "0.0000", "0", "1")
    assert rig.switch_pressed() and rig.carriage_mm() == pytest.approx(0.0)


def test_moves_round_to_microsteps_and_leave_backlash_uncompensated(
        both_rigs: tuple[Rig, Rig]) -> None:
    def scenario(rig: Rig, link: LineLink) -> None:
        home(link)
        assert link.values("MOVE", "10.0013") == ("10.0025",)
        assert link.values("SREAD")[1:3] == ("10.0025", "1")
        assert settle(link) == ("10.0025", "10.0025", "0", "1")
        assert rig.carriage_mm() == pytest.approx(10.0025 - 0.1)  # +x lands a backlash short
        assert link.values("MOVE", "5") == ("5.0000",)
        settle(link)
        assert rig.carriage_mm() == pytest.approx(5.0)  # -x lands exactly
        # ties go to the even microstep
        assert link.values("MOVE", "0.00125") == ("0.0000",)
        assert link.values("MOVE", "0.00375") == ("0.0050",)
        assert link.values("MOVE", "-0") == ("0.0000",)

    on_both(both_rigs, scenario)


def test_homing_from_off_the_switch_and_an_interrupted_homing(
        both_rigs: tuple[Rig, Rig]) -> None:
    def scenario(rig: Rig, link: LineLink) -> None:
        home(link)
        link.values("MOVE", "3")
        settle(link)
        assert not rig.switch_pressed()
        home(link)
        assert rig.carriage_mm() == pytest.approx(0.0)
        link.values("MOVE", "3")
        settle(link)
        link.values("HOME")
        link.values("VENT")  # stops the stage at once
        assert link.values("SREAD")[2:] == ("0", "0")  # stopped, unhomed
        link.values("RESET")
        assert link.ask("MOVE", "1").code is ErrorCode.NOT_HOMED


    on_both(both_rigs, scenario)
