"""The REST API on a fake rig: every endpoint's success and its errors (never a 500).

The tests that write or query the store (catalog, trials with their samples, filters, sorts
with NULLs, the CSV export, summaries, experiments, crash recovery) run on SQLite and on
PostgreSQL (BOTH_STORES); validation, streams and the scene run on SQLite only.
"""

from __future__ import annotations

import csv
import io
import math
import socket
import threading
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from functools import partial
from pathlib import Path
from types import SimpleNamespace

import pytest
from server_fakes import BOTH_STORES, FakeTarget, running_console

from controllers.experiments import AttemptStart
from controllers.metrics_tables import table1_row
from hardware.dataset import CSV_NAME
from server.db import trials as trial_store
from server.jobs import ExperimentSpec

API = "/api/v1"


def inside(console) -> dict:
    """A target at the centroid of the workspace hull (reachable)."""
    polygon = console.state.workspace_outline(None)[:-1]
    x, y = polygon.mean(axis=0)
    return {"x_mm": float(x), "y_mm": float(y)}


def run_trial(console, **body) -> dict:
    body = {"target": inside(console), "controller": "ssm", **body}
    r = console.post(f"{API}/jobs", json=body)
    assert r.status_code == 202, r.text
    job = console.wait_job(r.json()["id"])
    assert job["state"] == "succeeded", job
    return job


def test_health_reports_the_rig_and_no_job(console_app):
    body = console_app.client.get(f"{API}/health").json()
    assert body["connected"] is True
    assert body["pressures_kpa"] == [0.0, 0.0]
    assert body["active_job_id"] is None and body["queued_jobs"] == 0
    assert body["estop_latched"] is False and body["token_required"] is False


def test_openapi_docs_and_dashboard_redirect(console_app):
    client = console_app.client
    paths = client.get(f"{API}/openapi.json").json()["paths"]
    assert {f"{API}/jobs", f"{API}/trials/{{trial_id}}", f"{API}/stream"} <= set(paths)
    assert client.get("/api/docs").status_code == 200
    r = client.get("/", follow_redirects=False)
    assert r.status_code == 307 and r.headers["location"] == "/dashboard/"


def test_dashboard_is_served_from_the_static_folder(tmp_path):
    static = tmp_path / "static"
    static.mkdir()
    (static / "index.html").write_text("<h1>trials</h1>")
    with running_console(tmp_path, static_dir=static) as console:
        r = console.client.get("/dashboard/")
        assert r.status_code == 200 and "trials" in r.text


@BOTH_STORES
def test_collect_train_list_and_show(ready):
    console, dataset_id, model_id = ready
    client = console.client
    datasets = client.get(f"{API}/datasets").json()
    assert [d["id"] for d in datasets] == [dataset_id]
    assert datasets[0]["n_samples"] == 60 and datasets[0]["n_trials"] == 2
    assert datasets[0]["plant_config_hash"] == "f" * 64
    assert client.get(f"{API}/datasets/{dataset_id}").json()["name"] == datasets[0]["name"]
    models = client.get(f"{API}/models").json()
    assert [(m["id"], m["kind"], m["is_active"]) for m in models] == [(model_id, "ssm", True)]
    detail = client.get(f"{API}/models/{model_id}").json()
    assert detail["metrics"]["rmse_mm"] == 0.25
    assert detail["manifest"]["kind"] == "ssm" and len(detail["model_hash"]) == 64
    assert client.get(f"{API}/models", params={"kind": "nink"}).json() == []
    controllers = {c["name"]: c for c in client.get(f"{API}/controllers").json()}
    assert set(controllers) == {"nnkm", "lnkm", "mbkm", "ssm", "pcc"}
    assert controllers["ssm"]["active_model_id"] == model_id
    assert controllers["nnkm"]["active_model_id"] is None


@BOTH_STORES
def test_missing_things_are_404_with_a_reason(console_app):
    client = console_app.client
    for url in ("datasets/9", "models/9", "jobs/9", "trials/9", "trials/9/samples.csv"):
        r = client.get(f"{API}/{url}")
        assert r.status_code == 404, url
        assert r.json()["error"] == "NotFoundError" and "9" in r.json()["detail"]
    r = console_app.post(f"{API}/models/train", json={"dataset_id": 9, "kind": "ssm"})
    assert r.status_code == 404 and "dataset" in r.json()["detail"]


