"""Conformance, part 2: safety that needs no host, alike on both firmwares: the latch and
its first reason, the latch kept across a reset, a reset mid-session, the link watchdog, a
dead pressure sensor, an internal fault. Each test runs once per firmware (rigs.py)."""

from __future__ import annotations

import pytest

from hardware.protocol import ErrorCode, FirmwareStatus, LatchReason, Reply
from hardware.simavr import LineLink
from tests.firmware.rigs import Rig, home, on_both


def status(link: LineLink) -> FirmwareStatus:
    return FirmwareStatus.from_words(link.values("STATUS"))


def latched_refusal(verb: str) -> str:
    """The same words whatever the reason (STATUS's latch_reason says which)."""
    return f"e-stop latched: {verb} refused until RESET"


# ----------------------------------------------------------------- the latch
def test_vent_latches_until_reset_and_reset_leaves_it_vented(rig: Rig, link: LineLink) -> None:
    link.values("PSET", "20", "20")
    assert rig.valves_open() == (False, False)
    assert link.values("VENT") == ()
    assert rig.valves_open() == (True, True)
    for verb, args in (("PSET", ("1", "1")), ("MOVE", ("5",)), ("HOME", ())):
        reply = link.ask(verb, *args)
        assert (reply.code, reply.message) == (ErrorCode.ESTOP_LATCHED,
                                               latched_refusal(verb))
    for verb in ("STATUS", "PREAD", "SREAD", "VERSION", "LIMITS", "VENT"):
        assert link.ask(verb).ok, verb
    s = status(link)
    assert (s.estop_latched, s.latch_reason, s.vented, s.targets_kpa) == (
        True, LatchReason.ESTOP, True, (0.0, 0.0))
    assert link.values("RESET") == ()
    s = status(link)
    assert not s.estop_latched and s.latch_reason is LatchReason.NONE and s.vented
    assert rig.valves_open() == (True, True)  # RESET pressurises nothing
    link.values("PSET", "1", "1")
    assert not status(link).vented and rig.valves_open() == (False, False)


def test_the_latch_survives_a_reset(rig: Rig, link: LineLink) -> None:
    link.values("VENT")
    rig.wait(0.1)
    before = status(link).time_s
    rig.reset()
    s = status(link)
    assert s.time_s < before  # the firmware restarted
    assert (s.estop_latched, s.latch_reason, s.vented, s.stage_homed) == (
        True, LatchReason.ESTOP, True, False)
    link.values("RESET")
    rig.reset()
    s = status(link)
    assert not s.estop_latched and s.latch_reason is LatchReason.NONE


def test_a_reset_mid_session_comes_up_vented_unhomed_and_unlatched(
        both_rigs: tuple[Rig, Rig]) -> None:
    def scenario(rig: Rig, link: LineLink) -> None:
        home(link)
        link.values("PSET", "30", "30")
        rig.wait(1.0, keepalive=link)
        assert min(rig.true_pressures_kpa()) > 20.0
        rig.reset()
        assert rig.valves_open() == (True, True)
        s = status(link)
        assert s.vented and s.targets_kpa == (0.0, 0.0) and not s.stage_homed
        assert not s.estop_latched and s.latch_reason is LatchReason.NONE  # a reset is no cause
        assert link.ask("MOVE", "1").code is ErrorCode.NOT_HOMED
        rig.wait(0.4)
        assert max(rig.true_pressures_kpa()) < 1.0  # vent time constant 0.08 s

    on_both(both_rigs, scenario)


# ----------------------------------------------------------------- the link watchdog
def test_the_watchdog_is_fed_by_any_verb_and_fires_after_silence(
        both_rigs: tuple[Rig, Rig]) -> None:
    def scenario(rig: Rig, link: LineLink) -> None:
        link.values("PSET", "10", "10")
        # 2.5 s of requests the firmware answers ERR 3: each one decodes, so each one counts
        rig.wait(2.5, keepalive=link, keepalive_verb="FLY")
        assert not status(link).estop_latched
        rig.wait(1.7)  # silent, and 2000 ms allowed
        assert rig.valves_open() == (False, False)
        rig.wait(0.5)
        assert rig.valves_open() == (True, True)
        s = status(link)
        assert (s.estop_latched, s.latch_reason, s.vented, s.targets_kpa) == (
            True, LatchReason.WATCHDOG, True, (0.0, 0.0))
        reply = link.ask("PSET", "1", "1")
        assert reply.message == latched_refusal("PSET")
        link.values("RESET")
        assert not status(link).estop_latched

    on_both(both_rigs, scenario)


