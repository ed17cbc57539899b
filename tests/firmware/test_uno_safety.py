"""Safety that needs no host, on the firmware in simavr: the latch and its EEPROM record,
the link watchdog, a reset mid-session, a dead pressure sensor and a hung control loop."""

from __future__ import annotations

import time

from hardware.protocol import ErrorCode, decode_frame
from hardware.simavr import LineLink, SimulatedUno


def status(link: LineLink) -> dict[str, object]:
    v = link.values("STATUS")
    return {"estop": v[0] == "1", "homed": v[1] == "1", "moving": v[2] == "1",
            "clock_s": float(v[3]), "targets": tuple(float(x) for x in v[6:8]),
            "pressures": tuple(float(x) for x in v[8:10]), "vented": v[10] == "1",
            "reason": v[11], "faults": int(v[12])}


def err_words(link: LineLink, verb: str) -> tuple[str, ...]:
    """The words of an ERR reply (ERR 10 included, which protocol v1's Reply cannot read)."""
    return decode_frame(link.send_bytes(link.request_line(verb))).words


def test_vent_latches_until_reset_and_reset_leaves_it_vented(link: LineLink) -> None:
    link.values("PSET", "20", "20")
    link.values("VENT")
    for verb, args in (("PSET", ("1", "1")), ("MOVE", ("5",)), ("HOME", ())):
        reply = link.ask(verb, *args)
        assert (reply.code, reply.message) == (ErrorCode.ESTOP_LATCHED,
                                               f"e-stop latched: {verb} refused until RESET")
    for verb in ("STATUS", "PREAD", "SREAD", "VERSION", "LIMITS", "VENT"):
        assert link.ask(verb).ok
    assert link.values("RESET") == ()
    s = status(link)
    assert not s["estop"] and s["reason"] == "none" and s["vented"]
    link.values("PSET", "1", "1")
    assert not status(link)["vented"]


def test_the_latch_survives_a_reset_in_eeprom(link: LineLink, board: SimulatedUno) -> None:
    link.values("VENT")
    before = status(link)["clock_s"]
    board.reset()
    s = status(link)
    assert s["clock_s"] < before  # the firmware restarted
    assert s["estop"] and s["reason"] == "estop" and s["vented"] and not s["homed"]
    link.values("RESET")
    board.reset()
    s = status(link)
    assert not s["estop"] and s["reason"] == "none"


def test_a_reset_mid_session_comes_up_vented_and_unhomed(link: LineLink,
                                                       board: SimulatedUno) -> None:
    link.values("HOME")
    link.values("PSET", "30", "30")
    board.wait_simulated(1.0, keepalive=link)
    assert link.values("SREAD")[3] == "1"
    board.reset()
    state = board.state()
    assert state.valves_open == (True, True) and state.resets == 1
    later = board.wait_simulated(0.2)
    assert later.pump_steps == state.pump_steps  # the pumps stay still, the valves vent
    s = status(link)
    assert s["vented"] and s["targets"] == (0.0, 0.0) and not s["homed"]
    assert not s["estop"] and s["reason"] == "none"  # a reset is no latch cause
    assert max(board.wait_simulated(0.3).pressures_kpa) < 1.0


def test_the_watchdog_vents_a_silent_energised_rig(link: LineLink, board: SimulatedUno) -> None:
    link.values("PSET", "10", "10")
    state = board.wait_simulated(1.9)
    assert state.valves_open == (False, False)  # not yet: 2000 ms of silence allowed
    board.wait_simulated(0.3)
    assert board.state().valves_open == (True, True)
    s = status(link)
    assert s["estop"] and s["reason"] == "watchdog" and s["vented"]
    assert s["targets"] == (0.0, 0.0)
    assert link.ask("PSET", "1", "1").code is ErrorCode.ESTOP_LATCHED
    link.values("RESET")
    assert not status(link)["estop"]


def test_the_watchdog_is_quiet_while_nothing_is_energised(link: LineLink,
                                                        board: SimulatedUno) -> None:
    link.values("PSET", "0", "0")  # zero targets, valves closed, stage idle
    board.wait_simulated(2.2)
    s = status(link)
    assert not s["estop"] and s["reason"] == "none" and not s["vented"]


def test_traffic_of_any_verb_feeds_the_watchdog(link: LineLink, board: SimulatedUno) -> None:
    link.values("PSET", "5", "5")
    for _ in range(5):  # 2.5 s in all, 0.5 s of silence at most
        board.wait_simulated(0.5)
        assert link.ask("FLY").code is ErrorCode.UNKNOWN_COMMAND  # decodes: counts
    assert not status(link)["estop"]


def test_a_moving_stage_arms_the_watchdog(link: LineLink, board: SimulatedUno) -> None:
    link.values("HOME")
    while link.values("SREAD")[3] != "1":
        time.sleep(0.05)
    link.values("MOVE", "35")  # 3.5 s of travel
    board.wait_simulated(2.3)
    position, target, moving, homed = link.values("SREAD")
    assert moving == "0" and float(position) < 30.0
    assert status(link)["reason"] == "watchdog"


def test_a_dead_sensor_latches_and_reset_waits_for_it(link: LineLink,
                                                      board: SimulatedUno) -> None:
    link.values("PSET", "20", "20")
    board.wait_simulated(1.2, keepalive=link)
    board.fail_sensor(2)
    board.wait_simulated(0.05)
    s = status(link)
    assert s["estop"] and s["reason"] == "sensor" and s["faults"] == 2 and s["vented"]
    assert board.state().valves_open == (True, True)
    board.wait_simulated(0.2)
    later = status(link)
    # chamber 1 vents, chamber 2 repeats its last good reading (sensor_faults marks it stale)
    assert later["pressures"][0] < s["pressures"][0] - 5.0
    assert later["pressures"][1] == s["pressures"][1] > 15.0
    assert err_words(link, "PREAD") == ("ERR", "10", "pressure", "sensor", "of", "chamber",
                                        "2", "not", "answering")
    assert err_words(link, "RESET")[:2] == ("ERR", "10")
    assert status(link)["estop"]
    board.fail_sensor(2, failed=False)
    board.wait_simulated(0.05)
    assert status(link)["faults"] == 0 and status(link)["estop"]
    assert link.ask("PREAD").ok
    assert link.values("RESET") == ()
    assert not status(link)["estop"]


def test_a_dead_sensor_latches_even_when_idle(link: LineLink, board: SimulatedUno) -> None:
    board.fail_sensor(1)
    board.wait_simulated(0.05)
    s = status(link)
    assert s["reason"] == "sensor" and s["faults"] == 1


def test_a_hung_control_loop_is_vented_then_reset_by_the_hardware_watchdog(
        link: LineLink, board: SimulatedUno) -> None:
    link.values("PSET", "20", "20")
    board.wait_simulated(0.5, keepalive=link)
    board.hang()
    board.wait_simulated(0.1)  # past the 30 ms stall guard, before the 250 ms watchdog
    assert board.state().valves_open == (True, True)
    reply = link.ask("STATUS")
    assert (reply.code, reply.message) == (ErrorCode.INTERNAL, "control loop stalled")
    state = board.wait_simulated(0.4)
    assert state.resets == 1
    s = status(link)
    assert s["estop"] and s["reason"] == "watchdog" and s["vented"] and s["clock_s"] < 0.5