@BOTH_STORES
def test_import_csv_and_its_errors(ready, tmp_path):
    console, dataset_id, _ = ready
    registry = console.state.registry
    folder = registry.artifact_path(registry.get_dataset(dataset_id))
    data = (Path(folder) / CSV_NAME).read_bytes()
    r = console.post(f"{API}/datasets/import", params={"name": "lab-2024"}, content=data,
                     headers={"Content-Type": "text/csv"})
    assert r.status_code == 201, r.text
    assert r.json()["source"] == "imported" and r.json()["n_samples"] == 60
    again = console.post(f"{API}/datasets/import", params={"name": "lab-2024"}, content=data)
    assert again.status_code == 409 and "exists" in again.json()["detail"]
    bad = console.post(f"{API}/datasets/import", params={"name": "bad"},
                       content=b"trial,p1_cmd_kpa,p2_cmd_kpa,x_mm,y_mm,theta_deg\n0,1,2,x,4,5\n")
    assert bad.status_code == 422 and "not a number" in bad.json()["detail"]
    empty = console.post(f"{API}/datasets/import", params={"name": "empty"}, content=b"")
    assert empty.status_code == 422 and "empty" in empty.json()["detail"]


@BOTH_STORES
def test_activate_and_delete_models(ready):
    console, dataset_id, first = ready
    second = console.train(dataset_id, activate=False)
    client = console.client
    assert client.get(f"{API}/models/{second}").json()["is_active"] is False
    r = console.post(f"{API}/models/{second}/activate")
    assert r.status_code == 200 and r.json()["is_active"] is True
    assert client.get(f"{API}/models/{first}").json()["is_active"] is False
    registry = console.state.registry
    folder = registry.artifact_path(registry.get_model(first))
    assert client.delete(f"{API}/models/{first}").status_code == 204
    assert not folder.exists()
    assert client.get(f"{API}/models/{first}").status_code == 404
    assert client.delete(f"{API}/models/{first}").status_code == 404


@BOTH_STORES
def test_a_trial_end_to_end_is_stored_with_its_samples(ready):
    console, _, model_id = ready
    job = run_trial(console, imaging_budget=1)
    trial_id = job["result"]["trial_id"]
    trial = console.client.get(f"{API}/trials/{trial_id}").json()
    assert trial["status"] == "succeeded" and trial["model_id"] == model_id
    assert 0.0 < job["result"]["first_command_latency_s"] < 15.0
    assert trial["job_id"] == job["id"] and trial["steps"] == 4
    assert len(trial["samples"]) == 4 + 2  # initial image, 4 steps, final image
    assert [s["seq"] for s in trial["samples"]] == list(range(6))
    assert trial["samples"][1]["predicted_pose"]["theta_deg"] is None  # not NaN
    assert trial["samples"][0]["commanded_kpa"] == []  # nothing commanded before the image
    assert trial["samples"][-1]["measured_pose"] == trial["final_pose"]
    final = trial["final_pose"]
    expected = math.hypot(final["x_mm"] - trial["target"]["x_mm"],
                          final["y_mm"] - trial["target"]["y_mm"])
    assert trial["position_error_mm"] == pytest.approx(expected)
    assert trial["images_used"] == 1 and trial["provenance"]["rig"]["backend"] == "fake"
    rows = list(csv.DictReader(io.StringIO(
        console.client.get(f"{API}/trials/{trial_id}/samples.csv").text)))
    assert len(rows) == 6 and float(rows[2]["p2_cmd_kpa"]) == trial["samples"][2][
        "commanded_kpa"][1]
    assert console.state.last_trial_result().trial_id == trial_id