def test_the_watchdog_sleeps_while_idle_and_a_moving_stage_arms_it(
        both_rigs: tuple[Rig, Rig]) -> None:
    def scenario(rig: Rig, link: LineLink) -> None:
        home(link)
        link.values("PSET", "0", "0")  # zero targets, valves closed, stage idle
        rig.wait(2.2)
        s = status(link)
        assert not s.estop_latched and not s.vented
        link.values("MOVE", "35")  # 3.5 s of travel
        rig.wait(2.3)
        position, _, moving, homed = link.values("SREAD")
        assert moving == "0" and 15.0 < float(position) < 30.0 and homed == "1"
        assert status(link).latch_reason is LatchReason.WATCHDOG

    on_both(both_rigs, scenario)


# ----------------------------------------------------------------- sensors
def test_a_dead_sensor_latches_and_reset_waits_for_it(
        both_rigs: tuple[Rig, Rig]) -> None:
    def scenario(rig: Rig, link: LineLink) -> None:
        link.values("PSET", "20", "20")
        rig.wait(1.0, keepalive=link)
        rig.fail_sensor(2)
        rig.wait(0.05)
        s = status(link)
        assert (s.estop_latched, s.latch_reason, s.sensor_faults, s.vented) == (
            True, LatchReason.SENSOR, 0b10, True)
        assert rig.valves_open() == (True, True)
        rig.wait(0.5)
        later = status(link)
        # chamber 1 vents and reads it, chamber 2 repeats its last good reading
        # (sensor_faults marks it stale) while it vents too
        assert later.pressures_kpa[0] < 1.0 and max(rig.true_pressures_kpa()) < 1.0
        assert later.pressures_kpa[1] == s.pressures_kpa[1] > 15.0
        for verb in ("PREAD", "RESET"):
            reply = link.ask(verb)
            assert (reply.seq, reply.code, reply.message) == (
                link.seq, ErrorCode.SENSOR_FAULT, "pressure sensor of chamber 2 not answering")
        assert status(link).estop_latched
        rig.fail_sensor(2, failed=False)
        rig.wait(0.05)
        s = status(link)
        assert s.sensor_faults == 0 and s.estop_latched
        assert link.ask("PREAD").ok
        assert link.values("RESET") == ()
        assert not status(link).estop_latched

    on_both(both_rigs, scenario)


def test_a_dead_sensor_latches_when_idle_and_the_first_reason_stays(rig: Rig,
                                                                    link: LineLink) -> None:
    rig.fail_sensor(1)
    rig.wait(0.05)
    s = status(link)
    assert (s.latch_reason, s.sensor_faults) == (LatchReason.SENSOR, 0b01)
    link.values("VENT")  # a second trip keeps the first reason
    assert status(link).latch_reason is LatchReason.SENSOR


def test_an_internal_fault_is_answered_err_9_naming_it(rig: Rig, link: LineLink) -> None:
    link.values("PSET", "5", "5")
    for _ in range(3):
        message = rig.internal_fault()
        reply = link.ask("PSET", "1", "1")
        if reply.code is ErrorCode.INTERNAL:
            break
        # only the Uno can miss: a host slower than its 210 ms between the stall guard and
        # the hardware watchdog meets the reset board, latched by that watchdog
        assert rig.kind == "uno" and reply.code is ErrorCode.ESTOP_LATCHED
        link.values("RESET")
    else:
        pytest.fail("the firmware never answered ERR 9")
    assert (reply.seq, reply.message) == (link.seq, message)
    assert Reply.decode(link.send_bytes(link.request_line("VENT"))).ok  # VENT always goes
