"""The console's speed on the simulated bench: submit -> first command, trial time, API reads.

Goal: a submitted trial's first pressure command leaves within 100 ms of the POST when the
rig is idle (planning included), and a health read answers in a few ms. Measured through
the real app (FastAPI TestClient, SQLite in a temporary folder) for the SSM and NINK MPCs
and the PCC Jacobian controller. A target the model refuses as unreachable is counted, not
timed.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from fastapi.testclient import TestClient

from controllers.control import METHOD_KINDS
from hardware.dataset import Dataset
from server.app import create_app
from server.settings import Settings

API = "/api/v1"
TRIALS = 5
HEALTH_READS = 200


CONTROLLERS = ("ssm", "nnkm", "pcc")


def _finished(client: TestClient, job_id: int) -> dict:
    while True:
        job = client.get(f"{API}/jobs/{job_id}").json()
        if job["state"] in ("succeeded", "failed", "cancelled"):
            return job
        time.sleep(0.01)


def _wait(client: TestClient, job_id: int) -> dict:
    job = _finished(client, job_id)
    if job["state"] != "succeeded":
        raise RuntimeError(f"job {job_id} {job['state']}: {job['error']}")
    return job


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        settings = Settings(data_dir=Path(tmp), scene_enabled=False, bootstrap="off")
        with TestClient(create_app(settings), base_url="http://127.0.0.1") as client:
            r = client.post(f"{API}/datasets/collect", json={"trial_sizes": [150, 150, 150]})
            dataset_id = _wait(client, r.json()["id"])["result"]["dataset_id"]
            registry = client.app.state.console.registry
            folder = registry.artifact_path(registry.get_dataset(dataset_id))
            xy = Dataset.load(folder).states[:, :2]
            rng = np.random.default_rng(np.random.SeedSequence(0))
            targets = xy[rng.choice(len(xy), TRIALS, replace=False)]
            for controller in CONTROLLERS:
                r = client.post(f"{API}/models/train",
                                json={"dataset_id": dataset_id,
                                      "kind": METHOD_KINDS[controller], "activate": True})
                _wait(client, r.json()["id"])
                latencies, walls, refused = [], [], 0
                for x_mm, y_mm in targets:
                    started = time.perf_counter()
                    r = client.post(f"{API}/jobs", json={
                        "target": {"x_mm": float(x_mm), "y_mm": float(y_mm)},
                        "controller": controller})
                    if r.status_code != 202:
                        refused += 1
                        continue
                    job = _finished(client, r.json()["id"])
                    if job["state"] != "succeeded":
                        refused += 1
                        continue
                    walls.append(time.perf_counter() - started)
                    latencies.append(job["result"]["first_command_latency_s"])
                _report(controller, latencies, walls, refused)
            started = time.perf_counter()
            for _ in range(HEALTH_READS):
                client.get(f"{API}/health")
            health_ms = 1e3 * (time.perf_counter() - started) / HEALTH_READS
    print(f"GET /health: {health_ms:.1f} ms per read")


def _report(controller: str, latencies: list[float], walls: list[float], refused: int) -> None:
    if not latencies:
        print(f"{controller}: every target refused ({refused})")
        return
    print(f"{controller}: submit -> first command median "
          f"{1e3 * statistics.median(latencies):.0f} ms, max {1e3 * max(latencies):.0f} ms over "
          f"{len(latencies)} trials, {refused} refused (goal <= 100 ms); trial wall time "
          f"(20 steps + settle, simulated) median {statistics.median(walls):.2f} s")


if __name__ == "__main__":
    main()