@BOTH_STORES
def test_trial_filters_paging_and_export(ready):
    console, _, model_id = ready
    for _ in range(3):
        run_trial(console)
    client = console.client
    page = client.get(f"{API}/trials", params={"limit": 2, "offset": 1}).json()
    assert page["total"] == 3 and len(page["items"]) == 2
    assert page["items"][0]["id"] > page["items"][1]["id"]  # newest first
    for params, total in (({"controller": "ssm"}, 3), ({"controller": "pcc"}, 0),
                          ({"status": "succeeded"}, 3), ({"status": "failed"}, 0),
                          ({"model_id": model_id}, 3), ({"experiment": "exp1"}, 0)):
        assert client.get(f"{API}/trials", params=params).json()["total"] == total, params
    later = (datetime.now(UTC) + timedelta(hours=1)).isoformat()
    assert client.get(f"{API}/trials", params={"since": later}).json()["total"] == 0
    assert client.get(f"{API}/trials", params={"until": later}).json()["total"] == 3
    exported = list(csv.DictReader(io.StringIO(
        client.get(f"{API}/trials/export.csv", params={"controller": "ssm"}).text)))
    assert len(exported) == 3 and {r["status"] for r in exported} == {"succeeded"}
    assert client.get(f"{API}/trials", params={"limit": 0}).status_code == 422


@BOTH_STORES
def test_trials_sort_by_a_field_with_nulls_last_across_pages_and_in_the_export(ready):
    console, _, _ = ready
    centre = inside(console)
    for dy_mm in (4.0, -1.0, 2.0):  # the toy plant's x error grows with |y|
        run_trial(console, target={**centre, "y_mm": centre["y_mm"] + dy_mm})
    r = console.post(f"{API}/jobs", json={"target": {**centre, "theta_deg": 85.0},
                                          "controller": "ssm"})
    assert console.wait_job(r.json()["id"])["state"] == "failed"  # no error: sorts last
    client = console.client

    def listed(sort: str, **params) -> list[dict]:
        r = client.get(f"{API}/trials", params={"sort": sort, **params})
        assert r.status_code == 200, r.text
        return r.json()["items"]

    by_error = listed("position_error_mm")
    errors = [t["position_error_mm"] for t in by_error]
    assert errors[-1] is None and errors[:3] == sorted(errors[:3]) and len(set(errors)) == 4
    worst_first = [t["position_error_mm"] for t in listed("-position_error_mm")]
    assert worst_first == [*sorted(errors[:3], reverse=True), None]
    pages = [t["id"] for k in range(4) for t in listed("position_error_mm", limit=1, offset=k)]
    assert pages == [t["id"] for t in by_error]
    ids = [t["id"] for t in listed("id")]
    assert ids == sorted(ids) and [t["id"] for t in listed("-id")] == ids[::-1]
    assert [t["id"] for t in client.get(f"{API}/trials").json()["items"]] == ids[::-1]
    assert [t["status"] for t in listed("status")] == ["failed", *["succeeded"] * 3]
    exported = list(csv.DictReader(io.StringIO(client.get(
        f"{API}/trials/export.csv", params={"sort": "-position_error_mm"}).text)))
    assert [int(row["id"]) for row in exported] == [t["id"] for t in by_error[2::-1]] + [
        by_error[3]["id"]]
    for bad in ("bogus", "--id", "-provenance"):
        for url in (f"{API}/trials", f"{API}/trials/export.csv"):
            r = client.get(url, params={"sort": bad})
            assert r.status_code == 422 and bad.lstrip("-") in r.json()["detail"], (url, r.text)


@pytest.mark.parametrize("body, reason", [
    ({"target": {"x_mm": "nan", "y_mm": 0.0}}, "target.x_mm"),
    ({"controller": "magic"}, "controller"),
    ({"imaging_budget": -1}, "imaging_budget"),
    ({"surprise": 1}, "surprise"),
])
def test_bad_job_requests_are_422_with_the_field(ready, body, reason):
    console, _, _ = ready
    r = console.post(f"{API}/jobs", json={"target": inside(console), "controller": "ssm",
                                          **body})
    assert r.status_code == 422 and reason in r.json()["detail"], r.text


def test_nan_in_raw_json_is_refused(ready):
    console, _, _ = ready
    r = console.post(f"{API}/jobs", content=b'{"target": {"x_mm": NaN, "y_mm": 0}, '
                     b'"controller": "ssm"}', headers={"Content-Type": "application/json"})
    assert r.status_code == 422 and "x_mm" in r.json()["detail"]


def test_unreachable_target_is_422_with_the_nearest_point(ready):
    console, _, _ = ready
    r = console.post(f"{API}/jobs", json={"target": {"x_mm": 58.0, "y_mm": 200.0},
                                          "controller": "ssm"})
    assert r.status_code == 422
    body = r.json()
    assert body["error"] == "UnreachableTargetError" and "outside" in body["detail"]
    assert len(body["nearest"]) == 2 and body["nearest"][1] < 200.0
    assert console.client.get(f"{API}/jobs").json()["total"] == 2  # collect + train only


