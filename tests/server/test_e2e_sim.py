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
PAPER_TRIALS = (500, 500, 500, 500, 586)
"""The paper's collection (section IV-B), what the console's bootstrap collects."""
WAIT_S = 300.0


def wait(client: TestClient, job_id: int) -> dict:
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        job = client.get(f"{API}/jobs/{job_id}").json()
        if job["state"] in ("succeeded", "failed", "cancelled"):
            return job
        time.sleep(0.05)
    raise AssertionError(f"job {job_id} did not finish: {job}")


def collect_and_train(client: TestClient, kind: str,
                      trial_sizes: tuple[int, ...] = (150, 150, 150), **options: object) -> int:
    """Collect `trial_sizes` samples on the bench and train a `kind` model on them; its id."""
    r = client.post(f"{API}/datasets/collect", json={"trial_sizes": list(trial_sizes)})
    dataset_id = wait(client, r.json()["id"])["result"]["dataset_id"]
    r = client.post(f"{API}/models/train", json={"dataset_id": dataset_id, "kind": kind,
                                                 **options})
    job = wait(client, r.json()["id"])
    assert job["state"] == "succeeded", job
    return job["result"]["model_id"]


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
        assert phases[0] == "initial" and "settle" in phases
        # the image at rest: the first plan, a hold, the image, the correction's horizon (and
        # the first plan again if the correction measured worse)
        assert phases.count("image") == 1 and "hold" in phases
        assert phases.count("move") in (20, 30)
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
        collect_and_train(client, "ssm", position_only=True)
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


@pytest.mark.slow
def test_phantom_target_t3_with_the_auto_offset_lands_within_3_mm(tmp_path):
    """Issue 12, with its own request (NNKM, "auto"): T3 lies beyond the bending workspace.
    The auto offset (Exp 2's intermediate-pose rule) makes it reachable for the API's check;
    the worker homes the stage, plans in the model's frame to the aim short of T3, moves the
    stage by the offset, scores the final pose against T3 itself and returns the stage home.

    The trial starts at rest, as on a fresh rig: on the ticked bench no time passes while
    the console is idle, so the collection's last pressures would still be in the chambers
    (and a plan from there is not the one an operator's first click gets)."""
    from controllers.phantom import load_phantom

    settings = Settings(data_dir=tmp_path, scene_enabled=False, bootstrap="off")
    with TestClient(create_app(settings), base_url=LOCAL_URL) as client:
        # the paper's protocol, on which the console's default model measured best: with
        # its 2 delay coordinates (13 inputs to the lift) 3 x 150 samples are too few
        # (docs/results.md: 8.4 mm off T3 here, 2.8 mm without delays)
        collect_and_train(client, "nink", PAPER_TRIALS, activate=True)
        t3 = next(t for t in load_phantom().targets if t.id == 3)
        console = client.app.state.console
        fixed = console.check_target(target_x_mm=t3.x_mm, target_y_mm=t3.y_mm,
                                     target_theta_deg=t3.theta_deg, controller="nnkm",
                                     model_id=None, stage_offset_mm=0.0)
        assert not fixed.reachable and "outside" in fixed.message
        auto = console.check_target(target_x_mm=t3.x_mm, target_y_mm=t3.y_mm,
                                    target_theta_deg=t3.theta_deg, controller="nnkm",
                                    model_id=None, stage_offset_mm=None)
        assert auto.reachable, auto.message
        assert 0.0 < auto.stage_offset_mm <= settings.limits.stage_max_mm
        with console.session.claim("test: rest"):  # zero targets since the collection
            console.session.wait_s(5.0)
            assert max(console.session.read_pressures_kpa()) < 1.0

        r = client.post(f"{API}/jobs", json={
            "target": {"x_mm": t3.x_mm, "y_mm": t3.y_mm, "theta_deg": t3.theta_deg},
            "controller": "nnkm", "stage_offset_mm": "auto"})
        assert r.status_code == 202, r.text
        job = wait(client, r.json()["id"])
        assert job["state"] == "succeeded", job
        trial = client.get(f"{API}/trials/{job['result']['trial_id']}").json()
        assert max(trial["samples"][0]["measured_kpa"]) < 1.0  # it started at rest
        assert trial["position_error_mm"] < 3.0, trial["final_pose"]
        assert trial["target"]["x_mm"] == pytest.approx(t3.x_mm)
        assert trial["stage_offset_mm"] == pytest.approx(auto.stage_offset_mm)
        stage = trial["provenance"]["stage"]
        assert stage["offset_auto"] is True and stage["start_mm"] == pytest.approx(0.0)
        moved = [s["stage_mm"] for s in trial["samples"] if s["phase"] == "settle"]
        assert moved[-1] == pytest.approx(auto.stage_offset_mm, abs=0.01)
        assert client.get(f"{API}/health").json()["stage_mm"] == pytest.approx(0.0, abs=0.01)
