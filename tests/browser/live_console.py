"""The real console app served over HTTP (uvicorn) with its 3D scene, for chromium to drive.

The browser test runs it on the server tests' fake rig and toolkit
(tests/server/server_fakes.py); take_screenshots.py runs it on the simulated bench with the
real models (``simulated_bench=True``: the default first-start bootstrap collects the
paper's dataset and trains the default models, about 1.5 min).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import uvicorn
from server_fakes import FakeSession, FakeToolkit, make_settings

from server.app import create_app

WAIT_S = 30.0
BOOTSTRAP_WAIT_S = 600.0
JOB_WAIT_S = 300.0  # a collection or training on the simulated bench


@dataclass
class LiveConsole:
    """A served app: its base URL, an HTTP client on it and the app's console state."""

    base_url: str
    http: httpx.Client
    state: Any

    @property
    def scene_url(self) -> str:
        return self.state.scene.url

    def wait_job(self, job_id: int) -> dict:
        deadline = time.monotonic() + JOB_WAIT_S
        while time.monotonic() < deadline:
            job = self.http.get(f"/api/v1/jobs/{job_id}").json()
            if job["state"] in ("succeeded", "failed", "cancelled"):
                return job
            time.sleep(0.05)
        raise AssertionError(f"job {job_id} did not finish: {job}")

    def run_job(self, url: str, body: dict) -> dict:
        response = self.http.post(url, json=body)
        response.raise_for_status()
        job = self.wait_job(response.json()["id"])
        if job["state"] != "succeeded":
            raise AssertionError(f"{url} failed: {job}")
        return job

    def prepare_model(self, kind: str = "ssm", trial_sizes: tuple[int, ...] = (30, 30)) -> int:
        """Collect a small dataset and train an active model of `kind` on it."""
        dataset = self.run_job("/api/v1/datasets/collect",
                               {"trial_sizes": list(trial_sizes), "seed": 1})
        trained = self.run_job("/api/v1/models/train", {
            "dataset_id": dataset["result"]["dataset_id"], "kind": kind, "activate": True})
        return trained["result"]["model_id"]


@contextmanager
def live_console(tmp_path: Path, simulated_bench: bool = False, bootstrap: str = "paper",
                 **overrides: Any) -> Iterator[LiveConsole]:
    """`bootstrap` applies to the simulated bench ("off": start empty, train what you need)."""
    if simulated_bench:
        settings = make_settings(tmp_path, **{"scene_enabled": True, "viser_port": 0,
                                              "bootstrap": bootstrap, "trial_steps": 40,
                                              **overrides})
        app = create_app(settings)
    else:
        settings = make_settings(tmp_path, **{"scene_enabled": True, "viser_port": 0,
                                              **overrides})
        session = FakeSession()
        app = create_app(settings, open_rig=lambda _config: session,
                         toolkit=FakeToolkit().toolkit())
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning"))
    thread = threading.Thread(target=server.run, name="live-console", daemon=True)
    thread.start()
    deadline = time.monotonic() + (BOOTSTRAP_WAIT_S if simulated_bench else WAIT_S)
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("the console app did not start")
        time.sleep(0.05)
    port = server.servers[0].sockets[0].getsockname()[1]
    base_url = f"http://127.0.0.1:{port}"
    try:
        with httpx.Client(base_url=base_url, timeout=WAIT_S) as http:
            yield LiveConsole(base_url, http, app.state.console)
    finally:
        server.should_exit = True
        thread.join(timeout=WAIT_S)