def test_stage_offset_moves_the_workspace(ready):
    console, _, _ = ready
    target = inside(console)
    shifted = {"x_mm": target["x_mm"] + 20.0, "y_mm": target["y_mm"]}
    r = console.post(f"{API}/jobs", json={"target": shifted, "controller": "ssm"})
    assert r.status_code == 422
    run_trial(console, target=shifted, stage_offset_mm=20.0)


@BOTH_STORES
def test_unknown_model_and_wrong_kind(ready):
    console, _, model_id = ready
    r = console.post(f"{API}/jobs", json={"target": inside(console), "controller": "ssm",
                                          "model_id": 999})
    assert r.status_code == 404 and "999" in r.json()["detail"]
    r = console.post(f"{API}/jobs", json={"target": inside(console), "controller": "nnkm",
                                          "model_id": model_id})
    assert r.status_code == 422 and "nink" in r.json()["detail"]
    r = console.post(f"{API}/jobs", json={"target": inside(console), "controller": "pcc"})
    assert r.status_code == 404 and "no active pcc model" in r.json()["detail"]


@BOTH_STORES
def test_a_failure_inside_the_controller_fails_the_job_with_its_reason(ready):
    console, _, _ = ready
    target = {**inside(console), "theta_deg": 85.0}  # the fake runner cannot turn that far
    r = console.post(f"{API}/jobs", json={"target": target, "controller": "ssm"})
    job = console.wait_job(r.json()["id"])
    assert job["state"] == "failed" and "UnreachableTargetError" in job["error"]
    trial = console.client.get(f"{API}/trials").json()["items"][0]
    assert trial["status"] == "failed" and "heading" in trial["error"]


@BOTH_STORES
def test_summary_tables_match_the_shared_aggregates(ready):
    console, _, _ = ready
    errors = [run_trial(console)["result"]["position_error_mm"] for _ in range(2)]
    rows = console.client.get(f"{API}/summary/table1", params={"experiment": ""}).json()
    expected = table1_row("ssm", errors)
    assert rows == [{**expected.__dict__}]
    assert console.client.get(f"{API}/summary/table1").json() == []  # no exp1 trials
    t2 = console.client.get(f"{API}/summary/table2", params={"experiment": ""}).json()
    assert t2[0]["orientation_avg_deg"] is None and t2[0]["mean_time_s"] == 2.0


def test_experiments_are_503_without_a_runner(ready):
    console, _, _ = ready
    r = console.post(f"{API}/experiments", json={"experiment": "exp1"})
    assert r.status_code == 503 and "no exp1 runner" in r.json()["detail"]
    bad = console.post(f"{API}/experiments", json={"experiment": "exp3"})
    assert bad.status_code == 422


@dataclass
class FakeAttempt:
    method: str
    target: FakeTarget
    target_id: int
    attempt: int
    status: str
    imaging_budget: int
    result: object
    extra: dict = field(default_factory=dict)


