"""The console's speed on the simulated bench: submit -> first command, trial time, API reads.

Goal: a submitted trial's first pressure command leaves within 1 s of the POST when the rig
is idle (planning included), and a health read answers in a few ms. Measured through the
real app (FastAPI TestClient, SQLite in a temporary folder, the SSM model and its MPC).
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from fastapi.testclient import TestClient

from hardware.dataset import Dataset
from server.app import create_app
from server.settings import Settings

API = "/api/v1"
TRIALS = 5
HEALTH_READS = 200


def _wait(client: TestClient, job_id: int) -> dict:
    while True:
        job = client.get(f"{API}/jobs/{job_id}").json()
        if job["state"] in ("succeeded", "failed", "cancelled"):
            if job["state"] != "succeeded":
                raise RuntimeError(f"job {job_id} {job['state']}: {job['error']}")
            return job
        time.sleep(0.01)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        settings = Settings(data_dir=Path(tmp), scene_enabled=False, bootstrap="off")
        with TestClient(create_app(settings)) as client:
            r = client.post(f"{API}/datasets/collect", json={"trial_sizes": [150, 150, 150]})
            dataset_id = _wait(client, r.json()["id"])["result"]["dataset_id"]
            r = client.post(f"{API}/models/train",
                            json={"dataset_id": dataset_id, "kind": "ssm", "activate": True})
            _wait(client, r.json()["id"])
            folder = client.app.state.console.registry.get_dataset(dataset_id).path
            xy = Dataset.load(folder).states[:, :2]
            rng = np.random.default_rng(np.random.SeedSequence(0))
            latencies, walls = [], []
            for index in rng.choice(len(xy), TRIALS, replace=False):
                started = time.perf_counter()
                r = client.post(f"{API}/jobs", json={
                    "target": {"x_mm": float(xy[index, 0]), "y_mm": float(xy[index, 1])},
                    "controller": "ssm"})
                job = _wait(client, r.json()["id"])
                walls.append(time.perf_counter() - started)
                latencies.append(job["result"]["first_command_latency_s"])
            started = time.perf_counter()
            for _ in range(HEALTH_READS):
                client.get(f"{API}/health")
            health_ms = 1e3 * (time.perf_counter() - started) / HEALTH_READS
    print(f"submit -> first command: median {1e3 * statistics.median(latencies):.0f} ms, "
          f"max {1e3 * max(latencies):.0f} ms over {TRIALS} trials (goal <= 1000 ms)")
    print(f"trial wall time (20 steps + settle, simulated): median "
          f"{statistics.median(walls):.2f} s")
    print(f"GET /health: {health_ms:.1f} ms per read")


if __name__ == "__main__":
    main()
