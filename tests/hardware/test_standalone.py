"""The standalone rig (``python -m hardware.firmware``, ``catheter emulate``): a serial-backend
session without camera on its pty, its vent log, a clean stop, and crash recovery: a client
killed with SIGKILL while it holds pressure is caught by the watchdog, and the next session
sees why the rig is latched."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from hardware.firmware.launch import RigProcess, start_rig
from hardware.session import RigConfig, open_session

ROOT = Path(__file__).resolve().parents[2]
WATCHDOG_MS = 300


@dataclass
class Emulator:
    rig: RigProcess
    port_file: Path
    vent_log: Path

    @property
    def port(self) -> str:
        return self.rig.port


def start_emulator(tmp_path: Path, *command: str, options: tuple[str, ...] = ()) -> Emulator:
    port_file, vent_log = tmp_path / "rig.port", tmp_path / "vents.log"
    rig = start_rig("--watchdog-ms", str(WATCHDOG_MS), "--port-file", str(port_file),
                    "--vent-log", str(vent_log), *options, command=command, cwd=ROOT)
    assert rig.port.startswith("/dev/"), rig.port
    assert port_file.read_text().strip() == rig.port
    return Emulator(rig, port_file, vent_log)


@pytest.fixture
def emulator(tmp_path: Path) -> Iterator[Emulator]:
    running = start_emulator(tmp_path, sys.executable, "-m", "hardware.firmware", "--seed", "3")
    try:
        yield running
    finally:
        running.rig.stop(signal.SIGKILL)


CLIENT = textwrap.dedent("""
    import sys, time
    from hardware.session import RigConfig, open_session
    session = open_session(RigConfig(backend="serial", serial_port=sys.argv[1]))
    with session.claim("doomed client"):
        session.set_pressures_kpa([35.0, 25.0])
        print("pressurised", flush=True)
        time.sleep(3600)  # the keepalive holds the link; SIGKILL ends it mid-trial
""")


def test_a_killed_client_is_caught_by_the_watchdog_and_the_next_session_sees_why(
        emulator: Emulator) -> None:
    client = subprocess.Popen([sys.executable, "-c", CLIENT, emulator.port], cwd=ROOT,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert client.stdout.readline().strip() == "pressurised"
        time.sleep(4 * WATCHDOG_MS / 1000)  # alive and silent but for its keepalive
        fired_s = emulator.rig.kill_and_time_watchdog(client)
    finally:
        if client.poll() is None:
            client.kill()
    assert fired_s < WATCHDOG_MS / 1000 + 0.7  # its time plus beat, log and load
    with open_session(RigConfig(backend="serial", serial_port=emulator.port)) as session:
        status = session.status()
        assert status.estop_latched and status.latch_reason == "watchdog" and status.vented
        assert status.commanded_kpa == (0.0, 0.0)  # start-up left the latch alone
        deadline = time.monotonic() + 3.0  # vented (tau 0.08 s), in real time
        while max(session.status().pressures_kpa) > 1.0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert max(session.status().pressures_kpa) < 1.0
        session.reset_estop()  # an operator's reset
        session.set_pressures_kpa([10.0, 10.0])
        session.zero_targets()


def test_a_serial_session_without_camera_runs_on_it_and_vents_are_logged(
        emulator: Emulator) -> None:
    with open_session(RigConfig(backend="serial", serial_port=emulator.port)) as session:
        assert not session.has_camera and not session.is_simulated
        session.set_pressures_kpa([30.0, 30.0])
        session.wait_s(2.0)  # a real sleep: the rig runs in real time on its own
        assert min(session.read_pressures_kpa()) > 25.0
        before = time.monotonic()
        session.vent()
        after = time.monotonic()
        assert session.status().latch_reason == "estop"
        session.reset_estop()
    (arrival,) = [float(line) for line in emulator.vent_log.read_text().split()]
    assert before <= arrival <= after  # the same monotonic clock across processes


def test_sigterm_stops_it_cleanly(emulator: Emulator) -> None:
    assert emulator.rig.stop() == 0
    assert not emulator.port_file.exists()
    assert not os.path.exists(emulator.port)


def test_catheter_emulate_is_the_same_program(tmp_path: Path) -> None:
    running = start_emulator(tmp_path, sys.executable, "-m", "server.cli", "emulate")
    try:
        with open_session(RigConfig(backend="serial", serial_port=running.port)) as session:
            assert session.status().connected
    finally:
        assert running.rig.stop(signal.SIGINT) == 0


def test_its_camera_is_a_snapshot_url_the_serial_backend_reads(tmp_path: Path) -> None:
    calibration = tmp_path / "camera.json"
    running = start_emulator(tmp_path, sys.executable, "-m", "hardware.firmware", "--seed", "3",
                             options=("--camera-port", "0", "--calibration-out",
                                      str(calibration)))
    try:
        url = running.rig.camera_url
        assert url is not None and url.startswith("http://127.0.0.1:")
        config = RigConfig(backend="serial", serial_port=running.port, camera_source=url,
                           calibration_path=calibration)
        with open_session(config) as session:
            assert session.has_camera and session.status().camera_available
            rest = session.measure_pose()
            session.set_pressures_kpa([45.0, 5.0])
            session.wait_s(1.5)  # real time: the rig bends on its own meanwhile
            bent = session.measure_pose()
            assert bent.y_mm - rest.y_mm > 10.0 and bent.theta_deg - rest.theta_deg > 10.0
            assert session.status().last_pose == bent
    finally:
        running.rig.stop()


def test_a_calibration_without_a_camera_is_refused() -> None:
    done = subprocess.run([sys.executable, "-m", "hardware.firmware", "--calibration-out",
                           "x.json"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "--calibration-out needs --camera-port" in done.stderr
