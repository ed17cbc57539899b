"""Queueing, cancel and the e-stop latch, with a trial held mid-way on the fake rig.

Cancel, the e-stop's bookkeeping, reserved names, the model in use and shutdown write job
rows from several threads: they run on SQLite and on PostgreSQL (BOTH_STORES).
"""

from __future__ import annotations

import threading

import pytest
from server_fakes import BOTH_STORES, FakeToolkit, running_console

API = "/api/v1"


def test_a_second_job_queues_behind_the_first(held):
    first = held.start_held()
    second = held.submit()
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
    held.start_held()
    held.submit()
    held.submit()
    r = held.post(f"{API}/jobs", json=held.trial_body())
    assert r.status_code == 409 and r.json()["error"] == "RigBusyError"
    assert "queued" in r.json()["detail"]
    held.fakes.hold.set()


@BOTH_STORES
def test_cancel_queued_and_running_jobs(held):
    running = held.start_held()
    queued = held.submit()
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


@BOTH_STORES
def test_estop_vents_cancels_and_latches_until_reset(held):
    running = held.start_held()
    queued = held.submit()
    r = held.post(f"{API}/estop")
    assert r.status_code == 200
    assert r.json()["latched"] is True and set(r.json()["cancelled_job_ids"]) == {running,
                                                                               queued}
    assert held.session.vents == 1 and held.session.latched
    held.fakes.hold.set()
    assert held.wait_job(running)["state"] == "cancelled"
    assert held.wait_job(queued)["state"] == "cancelled"  # its row is written off the path
    refused = held.post(f"{API}/jobs", json=held.trial_body())
    assert refused.status_code == 409 and refused.json()["error"] == "EStopLatchedError"
    assert held.client.get(f"{API}/health").json()["estop_latched"] is True
    assert held.client.get(f"{API}/estop").json()["latched"] is True
    reset = held.post(f"{API}/estop/reset")
    assert reset.status_code == 200 and reset.json()["latched"] is False
    assert not held.session.latched
    held.fakes.hold.set()
    assert held.wait_job(held.submit())["state"] == "succeeded"


def test_scene_backend_shares_the_queue_and_the_latch(held):
    from server.scene.backend import SceneBackend

    state = held.state
    assert isinstance(state, SceneBackend)
    assert state.list_controllers() == ["nnkm", "lnkm", "mbkm", "ssm", "pcc"]
    assert [(m.model_id, m.kind, m.active) for m in state.list_models()] == [(1, "ssm", True)]
    t = held.trial_body()["target"]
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


@BOTH_STORES
def test_deleting_a_model_a_queued_job_needs_is_refused(held):
    held.start_held()
    held.submit()
    r = held.client.delete(f"{API}/models/1", headers=held.headers)
    assert r.status_code == 409 and "cancel them first" in r.json()["detail"]
    held.fakes.hold.set()


@BOTH_STORES
def test_queued_jobs_reserve_their_names(held):
    held.start_held()
    first, second = (held.post(f"{API}/datasets/collect", json={"trial_sizes": [10]})
                     for _ in range(2))
    names = [r.json()["params"]["name"] for r in (first, second)]
    base = held.state.registry.rig_scoped_name("collected")  # the rig's on a server store
    assert names == [f"{base}-2", f"{base}-3"]  # "collected" is stored already
    again = held.post(f"{API}/datasets/collect", json={"trial_sizes": [10],
                                                       "name": f"{base}-2"})
    assert again.status_code == 409 and f"{base}-2" in again.json()["detail"]
    held.fakes.hold.set()
    for r in (first, second):
        assert held.wait_job(r.json()["id"])["state"] == "succeeded"


@BOTH_STORES
def test_shutdown_cancels_the_running_job_and_drops_the_queue(tmp_path, database_url):
    fakes = FakeToolkit()
    with running_console(tmp_path, fakes=fakes, database_url=database_url) as console:
        console.train(console.collect())
        fakes.hold = threading.Event()
        fakes.hold_at = 2
        running, queued = console.start_held(), console.submit()
    assert console.session.closed
    with running_console(tmp_path, database_url=database_url) as console:
        jobs = {j: console.client.get(f"{API}/jobs/{j}").json() for j in (running, queued)}
        assert jobs[running]["state"] == "cancelled" and jobs[queued]["state"] == "cancelled"
        assert "shutting down" in jobs[queued]["error"]
        trial = console.client.get(f"{API}/trials").json()["items"][0]
        assert trial["status"] == "cancelled" and trial["job_id"] == running
