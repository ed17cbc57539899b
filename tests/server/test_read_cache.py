"""The read cache (server/api/read_cache.py): a repeated read is answered without the store,
and no write is ever followed by a stale answer: a new trial or job is in the next list, a
running trial's next sample in its next CSV and detail, a deleted model's trials lose its
id, the health check follows the rig and the latch."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import pytest
from server_fakes import Console, running_console
from sqlalchemy import event
from sqlalchemy.orm import Session

from server.db import jobs as job_store
from server.db import trials as trial_store
from server.db.generations import ANY
from server.db.tables import TrialRow
from server.settings import Settings

API = "/api/v1"


@contextmanager
def store_reads(console: Console, table: str) -> Iterator[list[str]]:
    """The statements the console sends the store that read `table`, while inside."""
    seen: list[str] = []

    def note(_conn, _cursor, statement: str, *_args) -> None:
        if f"FROM {table}" in statement:
            seen.append(statement)

    engine = console.state.db.engine
    event.listen(engine, "before_cursor_execute", note)
    try:
        yield seen
    finally:
        event.remove(engine, "before_cursor_execute", note)


def new_trial(s: Session) -> TrialRow:
    return trial_store.create_trial(
        s, job_id=None, experiment=None, controller="ssm", model_id=None, model_hash=None,
        target_x_mm=1.0, target_y_mm=2.0, target_theta_deg=None, imaging_budget=0,
        stage_offset_mm=0.0, steps=4, seed=None, plant_config_hash=None,
        software_version="test", operator="tester", provenance={})


def make_trial(console: Console, status: str = "running") -> int:
    """A trial written straight to the store, as the worker's recorder writes one."""
    with console.state.db.session() as s:
        row = new_trial(s)
        row.status = status
        return row.id


def add_sample(console: Console, trial_id: int, seq: int) -> None:
    with console.state.db.session() as s:
        trial_store.add_sample(s, trial_id, seq, time_s=0.1 * seq, phase="move",
                               stage_mm=0.0, commanded_kpa=[1.0, 2.0], measured_kpa=None)


def test_a_repeated_read_does_not_ask_the_store(console_app: Console) -> None:
    trial_id = make_trial(console_app)
    add_sample(console_app, trial_id, 0)
    urls = [f"{API}/trials?limit=20", f"{API}/trials/{trial_id}",
            f"{API}/trials/{trial_id}/samples.csv"]
    first = [console_app.client.get(u) for u in urls]
    with store_reads(console_app, "trials") as reads:
        again = [console_app.client.get(u) for u in urls]
    assert reads == []
    for a, b in zip(first, again, strict=True):
        assert (b.status_code, b.content, b.headers["content-type"]) == (
            a.status_code, a.content, a.headers["content-type"])


def test_a_new_trial_and_job_are_in_the_next_list(ready) -> None:
    console, _, _ = ready
    before = {u: console.client.get(u).json() for u in (f"{API}/trials?limit=20",
                                                        f"{API}/jobs?limit=20")}
    job = console.wait_job(console.submit())
    trials = console.client.get(f"{API}/trials?limit=20").json()
    jobs = console.client.get(f"{API}/jobs?limit=20").json()
    assert trials["total"] == before[f"{API}/trials?limit=20"]["total"] + 1
    assert trials["items"][0]["id"] == job["result"]["trial_id"]
    assert trials["items"][0]["status"] == "succeeded"
    assert jobs["items"][0]["id"] == job["id"] and jobs["items"][0]["state"] == "succeeded"


def test_a_running_trials_next_sample_is_in_its_next_answers(console_app: Console) -> None:
    trial_id = make_trial(console_app)
    other = make_trial(console_app, status="succeeded")
    csv_url, detail_url = f"{API}/trials/{trial_id}/samples.csv", f"{API}/trials/{trial_id}"
    for seq in range(3):
        for _ in range(2):  # the second read is a hit
            lines = console_app.client.get(csv_url).text.strip().split("\n")
            samples = console_app.client.get(detail_url).json()["samples"]
            assert len(lines) == 1 + seq and len(samples) == seq
        add_sample(console_app, trial_id, seq)
    # Another trial's samples leave this one's answers cached, and the reverse.
    console_app.client.get(f"{API}/trials/{other}")
    with store_reads(console_app, "trials") as reads:
        add_sample(console_app, trial_id, 3)
        console_app.client.get(f"{API}/trials/{other}")
    assert [r for r in reads if "INSERT" not in r] == []


