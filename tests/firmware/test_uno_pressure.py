"""Pressure targets on the firmware in simavr: argument and limit checks, regulation of the
chamber model through the pump step pins, and the vent valves."""

from __future__ import annotations

import pytest

from hardware.protocol import ErrorCode
from hardware.simavr import LineLink, SimulatedUno


def status(link: LineLink) -> dict[str, object]:
    v = link.values("STATUS")
    return {"estop": v[0] == "1", "targets": tuple(float(x) for x in v[6:8]),
            "pressures": tuple(float(x) for x in v[8:10]), "vented": v[10] == "1",
            "reason": v[11], "faults": int(v[12]), "clock_s": float(v[3])}


def test_pset_regulates_both_chambers(link: LineLink, board: SimulatedUno) -> None:
    assert link.values("PSET", "25.000", "40.000") == ("25.000", "40.000")
    s = status(link)
    assert s["targets"] == (25.0, 40.0) and not s["vented"]
    assert board.state().valves_open == (False, False)
    state = board.wait_simulated(3.0, keepalive=link)
    assert state.pressures_kpa == pytest.approx((25.0, 40.0), abs=0.5)
    readings = [float(p) for p in link.values("PREAD")]
    assert readings == pytest.approx([25.0, 40.0], abs=1.0)
    # and back down to a zero target with the valves still closed: the pumps draw it out
    assert link.values("PSET", "0", "0") == ("0.000", "0.000")
    state = board.wait_simulated(2.5, keepalive=link)
    assert state.valves_open == (False, False)
    assert max(state.pressures_kpa) < 0.5
    assert not status(link)["vented"]


@pytest.mark.parametrize(("args", "message"), [
    (("25",), "PSET target_kpa needs 2 fields, got 1: '25'"),
    (("1", "2", "3"), "PSET target_kpa needs 2 fields, got 3: '1 2 3'"),
    (("nan", "1"), "field PSET target_kpa is not a decimal number: 'nan'"),
    (("1", "1e3"), "field PSET target_kpa is not a decimal number: '1e3'"),
    (("-", "1"), "field PSET target_kpa is not a decimal number: '-'"),
    (("1.2.3", "1"), "field PSET target_kpa is not a decimal number: '1.2.3'"),
])
def test_pset_refuses_bad_arguments(shared_link: LineLink, args: tuple[str, ...],
                                    message: str) -> None:
    reply = shared_link.ask("PSET", *args)
    assert (reply.code, reply.message) == (ErrorCode.BAD_ARGUMENT, message)


@pytest.mark.parametrize("args", [("60.001", "0"), ("0", "-0.001"), ("75.000", "10.000"),
                                  ("60.0000001", "0"), ("-0.0000001", "0"),
                                  ("99999999999999999999", "0")])
def test_pset_outside_the_hard_limits_is_refused_without_acting(
        shared_link: LineLink, args: tuple[str, str]) -> None:
    reply = shared_link.ask("PSET", *args)
    assert reply.code is ErrorCode.LIMIT_EXCEEDED
    assert "outside the safety limits [0.000, 60.000] kPa" in reply.message
    s = status(shared_link)
    assert s["targets"] == (0.0, 0.0) and s["vented"]


def test_pset_numbers_as_the_protocol_writes_them(link: LineLink) -> None:
    for args, accepted in [
        (("60", "0"), ("60.000", "0.000")), (("+5", ".5"), ("5.000", "0.500")),
        (("5.", "-0"), ("5.000", "0.000")), (("0012.50", "1.0005"), ("12.500", "1.000")),
        (("1.0015", "0.00049"), ("1.002", "0.000")),
    ]:
        assert link.values("PSET", *args) == accepted


def test_vent_opens_the_valves_and_the_chambers_empty(link: LineLink,
                                                      board: SimulatedUno) -> None:
    link.values("PSET", "30.000", "30.000")
    board.wait_simulated(1.5, keepalive=link)
    assert min(board.state().pressures_kpa) > 25.0
    assert link.values("VENT") == ()
    state = board.state()
    assert state.valves_open == (True, True)
    s = status(link)
    assert s["vented"] and s["estop"] and s["reason"] == "estop" and s["targets"] == (0, 0)
    state = board.wait_simulated(0.5)
    assert max(state.pressures_kpa) < 0.5  # vent time constant 0.08 s
