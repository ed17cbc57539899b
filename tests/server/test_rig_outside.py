"""A rig outside the console (issue 10, section 6): the console on the serial backend against
the standalone rig (``python -m hardware.firmware``) and its camera, served as an IP camera's
snapshot URL.

Crash recovery: the console is killed (SIGKILL) mid-trial. The rig's watchdog vents within
its time; the next start-up shows the latch and its reason in health and in the panel and
never resets it by itself; the interrupted job and trial are marked ``interrupted`` and keep
their samples; after an operator's reset the next trial runs. Without a camera the pose is
unavailable and the jobs that need images are refused by name.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient
from server_fakes import LOCAL_URL, Console, health, make_settings, wait_until

from hardware.firmware.launch import RigProcess, start_rig
from server.app import create_app
from server.scene.panel import LATCH_WORDS, status_markdown
from server.settings import Settings

API = "/api/v1"
ROOT = Path(__file__).resolve().parents[2]
SEED = 5  # the rig's and the simulated bench's that collected the data
WATCHDOG_MS = 500
RIG_ID = "bench-5"  # one rig: the simulated bench that collected the data, later served standalone
STARTUP_S = 120.0


@dataclass(frozen=True)
class Prepared:
    """A data folder with a dataset collected on the simulated bench of SEED and an active
    SSM model trained on it, and a target the bench really reached."""

    data_dir: Path
    target: dict[str, float]


@pytest.fixture(scope="module")
def prepared(tmp_path_factory: pytest.TempPathFactory) -> Prepared:
    tmp = tmp_path_factory.mktemp("outside")
    settings = make_settings(tmp, rig_seed=SEED, rig_id=RIG_ID)
    with TestClient(create_app(settings), base_url=LOCAL_URL) as client:
        console = Console(client, None, None, {})  # type: ignore[arg-type]
        dataset_id = console.collect(sizes=(60, 60))
        console.train(dataset_id)
        xy = console.state.registry.load_dataset(dataset_id).states[:, :2]
    x_mm, y_mm = xy[np.argmin(np.linalg.norm(xy - xy.mean(axis=0), axis=1))]
    return Prepared(settings.data_dir, {"x_mm": float(x_mm), "y_mm": float(y_mm)})


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[tuple[RigProcess, Path]]:
    """The standalone rig of SEED with its snapshot camera, and its calibration file."""
    calibration = tmp_path / "camera.json"
    running = start_rig("--seed", str(SEED), "--watchdog-ms", str(WATCHDOG_MS),
                        "--camera-port", "0", "--calibration-out", str(calibration), cwd=ROOT)
    try:
        yield running, calibration
    finally:
        running.stop(signal.SIGKILL)


def serial_settings(data_dir: Path, rig: RigProcess, calibration: Path | None) -> Settings:
    camera = {} if calibration is None else {"camera_source": rig.camera_url,
                                             "calibration_path": calibration}
    return make_settings(data_dir.parent, data_dir=data_dir, hardware_backend="serial",
                         serial_port=rig.port, rig_id=RIG_ID, **camera)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_console_process(settings: Settings, port: int, log: Path) -> subprocess.Popen:
    """`catheter serve` in a process of its own, configured through the environment."""
    env = {**os.environ, "CATHETER_DATA_DIR": str(settings.data_dir),
           "CATHETER_HARDWARE_BACKEND": "serial", "CATHETER_SERIAL_PORT": str(settings.serial_port),
           "CATHETER_CAMERA_SOURCE": str(settings.camera_source),
           "CATHETER_CALIBRATION_PATH": str(settings.calibration_path),
           "CATHETER_RIG_ID": RIG_ID, "CATHETER_TRIAL_STEPS": "40", "CATHETER_BOOTSTRAP": "off",
           "CATHETER_SCENE_ENABLED": "false", "CATHETER_PORT": str(port)}
    with log.open("w") as out:
        return subprocess.Popen([sys.executable, "-m", "server.cli", "serve"], cwd=ROOT,
                                env=env, stdin=subprocess.DEVNULL, stdout=out,
                                stderr=subprocess.STDOUT)


def wait_up(http: httpx.Client, process: subprocess.Popen, log: Path) -> None:
    deadline = time.monotonic() + STARTUP_S
    while time.monotonic() < deadline:
        assert process.poll() is None, f"the console exited: {log.read_text()[-2000:]}"
        try:
            if http.get(f"{API}/health").status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.2)
    raise AssertionError(f"the console did not start: {log.read_text()[-2000:]}")


def test_a_console_killed_mid_trial_is_caught_by_the_watchdog_and_the_next_start_sees_why(
        prepared: Prepared, rig: tuple[RigProcess, Path], tmp_path: Path) -> None:
    process_rig, calibration = rig
    settings = serial_settings(prepared.data_dir, process_rig, calibration)
    port = free_port()
    log = tmp_path / "console.log"
    console = start_console_process(settings, port, log)
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0) as http:
            wait_up(http, console, log)
            r = http.post(f"{API}/jobs", json={"target": prepared.target, "controller": "ssm"})
            assert r.status_code == 202, r.text
            job_id = r.json()["id"]

            def samples_so_far() -> int:
                items = http.get(f"{API}/trials", params={"limit": 1}).json()["items"]
                if not items:
                    return 0
                return len(http.get(f"{API}/trials/{items[0]['id']}").json()["samples"])

            wait_until(lambda: samples_so_far() >= 3, "three samples of the trial stored",
                       timeout_s=60.0)
            assert http.get(f"{API}/health").json()["commanded_kpa"] != [0.0, 0.0]
        fired_s = process_rig.kill_and_time_watchdog(console)  # fed until the kill
    finally:
        if console.poll() is None:
            console.kill()
    assert fired_s < WATCHDOG_MS / 1000 + 1.0  # its time, plus a beat and the load

    with TestClient(create_app(settings), base_url=LOCAL_URL) as client:
        restarted = Console(client, None, None, {})  # type: ignore[arg-type]
        state = health(restarted)
        assert state["connected"] and state["estop_latched"]
        assert state["latch_reason"] == "watchdog" and state["vented"]
        assert state["commanded_kpa"] == [0.0, 0.0]
        panel = status_markdown(restarted.state.latest_state(), None)
        assert "E-STOP LATCHED" in panel and LATCH_WORDS["watchdog"] in panel
        job = client.get(f"{API}/jobs/{job_id}").json()
        assert job["state"] == "interrupted" and "while the job ran" in job["error"]
        (item,) = client.get(f"{API}/trials", params={"status": "interrupted"}).json()["items"]
        trial = client.get(f"{API}/trials/{item['id']}").json()
        assert trial["job_id"] == job_id and len(trial["samples"]) >= 3
        time.sleep(0.5)  # several idle refreshes: nothing resets by itself
        assert health(restarted)["estop_latched"] is True
        refused = restarted.post(f"{API}/jobs", json={"target": prepared.target,
                                                      "controller": "ssm", "steps": 2})
        assert refused.status_code == 409 and refused.json()["error"] == "EStopLatchedError"
        assert restarted.post(f"{API}/estop/reset").json()["latched"] is False  # the operator
        r = restarted.post(f"{API}/jobs", json={"target": prepared.target, "controller": "ssm",
                                                "steps": 2})
        assert r.status_code == 202, r.text
        again = restarted.wait_job(r.json()["id"])
        assert again["state"] == "succeeded", again["error"]
        assert health(restarted)["commanded_kpa"] == [0.0, 0.0]


def test_without_a_camera_the_pose_is_unavailable_and_jobs_needing_images_are_refused(
        tmp_path: Path) -> None:
    running = start_rig("--seed", str(SEED), cwd=ROOT)
    try:
        settings = serial_settings(tmp_path / "data", running, None)
        with TestClient(create_app(settings), base_url=LOCAL_URL) as client:
            console = Console(client, None, None, {})  # type: ignore[arg-type]
            state = health(console)
            assert state["connected"] and not state["camera_available"]
            assert state["last_pose"] is None
            assert "Pose: unavailable (no camera)" in status_markdown(
                console.state.latest_state(), None)
            for path, body, job in (
                    ("/jobs", {"target": {"x_mm": 80.0, "y_mm": 0.0}, "controller": "ssm"},
                     "a trial"),
                    ("/datasets/collect", {"trial_sizes": [10]}, "a collection"),
                    ("/experiments", {"experiment": "exp1"}, "an experiment")):
                r = console.post(f"{API}{path}", json=body)
                assert r.status_code == 503 and r.json()["error"] == "CameraUnavailableError"
                assert "this rig has no camera (serial backend without CATHETER_CAMERA_SOURCE)"\
                       f": {job} needs the tip pose" in r.json()["detail"]
    finally:
        running.stop()
