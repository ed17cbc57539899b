"""The session contract of the safety work: start-up at zero, the status fields, zero targets,
a bench that runs in real time between claims, reproducible seeded runs, and an e-stop that
no camera read, wait or TICK delays."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from hardware.bench import SimulatedBench
from hardware.camera.faults import FaultyCamera
from hardware.errors import CameraUnavailableError
from hardware.firmware import ClockMode
from hardware.protocol import MAX_REQUEST_BYTES, LatchReason, Request, decode_frame
from hardware.session import RigConfig, open_bench_session, open_session
from hardware.transport import SerialTransport


class RecordingTransport(SerialTransport):
    """A serial port that keeps every line it wrote."""

    def __init__(self, port: str) -> None:
        super().__init__(port)
        self.written: list[str] = []

    def _write(self, data: bytes) -> None:
        self.written.append(" ".join(decode_frame(data, MAX_REQUEST_BYTES).words))
        super()._write(data)


def wait_until(condition, timeout_s: float = 8.0, every_s: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(every_s)
    return condition()


@pytest.fixture
def bench() -> Iterator[SimulatedBench]:
    built = SimulatedBench.build(RigConfig(seed=4))
    try:
        yield built
    finally:
        built.close()


# ----------------------------------------------------------------- start-up
def test_start_up_sends_zero_targets_before_anything_else(bench: SimulatedBench) -> None:
    ports: list[RecordingTransport] = []

    def recording(port: str) -> RecordingTransport:
        ports.append(RecordingTransport(port))
        return ports[0]

    with open_bench_session(bench, RigConfig(seed=4), transport_factory=recording) as session:
        assert ports[0].written[:3] == ["VERSION", "LIMITS", "PSET 0.000 0.000"]
        status = session.status()
        assert status.commanded_kpa == (0.0, 0.0) and not status.vented
        assert not status.estop_latched and status.latch_reason == "none"


def test_a_latched_firmware_stays_latched_and_vented_through_start_up(
        bench: SimulatedBench) -> None:
    bench.firmware.receive(Request(1, "VENT").encode())  # an e-stop before this process
    bench.firmware.power_cycle()  # and the Uno's reset when its port opens
    with open_bench_session(bench, RigConfig(seed=4)) as session:
        status = session.status()
        assert status.estop_latched and status.latch_reason == "estop" and status.vented
        assert status.commanded_kpa == (0.0, 0.0)
        session.zero_targets()  # a job's normal end while latched: nothing to do
        assert bench.firmware.latch_reason is LatchReason.ESTOP
        session.reset_estop()
        session.zero_targets()
        assert not session.status().vented


# ----------------------------------------------------------------- status and zero
def test_status_reports_commanded_targets_vent_latch_sensors_and_camera() -> None:
    with open_session(RigConfig(seed=2)) as session, session.claim("test"):
        session.set_pressures_kpa([30.0, 15.0])
        session.wait_s(3.0)
        status = session.status()
        assert status.connected and status.camera_available
        assert status.commanded_kpa == (30.0, 15.0)
        np.testing.assert_allclose(status.pressures_kpa, [30.0, 15.0], atol=1.5)
        assert (status.vented, status.estop_latched, status.latch_reason,
                status.sensor_faults) == (False, False, "none", 0)
        assert status.time_s == pytest.approx(3.0, abs=0.02)
        session.zero_targets()
        assert session.status().commanded_kpa == (0.0, 0.0)
        assert not session.status().vented  # zero targets, valves closed: not an e-stop


# ----------------------------------------------------------------- the bench's clocks
def test_the_idle_bench_empties_the_chambers_in_real_time(bench: SimulatedBench) -> None:
    with open_bench_session(bench, RigConfig(seed=4)) as session:
        t0 = session.now_s()
        time.sleep(0.3)
        assert session.now_s() == t0  # paused until the first claim ends
        with session.claim("job"):
            assert bench.firmware.clock_mode is ClockMode.TICKED
            session.set_pressures_kpa([40.0, 20.0])
            session.wait_s(3.0)
            np.testing.assert_allclose(session.read_pressures_kpa(), [40.0, 20.0], atol=1.5)
            session.zero_targets()
        assert bench.firmware.clock_mode is ClockMode.REAL
        ended = session.now_s()
        # nobody ticks: the pumps regulate to 0 kPa on the wall clock
        assert wait_until(lambda: max(session.status().pressures_kpa) < 1.0)
        assert session.now_s() > ended + 0.5
        assert bench.plant.time_s > 3.5


def test_after_a_vent_the_idle_chambers_read_zero(bench: SimulatedBench) -> None:
    with open_bench_session(bench, RigConfig(seed=4)) as session:
        with session.claim("job"):
            session.set_pressures_kpa([35.0, 35.0])
            session.wait_s(3.0)
        time.sleep(0.3)
        assert min(session.status().pressures_kpa) > 30.0  # held in real time
        session.vent()
        assert wait_until(lambda: max(session.status().pressures_kpa) < 0.5)
        status = session.status()
        assert status.vented and status.latch_reason == "estop"
        session.reset_estop()


def seeded_run(seed: int, pause_s: float) -> list[float]:
    """Open, (optionally let the keepalive and status polls run), claim, do a little job."""
    with open_session(RigConfig(seed=seed)) as session:
        time.sleep(pause_s)
        session.status()
        with session.claim("script"):
            out: list[float] = []
            for targets in ([20.0, 10.0], [45.0, 30.0], [5.0, 50.0]):
                session.set_pressures_kpa(targets)
                session.wait_s(1.5)
                out += [*session.measure_pose().as_array(3), *session.read_pressures_kpa()]
                status = session.status()
                out += [*status.pressures_kpa, status.time_s]
            session.zero_targets()
    return out


def test_a_seeded_script_that_claims_at_once_is_bit_identical_run_to_run() -> None:
    first = seeded_run(11, 0.0)
    assert seeded_run(11, 0.0) == first
    # the keepalive's STATUS lines (every 0.5 s) and a status poll before the claim change
    # nothing either: reads draw nothing from the seeded streams
    assert seeded_run(11, 1.2) == first
    assert seeded_run(12, 0.0) != first


# ----------------------------------------------------------------- the e-stop is never late
class SlowCamera:
    """A frame source whose reads take `delay_s` (a camera stuck on a long exposure)."""

    def __init__(self, inner, delay_s: float) -> None:
        self.inner = inner
        self.delay_s = delay_s
        self.reading = threading.Event()

    def read(self) -> np.ndarray:
        self.reading.set()
        time.sleep(self.delay_s)
        return self.inner.read()

    def close(self) -> None:
        self.inner.close()


def test_a_vent_goes_out_while_the_owner_is_inside_a_camera_read(bench: SimulatedBench) -> None:
    cameras: list[SlowCamera] = []

    def slow(camera) -> SlowCamera:
        cameras.append(SlowCamera(camera, 1.5))
        return cameras[0]

    with open_bench_session(bench, RigConfig(seed=4), camera_wrapper=slow) as session:
        read_done: list[float] = []

        def job() -> None:
            with session.claim("job"):
                session.set_pressures_kpa([30.0, 30.0])
                session.measure_pose()
                read_done.append(time.monotonic())

        thread = threading.Thread(target=job)
        thread.start()
        assert cameras[0].reading.wait(5.0)
        called = time.monotonic()
        session.vent()  # from another thread, not the owner
        returned = time.monotonic()
        thread.join()
        assert bench.firmware.latch_reason is LatchReason.ESTOP
        assert returned < read_done[0]  # it did not wait for the camera read
        arrived = bench.firmware.vent_arrivals_monotonic[-1]
        assert arrived - called < 0.25 and returned - called < 0.5  # ~1 ms unloaded
        session.reset_estop()


def test_a_vent_goes_out_while_the_owner_waits(bench: SimulatedBench) -> None:
    with open_bench_session(bench, RigConfig(seed=4)) as session:
        with session.claim("warm-up"):
            pass  # now the bench runs in real time: wait_s is a sleep, as on the real rig
        waiting, wait_done = threading.Event(), []

        def job() -> None:
            session.set_pressures_kpa([20.0, 20.0])
            waiting.set()
            session.wait_s(2.0)
            wait_done.append(time.monotonic())

        thread = threading.Thread(target=job)
        thread.start()
        waiting.wait(5.0)
        time.sleep(0.1)
        called = time.monotonic()
        session.vent()
        returned = time.monotonic()
        thread.join()
        assert returned < wait_done[0] - 1.0
        assert bench.firmware.vent_arrivals_monotonic[-1] - called < 0.25
        session.reset_estop()


# ----------------------------------------------------------------- camera-less sessions
def test_a_session_without_camera_says_so_and_refuses_to_measure(
        bench: SimulatedBench) -> None:
    config = RigConfig(backend="serial", serial_port=bench.port)
    with open_session(config) as session:
        assert not session.has_camera and not session.status().camera_available
        with pytest.raises(CameraUnavailableError, match="no camera"):
            session.measure_pose()
        session.set_pressures_kpa([10.0, 10.0])
        assert session.status().commanded_kpa == (10.0, 10.0)
        assert session.provenance()["camera_source"] is None


def test_a_lost_camera_shows_in_status_until_a_frame_comes_again(bench: SimulatedBench) -> None:
    cameras: list[FaultyCamera] = []

    def faulty(camera) -> FaultyCamera:
        cameras.append(FaultyCamera(camera))
        return cameras[0]

    with open_bench_session(bench, RigConfig(seed=4), camera_wrapper=faulty) as session:
        cameras[0].unplug()
        with pytest.raises(ConnectionError, match="camera device gone"):
            session.measure_pose()
        assert not session.status().camera_available and session.has_camera
        cameras[0].replug()
        session.measure_pose()
        assert session.status().camera_available