def test_a_finished_trial_is_seen_and_leaves_the_others_cached(console_app: Console) -> None:
    trial_id, other = make_trial(console_app), make_trial(console_app)
    assert console_app.client.get(f"{API}/trials/{trial_id}").json()["status"] == "running"
    console_app.client.get(f"{API}/trials/{other}")
    with store_reads(console_app, "trials") as reads:
        with console_app.state.db.session() as s:
            trial_store.finish_trial(s, trial_id, status="failed", error="stopped")
        assert console_app.client.get(f"{API}/trials/{other}").json()["status"] == "running"
    assert [r for r in reads if r.lstrip().startswith("SELECT")
            and "trial_samples" not in r] == [reads[0]]  # the finish's own read of its row
    assert console_app.client.get(f"{API}/trials/{trial_id}").json()["status"] == "failed"
    listed = console_app.client.get(f"{API}/trials?status=failed").json()["items"]
    assert [t["id"] for t in listed] == [trial_id]


def test_a_jobs_progress_is_seen_and_leaves_other_jobs_cached(ready) -> None:
    console, _, _ = ready
    first, second = (console.wait_job(console.submit())["id"] for _ in range(2))
    assert console.client.get(f"{API}/jobs/{first}").json()["message"] != "halfway"
    console.client.get(f"{API}/jobs/{second}")
    with store_reads(console, "jobs") as reads:
        with console.state.db.session() as s:
            job_store.update_job(s, first, progress=0.5, message="halfway")
        assert console.client.get(f"{API}/jobs/{second}").json()["id"] == second
    assert len([r for r in reads if r.lstrip().startswith("SELECT")]) == 1  # the update's
    assert console.client.get(f"{API}/jobs/{first}").json()["message"] == "halfway"
    listed = console.client.get(f"{API}/jobs?limit=20").json()["items"]
    assert {j["id"]: j["message"] for j in listed}[first] == "halfway"


def test_a_write_that_rolls_back_keeps_the_cache(console_app: Console) -> None:
    db = console_app.state.db
    before = db.generations.token(("trials", "jobs", ANY))
    with pytest.raises(RuntimeError), db.session() as s:
        new_trial(s)  # flushed, never committed
        raise RuntimeError("abandoned")
    assert db.generations.token(("trials", "jobs", ANY)) == before
    make_trial(console_app)
    assert db.generations.token(("trials", "jobs", ANY)) != before


def test_deleting_a_model_clears_it_from_its_cached_trials(ready) -> None:
    console, dataset_id, model_id = ready
    trial_id = console.wait_job(console.submit())["result"]["trial_id"]
    assert console.client.get(f"{API}/trials/{trial_id}").json()["model_id"] == model_id
    spare = console.train(dataset_id, activate=True)  # the deleted one is no longer active
    assert spare != model_id
    r = console.client.delete(f"{API}/models/{model_id}", headers=console.headers)
    assert r.status_code in (200, 204), r.text
    assert console.client.get(f"{API}/trials/{trial_id}").json()["model_id"] is None
    assert console.client.get(f"{API}/trials?limit=20").json()["items"][0]["model_id"] is None


def test_health_follows_the_rig_and_the_latch(console_app: Console) -> None:
    worker = console_app.state.worker
    worker.snapshot.update(stage_mm=12.5)
    assert console_app.client.get(f"{API}/health").json()["stage_mm"] == 12.5
    worker.snapshot.update(stage_mm=-3.0)
    assert console_app.client.get(f"{API}/health").json()["stage_mm"] == -3.0
    assert console_app.post(f"{API}/estop").status_code == 200
    assert console_app.client.get(f"{API}/health").json()["estop_latched"] is True
    assert console_app.post(f"{API}/estop/reset").status_code == 200
    assert console_app.client.get(f"{API}/health").json()["estop_latched"] is False


@pytest.mark.parametrize(("url", "setting", "enabled"), [
    ("sqlite:////tmp/x/console.db", None, True),
    ("postgresql+psycopg://u@localhost/db", None, False),
    ("postgresql+psycopg://u@localhost/db", True, True),
    ("sqlite:////tmp/x/console.db", False, False),
])
def test_the_cache_is_on_only_for_a_store_this_console_alone_writes(
        tmp_path, url: str, setting: bool | None, enabled: bool) -> None:
    settings = Settings(data_dir=tmp_path, database_url=url, read_cache=setting)
    assert settings.read_cache_enabled is enabled


def test_a_kept_answer_carries_each_origins_own_cors_headers(tmp_path) -> None:
    origins = ("http://dash-a.lab:8080", "http://dash-b.lab:8080")
    with running_console(tmp_path, cors_origins=origins) as console:
        for origin in (*origins, *origins):
            r = console.client.get(f"{API}/jobs?limit=20", headers={"Origin": origin})
            assert r.headers["access-control-allow-origin"] == origin
        assert "access-control-allow-origin" not in console.client.get(
            f"{API}/jobs?limit=20").headers
