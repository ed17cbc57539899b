"""End to end on the real simulated bench and a real controller: collect, train, run a trial.

Skipped only where a module this needs is absent from the build (never on a failure).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from fastapi.testclient import TestClient
from server_fakes import LOCAL_URL

pytest.importorskip("hardware.plant")
pytest.importorskip("controllers.control")
pytest.importorskip("controllers.training")
pytest.importorskip("controllers.models.artifact")

from hardware.dataset import Dataset  # noqa: E402
from server.app import create_app  # noqa: E402
from server.settings import Settings  # noqa: E402

API = "/api/v1"
WAIT_S = 300.0


def wait(client: TestClient, job_id: int) -> dict:
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        job = client.get(f"{API}/jobs/{job_id}").json()
        if job["state"] in ("succeeded", "failed", "cancelled"):
            return job
        time.sleep(0.05)
    raise AssertionError(f"job {job_id} did not finish: {job}")


def test_a_trial_on_the_simulated_bench_lands_in_the_store(tmp_path):
    settings = Settings(data_dir=tmp_path, scene_enabled=False, bootstrap="off",
                        trial_steps=10, stream_interval_s=0.2)
    with TestClient(create_app(settings), base_url=LOCAL_URL) as client:
        r = client.post(f"{API}/datasets/collect",
                        json={"trial_sizes": [150, 150, 150], "seed": 0})
        collected = wait(client, r.json()["id"])
        assert collected["state"] == "succeeded", collected
        dataset_id = collected["result"]["dataset_id"]
        r = client.post(f"{API}/models/train",
                        json={"dataset_id": dataset_id, "kind": "ssm", "activate": True})
        trained = wait(client, r.json()["id"])
        assert trained["state"] == "succeeded", trained

        # Aim at a pose the bench really reached: the sample nearest the data's centre.
        registry = client.app.state.console.registry
        folder = registry.artifact_path(registry.get_dataset(dataset_id))
        xy = Dataset.load(folder).states[:, :2]
        x_mm, y_mm = xy[np.argmin(np.linalg.norm(xy - xy.mean(axis=0), axis=1))]
        r = client.post(f"{API}/jobs", json={
            "target": {"x_mm": float(x_mm), "y_mm": float(y_mm)}, "controller": "ssm",
            "imaging_budget": 1})
        assert r.status_code == 202, r.text
        job = wait(client, r.json()["id"])
        assert job["state"] == "succeeded", job

        trial = client.get(f"{API}/trials/{job['result']['trial_id']}").json()
        assert trial["status"] == "succeeded" and trial["controller"] == "ssm"
        phases = [s["phase"] for s in trial["samples"]]
        assert phases[0] == "initial" and phases.count("move") == 10 and "settle" in phases
        assert trial["final_pose"] == trial["samples"][-1]["measured_pose"]
        assert np.isfinite(trial["position_error_mm"]) and trial["position_error_mm"] < 20.0
        assert trial["plant_config_hash"] and trial["provenance"]["rig"]
        health = client.get(f"{API}/health").json()
        assert health["connected"] and health["active_job_id"] is None
        scene = client.app.state.console.latest_state()
        assert scene.backbone_mm is not None and scene.backbone_mm.shape[1] == 2


def test_exp1_runs_as_a_job_and_its_table_matches_the_report(tmp_path):
    pytest.importorskip("controllers.experiments")
    settings = Settings(data_dir=tmp_path, scene_enabled=False, bootstrap="off")
    with TestClient(create_app(settings), base_url=LOCAL_URL) as client:
        r = client.post(f"{API}/datasets/collect", json={"trial_sizes": [150, 150, 150]})
        dataset_id = wait(client, r.json()["id"])["result"]["dataset_id"]
        r = client.post(f"{API}/models/train", json={"dataset_id": dataset_id, "kind": "ssm",
                                                     "position_only": True})
        assert wait(client, r.json()["id"])["state"] == "succeeded"
        r = client.post(f"{API}/experiments", json={"experiment": "exp1",
                                                    "controllers": ["ssm"]})
        assert r.status_code == 202, r.text
        job = wait(client, r.json()["id"])
        assert job["state"] == "succeeded", job
        trials = client.get(f"{API}/trials", params={"experiment": "exp1"}).json()
        assert trials["total"] == len(job["result"]["trial_ids"]) == 6
        for item in trials["items"]:  # every sample of every attempt, stored as it came
            trial = client.get(f"{API}/trials/{item['id']}").json()
            phases = [s["phase"] for s in trial["samples"]]
            assert phases[0] == "initial" and "move" in phases and phases[-1] == "settle"
            assert trial["final_pose"] == trial["samples"][-1]["measured_pose"]
            assert trial["initial_pose"] == trial["samples"][0]["measured_pose"]
        (row,) = client.get(f"{API}/summary/table1").json()
        report = (tmp_path / "experiments" / f"exp1-job{job['id']}" / "report.md").read_text()
        assert f"| ssm | 6 | {row['avg_mm']:.2f} | {row['std_mm']:.2f} |" in report
