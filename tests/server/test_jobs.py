"""Queueing, cancel and the e-stop latch, with a trial held mid-way on the fake rig."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest
from server_fakes import WAIT_S, FakeToolkit, running_console

API = "/api/v1"


@pytest.fixture
def held(tmp_path: Path):
    """A console whose trials stop at step 2 until `fakes.hold` is set."""
    fakes = FakeToolkit(hold=threading.Event(), hold_at=2)
    with running_console(tmp_path, fakes=fakes, max_queued_jobs=2) as console:
        console.train(console.collect())
        fakes.hold.set()  # collection and training are done; now hold the trials
        fakes.hold = threading.Event()
        yield console


def target(console) -> dict:
    x, y = console.state.workspace_outline(None)[:-1].mean(axis=0)
    return {"target": {"x_mm": float(x), "y_mm": float(y)}, "controller": "ssm"}


def submit(console) -> int:
    r = console.post(f"{API}/jobs", json=target(console))
    assert r.status_code == 202, r.text
    return r.json()["id"]


def start_held(console) -> int:
    console.fakes.reached.clear()
    job_id = submit(console)
    assert console.fakes.reached.wait(WAIT_S), "the trial never reached its hold"
    return job_id


def test_a_second_job_queues_behind_the_first(held):
    first = start_held(held)
    second = submit(held)
    health = held.client.get(f"{API}/health").json()
    assert health["active_job_id"] == first and health["queued_jobs"] == 1
    assert held.client.get(f"{API}/jobs/{second}").json()["state"] == "queued"
    assert held.client.get(f"{API}/jobs", params={"state": "running"}).json()["total"] == 1
    scene_job = held.state.latest_state().active_job
    assert scene_job.job_id == first and scene_job.predicted_states.shape == (1, 2)
    held.fakes.hold.set()
    a, b = held.wait_job(first), held.wait_job(second)
    assert a["state"] == b["state"] == "succeeded"
    assert b["started_at"] >= a["finished_at"]  # never beside it


def test_a_full_queue_answers_busy(held):
    start_held(held)
    submit(held)
    submit(held)
    r = held.post(f"{API}/jobs", json=target(held))
    assert r.status_code == 409 and r.json()["error"] == "RigBusyError"
    assert "queued" in r.json()["detail"]
    held.fakes.hold.set()


def test_cancel_queued_and_running_jobs(held):
    running = start_held(held)
    queued = submit(held)
    r = held.post(f"{API}/jobs/{queued}/cancel")
    assert r.status_code == 200 and r.json()["state"] == "cancelled"
    held.post(f"{API}/jobs/{running}/cancel")
    held.fakes.hold.set()
    job = held.wait_job(running)
    assert job["state"] == "cancelled" and "cancelled" in job["error"]
    trial = held.client.get(f"{API}/trials").json()["items"][0]
    assert trial["status"] == "cancelled"
    detail = held.client.get(f"{API}/trials/{trial['id']}").json()
    assert len(detail["samples"]) == 2  # initial image and step 1, written as they arrived
    assert held.post(f"{API}/jobs/{running}/cancel").status_code == 409
    assert held.post(f"{API}/jobs/999/cancel").status_code == 404
    commands = [c for c in held.session.commands if c[0] == "pressures"]
    assert len(commands) == 63 + 1  # collection: 2 x (rest + 30 steps) + end; step 1 only


def test_estop_vents_cancels_and_latches_until_reset(held):
    running = start_held(held)
    queued = submit(held)
    r = held.post(f"{API}/estop")
    assert r.status_code == 200
    assert r.json()["latched"] is True and set(r.json()["cancelled_job_ids"]) == {running,
                                                                               queued}
    assert held.session.vents == 1 and held.session.latched
    held.fakes.hold.set()
    assert held.wait_job(running)["state"] == "cancelled"
    assert held.client.get(f"{API}/jobs/{queued}").json()["state"] == "cancelled"
    refused = held.post(f"{API}/jobs", json=target(held))
    assert refused.status_code == 409 and refused.json()["error"] == "EStopLatchedError"
    assert held.client.get(f"{API}/health").json()["estop_latched"] is True
    assert held.client.get(f"{API}/estop").json()["latched"] is True
    reset = held.post(f"{API}/estop/reset")
    assert reset.status_code == 200 and reset.json()["latched"] is False
    assert not held.session.latched
    held.fakes.hold.set()
    assert held.wait_job(submit(held))["state"] == "succeeded"


def test_scene_backend_shares_the_queue_and_the_latch(held):
    from server.scene.backend import SceneBackend

    state = held.state
    assert isinstance(state, SceneBackend)
    assert state.list_controllers() == ["nnkm", "lnkm", "mbkm", "ssm", "pcc"]
    assert [(m.model_id, m.kind, m.active) for m in state.list_models()] == [(1, "ssm", True)]
    t = target(held)["target"]
    held.fakes.hold.set()
    job_id = state.submit_job(target_x_mm=t["x_mm"], target_y_mm=t["y_mm"],
                              target_theta_deg=None, controller="ssm", model_id=1,
                              imaging_budget=0, stage_offset_mm=0.0)
    assert held.wait_job(job_id)["state"] == "succeeded"
    outcome = state.last_trial_result()
    assert outcome.job_id == job_id and outcome.position_error_mm is not None
    from hardware.errors import ConfigError, EStopLatchedError, UnreachableTargetError

    with pytest.raises(UnreachableTargetError):
        state.submit_job(target_x_mm=t["x_mm"], target_y_mm=300.0, target_theta_deg=None,
                         controller="ssm", model_id=None, imaging_budget=0, stage_offset_mm=0)
    with pytest.raises(ConfigError, match="invalid job request"):
        state.submit_job(target_x_mm=float("nan"), target_y_mm=0.0, target_theta_deg=None,
                         controller="ssm", model_id=None, imaging_budget=0, stage_offset_mm=0)
    state.estop()
    assert state.latest_state().estop_latched
    with pytest.raises(EStopLatchedError):
        state.submit_job(target_x_mm=t["x_mm"], target_y_mm=t["y_mm"], target_theta_deg=None,
                         controller="ssm", model_id=None, imaging_budget=0, stage_offset_mm=0)
    state.reset_estop()
    assert not state.latest_state().estop_latched


def test_deleting_a_model_a_queued_job_needs_is_refused(held):
    start_held(held)
    submit(held)
    r = held.client.delete(f"{API}/models/1", headers=held.headers)
    assert r.status_code == 409 and "cancel them first" in r.json()["detail"]
    held.fakes.hold.set()


def test_queued_jobs_reserve_their_names(held):
    start_held(held)
    first, second = (held.post(f"{API}/datasets/collect", json={"trial_sizes": [10]})
                     for _ in range(2))
    names = [r.json()["params"]["name"] for r in (first, second)]
    assert names == ["collected-2", "collected-3"]  # "collected" is stored already
    again = held.post(f"{API}/datasets/collect", json={"trial_sizes": [10],
                                                       "name": "collected-2"})
    assert again.status_code == 409 and "collected-2" in again.json()["detail"]
    held.fakes.hold.set()
    for r in (first, second):
        assert held.wait_job(r.json()["id"])["state"] == "succeeded"


def test_shutdown_cancels_the_running_job_and_drops_the_queue(tmp_path):
    fakes = FakeToolkit()
    with running_console(tmp_path, fakes=fakes) as console:
        console.train(console.collect())
        fakes.hold = threading.Event()
        fakes.hold_at = 2
        running, queued = start_held(console), submit(console)
    assert console.session.closed
    with running_console(tmp_path) as console:
        jobs = {j: console.client.get(f"{API}/jobs/{j}").json() for j in (running, queued)}
        assert jobs[running]["state"] == "cancelled" and jobs[queued]["state"] == "cancelled"
        assert "shutting down" in jobs[queued]["error"]
        trial = console.client.get(f"{API}/trials").json()["items"][0]
        assert trial["status"] == "cancelled" and trial["job_id"] == running