@BOTH_STORES
def test_an_experiment_runs_as_one_job_of_labelled_trials_stored_as_they_run(tmp_path,
                                                                            database_url):
    calls = []
    # After each sample: (trial, its status, its samples in the store, the scene's plan path).
    stored: list[tuple[int, str, int, int]] = []

    def store_after(on_sample):
        def record(start, sample):
            on_sample(start, sample)
            with console.state.db.session() as s:
                (row,), _ = trial_store.list_trials(s, trial_store.TrialFilter(), 0, 1)
                n_samples = len(trial_store.get_trial(s, row.id, True).samples)
            path = console.state.worker.active.predicted_states
            stored.append((row.id, row.status, n_samples, len(path)))
        return record

    def fake_exp1(session, controllers, out_dir, seed, on_attempt, on_sample):
        calls.append((sorted(controllers), seed))
        for method, controller in controllers.items():
            for i in (1, 2):
                target = FakeTarget(**inside(console))
                start = AttemptStart("exp1", method, i, 1, target, 0, 3, stage_offset_mm=12.5)
                result = console.fakes.run_trial(
                    session, controller, target, 3,
                    on_sample=partial(store_after(on_sample), start))
                on_attempt(FakeAttempt(method, target, i, 1, "ok", 0, result, {"seed": 7}))
        return SimpleNamespace(files={"report": out_dir / "report.md"})

    def failing_exp2(session, controllers, out_dir, seed, on_attempt, on_sample):
        (method, controller), = controllers.items()
        out_dir.mkdir(parents=True)
        (out_dir / "attempts.csv").write_text("half a report\n")
        target = FakeTarget(**inside(console), theta_deg=10.0)
        start = AttemptStart("exp2", method, 1, 1, target, 0, 3)

        def stop_at_the_second(sample):
            on_sample(start, sample)
            if sample.phase == "execute":
                console.state.estop()  # the operator presses the e-stop mid-attempt

        console.fakes.run_trial(session, controller, target, 3, on_sample=stop_at_the_second)

    experiments = {"exp1": ExperimentSpec(("x_mm", "y_mm"), 2, fake_exp1),
                   "exp2": ExperimentSpec(("x_mm", "y_mm", "theta_deg"), 1, failing_exp2)}
    with running_console(tmp_path, experiments=experiments,
                         database_url=database_url) as console:
        dataset_id = console.collect()
        console.train(dataset_id)  # full pose: not for Exp 1
        r = console.post(f"{API}/experiments", json={"experiment": "exp1",
                                                     "controllers": ["ssm"]})
        assert r.status_code == 404 and "position_only" in r.json()["detail"]
        r = console.post(f"{API}/models/train", json={"dataset_id": dataset_id, "kind": "ssm",
                                                      "position_only": True})
        assert console.wait_job(r.json()["id"])["state"] == "succeeded"
        r = console.post(f"{API}/experiments",
                         json={"experiment": "exp1", "controllers": ["ssm"], "seed": 3})
        assert r.status_code == 202
        job = console.wait_job(r.json()["id"])
        assert job["state"] == "succeeded", job
        assert calls == [(["ssm"], 3)]
        first, second = job["result"]["trial_ids"]
        # Each sample is in the store as it is taken, and each attempt starts a fresh path
        # (the fake plans: nothing predicted at the images, one state per step).
        assert stored == [(trial, "running", k, path) for trial in (first, second)
                          for k, path in zip(range(1, 6), (0, 1, 2, 3, 3), strict=True)]
        assert job["result"]["files"]["report"].endswith("report.md")
        trials = console.client.get(f"{API}/trials", params={"experiment": "exp1"}).json()
        assert [t["id"] for t in trials["items"]] == [second, first]
        detail = console.client.get(f"{API}/trials/{first}").json()
        assert detail["model_id"] == 2 and len(detail["samples"]) == 3 + 2
        assert detail["status"] == "succeeded" and detail["steps"] == 3
        assert detail["provenance"]["attempt"] == {"target_id": 1, "attempt": 1,
                                                   "status": "ok", "seed": 7}
        assert detail["stage_offset_mm"] == 12.5
        table = console.client.get(f"{API}/summary/table1").json()
        assert [row["controller"] for row in table] == ["ssm"]

        r = console.post(f"{API}/experiments", json={"experiment": "exp2",
                                                     "controllers": ["ssm"]})
        assert console.wait_job(r.json()["id"])["state"] == "cancelled"
        experiments_dir = console.state.registry.data_dir / "experiments"
        assert not (experiments_dir / f"exp2-job{r.json()['id']}").exists()  # no half report
        (stopped,) = console.client.get(f"{API}/trials",
                                        params={"experiment": "exp2"}).json()["items"]
        assert stopped["status"] == "cancelled" and "e-stop" in stopped["error"]
        detail = console.client.get(f"{API}/trials/{stopped['id']}").json()
        assert [x["phase"] for x in detail["samples"]] == ["initial", "execute"]


def test_stream_sends_state_and_job_events(ready):
    console, _, _ = ready
    with console.client.stream("GET", f"{API}/stream", params={"max_events": 2}) as r:
        assert r.headers["content-type"].startswith("text/event-stream")
        text = r.read().decode()
    assert text.count("event: state") == 2 and '"connected": true' in text
    assert console.client.get(f"{API}/stream", params={"max_events": 0}).status_code == 422


