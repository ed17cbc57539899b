"""Conformance, part 4: the project's own RigDriver on both firmwares' ptys: the VERSION and
LIMITS check (and its refusal of host limits wider than the firmware's), the typed errors,
the keepalive that holds the link watchdog off, and restart detection on a reset."""

from __future__ import annotations

import numpy as np
import pytest

from hardware.driver import FirmwareError, RigDriver
from hardware.errors import (
    DeviceConnectionError,
    EStopLatchedError,
    FirmwareRestartedError,
    SafetyLimitError,
    SensorFaultError,
    StageBusyError,
    StageNotHomedError,
)
from hardware.limits import SafetyLimits
from hardware.protocol import FirmwareLimits, LatchReason
from hardware.simavr import LineLink
from tests.firmware.rigs import Rig, on_both


def open_driver(rig: Rig, limits: SafetyLimits | None = None) -> RigDriver:
    driver = RigDriver(rig.port, limits or SafetyLimits(), timeout_s=2.0)
    driver.open()
    return driver


def test_the_driver_checks_version_and_limits_and_types_every_refusal(rig: Rig) -> None:
    with open_driver(rig) as driver:
        assert driver.version().startswith(rig.firmware_id_prefix)
        assert (driver.n_chambers, driver.watchdog_ms) == (2, 2000)
        assert driver.firmware_limits == FirmwareLimits(0.0, 60.0, -5.0, 40.0)
        driver.set_pressures_kpa([20.0, 30.0])
        assert driver.status().targets_kpa == (20.0, 30.0)
        assert driver.read_pressures_kpa().shape == (2,)
        with pytest.raises(SafetyLimitError):
            driver.set_pressures_kpa([61.0, 0.0])  # refused by the driver, before a byte
        with pytest.raises(StageNotHomedError, match="NOT_HOMED"):
            driver.move_stage_mm(10.0)
        driver.home_stage()
        with pytest.raises(StageBusyError, match="BUSY"):
            driver.move_stage_mm(10.0)
        with pytest.raises(FirmwareError, match="UNKNOWN_COMMAND"):  # no TICK in real time
            driver.advance_sim_time_s(0.1)
        driver.vent()
        with pytest.raises(EStopLatchedError, match="ESTOP_LATCHED"):
            driver.set_pressures_kpa([1.0, 1.0])
        status = driver.status()
        assert status.estop_latched and status.latch_reason is LatchReason.ESTOP
        rig.fail_sensor(1)
        rig.wait(0.05)
        with pytest.raises(SensorFaultError, match="SENSOR_FAULT"):
            driver.read_pressures_kpa()
        with pytest.raises(SensorFaultError):
            driver.reset_estop()
        rig.fail_sensor(1, failed=False)
        rig.wait(0.05)
        driver.reset_estop()
        driver.set_pressures_kpa([1.0, 1.0])
        assert not driver.status().estop_latched
        stage = driver.read_stage()
        assert not stage.moving and not stage.homed  # the VENT stopped the homing
        driver.set_pressures_kpa([0.0, 0.0])


@pytest.mark.parametrize(("wider", "match"), [
    (SafetyLimits(max_pressure_kpa=100.0), "max_pressure_kpa 100.0 is above the firmware's 60.0"),
    (SafetyLimits(stage_min_mm=-6.0), "stage_min_mm -6.0 is below the firmware's -5.0"),
    (SafetyLimits(stage_max_mm=41.0), "stage_max_mm 41.0 is above the firmware's 40.0"),
])
def test_host_limits_wider_than_the_firmwares_are_refused(shared_rig: Rig, wider: SafetyLimits,
                                                          match: str) -> None:
    driver = RigDriver(shared_rig.port, wider, timeout_s=2.0)
    with pytest.raises(SafetyLimitError, match=match):
        driver.open()
    assert not driver.is_open
    with pytest.raises(DeviceConnectionError, match="not open"):
        driver.set_pressures_kpa([50.0, 0.0])
    narrower = RigDriver(shared_rig.port, SafetyLimits(max_pressure_kpa=30.0, stage_min_mm=0.0),
                         timeout_s=2.0)
    with narrower:
        assert narrower.status().targets_kpa == (0.0, 0.0)  # nothing was sent


def test_the_keepalive_holds_the_link_and_a_driver_gone_leaves_it_to_the_watchdog(
        both_rigs: tuple[Rig, Rig]) -> None:
    def scenario(rig: Rig, link: LineLink) -> None:
        driver = open_driver(rig)
        driver.set_pressures_kpa([10.0, 10.0])
        rig.wait(2.6)  # past the watchdog's 2000 ms; the keepalive's STATUS holds it off
        assert not driver.status().estop_latched and rig.valves_open() == (False, False)
        driver.close()  # gone without zeroing (a crashed host): the link falls silent
        rig.wait(2.3)
        assert rig.valves_open() == (True, True)
        with open_driver(rig) as again:
            status = again.status()
            assert status.latch_reason is LatchReason.WATCHDOG and status.vented
            assert status.targets_kpa == (0.0, 0.0)

    on_both(both_rigs, scenario)


def test_a_reset_is_reported_as_a_restart_once(rig: Rig) -> None:
    with open_driver(rig) as driver:
        driver.home_stage()
        driver.set_pressures_kpa([15.0, 15.0])
        rig.wait(0.5)
        assert driver.status().time_s > 0.3
        rig.reset()
        with pytest.raises(FirmwareRestartedError, match="restarted"):
            driver.status()  # from this exchange, or from the keepalive's before it
        status = driver.status()  # reported once; the driver goes on
        assert status.vented and status.targets_kpa == (0.0, 0.0) and not status.stage_homed
        assert not status.estop_latched
        driver.set_pressures_kpa([5.0, 5.0])
        np.testing.assert_array_equal(driver.status().targets_kpa, (5.0, 5.0))
        driver.set_pressures_kpa([0.0, 0.0])
