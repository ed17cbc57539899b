"""Faults through the real driver and session, each injected during a trial-like sequence on
the simulated bench (claim, PSETs, waits, poses): recovered ones are counted and the trial
goes on; the others end it with an error naming the fault, the samples so far kept. In every
case no pressure target beyond the limits is ever accepted."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import pytest

from hardware.bench import SimulatedBench
from hardware.camera.faults import FaultyCamera
from hardware.driver import FirmwareError
from hardware.errors import (
    ConsoleError,
    DeviceConnectionError,
    DeviceTimeoutError,
    EStopLatchedError,
    MarkerNotFoundError,
    SensorFaultError,
)
from hardware.firmware import FirmwareEmulator
from hardware.protocol import LatchReason
from hardware.session import RigConfig, RigSession, open_bench_session
from hardware.transport import FaultyTransport, SerialTransport

TARGETS_KPA = ([10.0, 5.0], [25.0, 15.0], [40.0, 30.0], [55.0, 20.0], [30.0, 45.0])
CONFIG = RigConfig(seed=6)


@dataclass
class Rig:
    session: RigSession
    firmware: FirmwareEmulator
    transport: FaultyTransport
    camera: FaultyCamera

    def clear_faults(self) -> None:
        """Every injected fault undone: port and camera back, sensors answering, no pump
        fault pending."""
        self.transport.replug()
        self.camera.replug()
        for chamber in (1, 2):
            self.firmware.restore_sensor(chamber)
        self.firmware.inject_pump_fault(0)


def open_faulty_bench(config: RigConfig) -> Rig:
    """A session on a fresh simulated bench, its port wrapped in a FaultyTransport and its
    camera in a FaultyCamera (open_session's hooks); tests/server/test_rig_faults.py opens
    the console's rig with it."""
    bench = SimulatedBench.build(config)
    made: dict = {}

    def transport(port: str) -> FaultyTransport:
        made["transport"] = FaultyTransport(SerialTransport(port))
        return made["transport"]

    def camera(inner) -> FaultyCamera:
        made["camera"] = FaultyCamera(inner)
        return made["camera"]

    session = open_bench_session(bench, config, transport_factory=transport,
                                 camera_wrapper=camera)
    return Rig(session, bench.firmware, made["transport"], made["camera"])


@pytest.fixture(scope="module")
def module_rig() -> Iterator[Rig]:
    rig = open_faulty_bench(CONFIG)
    yield rig
    rig.session.close()


@pytest.fixture
def rig(module_rig: Rig) -> Iterator[Rig]:
    """The module's rig, put back in order before each test: every fault cleared, connected,
    not latched, at zero; after it, the firmware never accepted a target beyond the limits."""
    r = module_rig
    r.clear_faults()
    if not r.session.status().connected:
        r.session.reconnect()
    with r.session.claim("test setup"):
        r.session.wait_s(0.05)  # one control-loop read with the sensors back
    r.session.reset_estop()
    r.session.zero_targets()
    r.session.take_fault_events()
    yield r
    low, high = r.firmware.target_extremes_kpa
    limits = r.session.limits
    assert limits.min_pressure_kpa <= low and high <= limits.max_pressure_kpa


def run_trial(session: RigSession, samples: list, inject: Callable[[], None] | None = None,
              at: int = 2) -> None:
    """Claim; per step: PSET, wait, pose, pressures. Ends at zero targets however it ends
    (unless the link is gone: then the watchdog's vent is the way out)."""
    with session.claim("trial"):
        try:
            for step, targets in enumerate(TARGETS_KPA):
                if step == at and inject is not None:
                    inject()
                session.set_pressures_kpa(targets)
                session.wait_s(0.5)
                pose = session.measure_pose()
                samples.append((step, pose, tuple(session.read_pressures_kpa())))
        finally:
            with contextlib.suppress(ConsoleError):  # the port is gone: nothing can be sent
                session.zero_targets()


def kinds(session: RigSession) -> list[str]:
    return [event.kind for event in session.take_fault_events()]


# ----------------------------------------------------------------- recovered
RECOVERED_FAULTS = [
    pytest.param(lambda r: r.transport.inject_garbage(), "garbled", id="garbage"),
    pytest.param(lambda r: r.transport.drop_replies(1), "timeout", id="dropped-reply"),
    pytest.param(lambda r: r.transport.delay_replies(1, by_s=0.7), "timeout",  # after 0.5 s
                 id="late-reply"),
    pytest.param(lambda r: r.transport.unplug(failed_opens=0), "reconnect",  # a USB glitch
                 id="port-glitch"),
    pytest.param(lambda r: r.camera.time_out(1), "camera", id="frame-timeout"),
]
"""Faults the driver's and session's retries recover, injected on anything with the
`transport` (FaultyTransport) and `camera` (FaultyCamera) of a rig, with the fault kind
each one is reported as (tests/server/test_rig_faults.py injects them into the console)."""


@pytest.mark.parametrize(("inject", "kind"), RECOVERED_FAULTS)
def test_a_recovered_fault_lets_the_trial_go_on_and_is_counted(
        rig: Rig, inject: Callable[[Rig], None], kind: str) -> None:
    samples: list = []
    run_trial(rig.session, samples, lambda: inject(rig))
    assert len(samples) == len(TARGETS_KPA)
    assert kinds(rig.session) == [kind]
    assert rig.firmware.targets_kpa == (0.0, 0.0) and not rig.firmware.estop_latched
    assert rig.session.status().connected


def test_a_late_reply_is_taken_and_its_repeat_dropped_as_stale(rig: Rig) -> None:
    rig.transport.delay_replies(1, by_s=0.7)
    before = rig.firmware.clock_s
    with rig.session.claim("trial"):
        rig.session.wait_s(0.3)  # one TICK: late once, re-sent, answered from memory
    assert rig.firmware.clock_s == pytest.approx(before + 0.3)
    assert rig.transport.injected["delayed"] >= 1
    assert rig.session.status().connected  # the repeat's reply did not confuse anyone


# ----------------------------------------------------------------- unrecoverable
def test_replies_lost_beyond_the_retries_end_the_trial_with_a_timeout(rig: Rig) -> None:
    samples: list = []
    with pytest.raises(DeviceTimeoutError, match="PSET failed after 3 attempts"):
        run_trial(rig.session, samples, lambda: rig.transport.drop_replies(3))
    assert [s[0] for s in samples] == [0, 1]  # kept
    assert kinds(rig.session) == []
    assert rig.firmware.targets_kpa == (0.0, 0.0)  # zeroed on the way out


def test_an_unplugged_port_ends_the_trial_and_the_watchdog_vents(rig: Rig) -> None:
    samples: list = []
    with pytest.raises(DeviceConnectionError, match="unplugged"):
        run_trial(rig.session, samples, lambda: (rig.session.set_pressures_kpa([40.0, 40.0]),
                                                 rig.transport.unplug()))
    assert len(samples) == 2
    assert not rig.session.status().connected
    with pytest.raises(DeviceConnectionError, match="unplugged"):
        rig.session.reconnect()
    assert not rig.session.status().connected
    # the firmware runs on (real time once the claim ended); the watchdog acts on the silence
    deadline = time.monotonic() + rig.firmware.watchdog_ms / 1000 + 2.0
    while not rig.firmware.estop_latched and time.monotonic() < deadline:
        time.sleep(0.02)
    assert rig.firmware.latch_reason is LatchReason.WATCHDOG
    rig.transport.replug()
    rig.session.reconnect()
    status = rig.session.status()
    assert status.connected and status.latch_reason == "watchdog" and status.vented
    assert kinds(rig.session) == ["reconnect"]
    rig.session.reset_estop()  # the operator's reset; the next trial runs without a restart
    again: list = []
    run_trial(rig.session, again)
    assert len(again) == len(TARGETS_KPA)


def test_a_pump_fault_ends_the_trial_with_the_firmwares_message(rig: Rig) -> None:
    samples: list = []
    with pytest.raises(FirmwareError, match="INTERNAL.*pump fault: chamber 1 pump stalled"):
        run_trial(rig.session, samples, rig.firmware.inject_pump_fault)
    assert len(samples) == 2 and rig.firmware.targets_kpa == (0.0, 0.0)


def test_a_sensor_failure_vents_latches_and_ends_the_trial(rig: Rig) -> None:
    samples: list = []
    with pytest.raises(SensorFaultError, match="chamber 2 not answering"):
        run_trial(rig.session, samples, lambda: rig.firmware.fail_sensor(2))
    assert len(samples) == 2
    status = rig.session.status()
    assert status.estop_latched and status.latch_reason == "sensor" and status.vented
    assert status.sensor_faults == 0b10 and status.commanded_kpa == (0.0, 0.0)
    with pytest.raises(SensorFaultError):
        rig.session.reset_estop()  # refused while the sensor still fails
    with rig.session.claim("operator"), pytest.raises(EStopLatchedError, match="ESTOP_LATCHED"):
        rig.session.set_pressures_kpa([10.0, 10.0])
    rig.firmware.restore_sensor(2)
    with rig.session.claim("operator"):
        rig.session.wait_s(0.05)
    rig.session.reset_estop()
    assert rig.session.status().sensor_faults == 0


@pytest.mark.parametrize(
    ("inject", "error", "match"),
    [
        (lambda c: c.lose_marker(1), MarkerNotFoundError, "marker 'tip'"),
        (lambda c: c.time_out(2), DeviceTimeoutError, "camera: no frame in 2 reads"),
        (lambda c: c.unplug(), DeviceConnectionError, "camera device gone"),
    ],
    ids=["marker-lost", "frame-timeouts", "camera-gone"],
)
def test_a_camera_fault_ends_the_trial_naming_it(rig: Rig, inject: Callable[[FaultyCamera], None],
                                                 error: type[Exception], match: str) -> None:
    samples: list = []
    with pytest.raises(error, match=match):
        run_trial(rig.session, samples, lambda: inject(rig.camera))
    assert len(samples) == 2
    assert rig.firmware.targets_kpa == (0.0, 0.0)
    status = rig.session.status()
    assert status.connected and status.camera_available == (error is not DeviceConnectionError)