@BOTH_STORES
def test_restart_marks_what_a_crash_left_open_interrupted_and_keeps_its_samples(tmp_path,
                                                                              database_url):
    """What a kill -9 leaves behind: a running job with a running trial and its samples,
    and a queued job. The next start marks them interrupted; nothing recorded is lost."""
    from server.db import jobs as job_store

    with running_console(tmp_path, database_url=database_url) as console:
        dataset_id = console.collect()
        with console.state.db.session() as s:
            running = job_store.create_job(s, "trial", {"model_id": None}, "ghost").id
            job_store.mark_running(s, running)
            queued = job_store.create_job(s, "trial", {"model_id": None}, "ghost").id
            trial = trial_store.create_trial(
                s, job_id=running, controller="ssm", target_x_mm=60.0, target_y_mm=0.0,
                imaging_budget=0, stage_offset_mm=0.0, steps=4, software_version="0",
                operator="ghost", provenance={}).id
            trial_store.add_sample(s, trial, 0, time_s=0.0, phase="initial", commanded_kpa=[])
    with running_console(tmp_path, database_url=database_url) as console:
        client = console.client
        assert [d["id"] for d in client.get(f"{API}/datasets").json()] == [dataset_id]
        jobs = {j: client.get(f"{API}/jobs/{j}").json() for j in (running, queued)}
        assert {j["state"] for j in jobs.values()} == {"interrupted"}
        assert "while the job ran" in jobs[running]["error"]
        assert "before the job started" in jobs[queued]["error"]
        detail = client.get(f"{API}/trials/{trial}").json()
        assert detail["status"] == "interrupted" and len(detail["samples"]) == 1
        listed = client.get(f"{API}/jobs", params={"state": "interrupted"}).json()
        assert listed["total"] == 2
        assert client.get(f"{API}/trials", params={"status": "interrupted"}).json()[
            "total"] == 1


def test_the_scene_starts_with_the_app_on_loopback(tmp_path):
    with running_console(tmp_path, scene_enabled=True, viser_port=0) as console:
        url = console.client.get(f"{API}/health").json()["scene_url"]
        assert url.startswith("http://127.0.0.1:")
        port = int(url.rsplit(":", 1)[1].strip("/"))
        socket.create_connection(("127.0.0.1", port), timeout=5).close()
    with pytest.raises(OSError):  # the lifespan's teardown stopped it
        socket.create_connection(("127.0.0.1", port), timeout=5).close()


def test_stream_carries_job_progress_and_samples_as_they_happen(ready):
    console, _, _ = ready
    body = {"target": inside(console), "controller": "ssm"}
    seen: list[str] = []
    with console.client.stream("GET", f"{API}/stream", params={"max_events": 400}) as r:
        lines = r.iter_lines()
        assert next(lines) == "event: state"
        submitter = threading.Thread(target=console.post, args=(f"{API}/jobs",),
                                     kwargs={"json": body})
        submitter.start()
        for line in lines:
            if line.startswith("event: "):
                seen.append(line.removeprefix("event: "))
            if line.startswith("data: ") and '"state": "succeeded"' in line:
                break
        submitter.join()
    assert {"job", "sample", "trial"} <= set(seen)
    assert seen.index("sample") < len(seen) - 1 - seen[::-1].index("trial")


def test_the_summary_counts_every_interactive_trial(ready):
    console, _, model_id = ready
    errors = [run_trial(console)["result"]["position_error_mm"] for _ in range(2)]
    r = console.post(f"{API}/jobs", json={"target": {**inside(console), "theta_deg": 85.0},
                                          "controller": "ssm"})
    assert console.wait_job(r.json()["id"])["state"] == "failed"
    assert console.client.get(f"{API}/summary/table1").json() == []  # no exp1 trials
    (row,) = console.client.get(f"{API}/summary/interactive").json()
    assert (row["controller"], row["model_id"], row["model_name"]) == ("ssm", model_id,
                                                                        "ssm-d1-s0")
    assert (row["n_trials"], row["n_succeeded"], row["n_failed"], row["n_cancelled"]) == \
        (3, 2, 1, 0)
    assert row["success_rate_pct"] == pytest.approx(200.0 / 3)
    assert row["avg_mm"] == pytest.approx(sum(errors) / 2)
    assert row["max_mm"] == pytest.approx(max(errors))
