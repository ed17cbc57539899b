"""The console on the emulated board: ``CATHETER_HARDWARE_BACKEND=serial`` and
``CATHETER_SERIAL_PORT=<the harness's pty>``, no camera. The app starts on the firmware in
simavr, health shows the rig (pressures, commanded targets, the latch), the e-stop reaches
the firmware, and what needs an image (a trial, a collection) ends with an error that says
the rig has no camera, while the console keeps running.

Models come from the server tests' fake toolkit (instant training on an imported CSV), so
the test exercises the app, the worker, the real session and driver and the firmware, not
torch."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from server_fakes import LOCAL_URL, FakeToolkit

from server.app import create_app
from server.settings import Settings
from tests.firmware.rigs import UnoRig

API = "/api/v1"
WAIT_S = 30.0
NO_CAMERA = "this rig has no camera"


def toy_csv(trials: int = 2, rows: int = 30) -> bytes:
    """A dataset recorded elsewhere: the tip moves with the pressure difference."""
    lines = ["trial,p1_cmd_kpa,p2_cmd_kpa,x_mm,y_mm,theta_deg"]
    for trial in range(trials):
        for k in range(rows):
            p1, p2 = (k * 1.5) % 40.0, (k * 2.5 + 10 * trial) % 40.0
            lines.append(f"{trial},{p1},{p2},{60.0 - 0.05 * (p1 + p2)},{0.5 * (p1 - p2)},"
                         f"{0.6 * (p1 - p2)}")
    return ("\n".join(lines) + "\n").encode()


@pytest.fixture
def console(uno: UnoRig, tmp_path: Path,
            monkeypatch: pytest.MonkeyPatch) -> Iterator[TestClient]:
    monkeypatch.setenv("CATHETER_HARDWARE_BACKEND", "serial")
    monkeypatch.setenv("CATHETER_SERIAL_PORT", uno.port)
    monkeypatch.setenv("CATHETER_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("CATHETER_SCENE_ENABLED", "false")
    monkeypatch.setenv("CATHETER_STREAM_INTERVAL_S", "0.05")
    monkeypatch.setenv("CATHETER_TRIAL_STEPS", "4")
    settings = Settings()  # from the environment, as `catheter serve` reads it
    assert (settings.hardware_backend, settings.camera_source) == ("serial", None)
    app = create_app(settings, toolkit=FakeToolkit().toolkit())
    with TestClient(app, base_url=LOCAL_URL) as client:
        yield client


def until(fetch: Callable[[], dict], ready: Callable[[dict], bool], what: str) -> dict:
    """`fetch()` again until `ready` says yes (AssertionError naming `what` after WAIT_S)."""
    deadline = time.monotonic() + WAIT_S
    while not ready(value := fetch()):
        assert time.monotonic() < deadline, f"never {what}: {value}"
        time.sleep(0.05)
    return value


def health_when(client: TestClient, ready: Callable[[dict], bool], what: str) -> dict:
    return until(lambda: client.get(f"{API}/health").json(), ready, f"health showed {what}")


def finished(client: TestClient, job_id: int) -> dict:
    return until(lambda: client.get(f"{API}/jobs/{job_id}").json(),
                 lambda job: job["state"] in ("succeeded", "failed", "cancelled"),
                 f"job {job_id} finished")


def test_the_console_runs_on_the_emulated_board_without_a_camera(
        console: TestClient, uno: UnoRig) -> None:
    health = health_when(console, lambda h: h["connected"] and h["rig_time_s"] > 0.0,
                         "the rig connected")
    assert health["backend"] == "serial" and health["status"] == "ok"
    assert len(health["pressures_kpa"]) == 2 and all(abs(p) < 1.0
                                                      for p in health["pressures_kpa"])
    assert health["commanded_kpa"] == [0.0, 0.0]  # start-up zeroed the targets
    assert not health["estop_latched"] and health["last_pose"] is None  # no camera, no pose
    assert uno.valves_open() == (False, False)  # the start-up's PSET 0 reached the firmware
    assert console.get("/dashboard/").status_code == 200

    # what needs an image is refused at once, with an error that names the missing camera
    collect = console.post(f"{API}/datasets/collect", json={"trial_sizes": [5], "seed": 1})
    assert collect.status_code == 503 and NO_CAMERA in collect.json()["detail"], collect.text
    imported = console.post(f"{API}/datasets/import", params={"name": "lab"},
                            content=toy_csv(), headers={"Content-Type": "text/csv"})
    assert imported.status_code == 201, imported.text
    train = console.post(f"{API}/models/train",
                         json={"dataset_id": imported.json()["id"], "kind": "ssm",
                               "activate": True})
    assert finished(console, train.json()["id"])["state"] == "succeeded"
    trial = console.post(f"{API}/jobs", json={"target": {"x_mm": 58.0, "y_mm": 0.0},
                                             "controller": "ssm"})
    assert trial.status_code == 503 and NO_CAMERA in trial.json()["detail"], trial.text
    assert max(uno.true_pressures_kpa()) < 1.0  # nothing was pressurised
    health = console.get(f"{API}/health").json()
    assert health["connected"] and not health["estop_latched"]

    # the e-stop reaches the firmware; health shows the latch until a reset
    assert console.post(f"{API}/estop").status_code == 200
    health = health_when(console, lambda h: h["estop_latched"] and h["vented"], "the latch")
    assert health["latch_reason"] == "estop" and health["commanded_kpa"] == [0.0, 0.0]
    assert uno.valves_open() == (True, True)  # the firmware vented
    assert console.post(f"{API}/estop/reset").status_code == 200
    health = health_when(console, lambda h: not h["estop_latched"], "the reset")
    assert health["connected"] and uno.valves_open() == (True, True)  # RESET vents on
