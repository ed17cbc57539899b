"""The panel says why: the worker's reason for a failed or cancelled trial, with the nearest
reachable point in the world frame, and the live step counter (fake rig)."""

from __future__ import annotations

from dataclasses import replace

from hardware.errors import UnreachableTargetError
from server.scene.panel import status_markdown, trial_markdown

API = "/api/v1"


def test_the_live_step_counter_reaches_the_scene_and_the_status_box(held):
    held.start_held()  # the fake trial holds before its step 2 (the initial image, step 1)
    job = held.state.latest_state().active_job
    assert job.message == "step 2 of about 4"
    text = status_markdown(held.state.latest_state(), None)
    assert f"Job {job.job_id}: running 50% (ssm): step 2 of about 4" in text
    held.fakes.hold.set()


def test_a_cancelled_trial_says_it_was_cancelled(held):
    running = held.start_held()
    held.post(f"{API}/jobs/{running}/cancel")
    held.fakes.hold.set()
    assert held.wait_job(running)["state"] == "cancelled"
    last = held.state.last_trial_result()
    assert last.status == "cancelled" and "cancelled" in last.error
    assert f"Why: {last.error}" in trial_markdown(last)


def test_a_refusal_by_the_controller_shows_the_nearest_point_in_the_world_frame(ready):
    console, _, _ = ready
    worker = console.state.worker
    toolkit = worker.toolkit

    def refusing(rig, controller, aim, *args, **kwargs):
        # What the planner raises: the aim and the nearest point in the model's frame.
        raise UnreachableTargetError(f"target ({aim.x_mm}, {aim.y_mm}) mm is outside",
                                     nearest=(aim.x_mm - 2.0, aim.y_mm))

    worker.toolkit = replace(toolkit, run_trial=refusing)
    try:
        body = console.trial_body()
        body["stage_offset_mm"] = 1.5
        r = console.post(f"{API}/jobs", json=body)
        assert r.status_code == 202, r.text
        job = console.wait_job(r.json()["id"])
    finally:
        worker.toolkit = toolkit
    target = body["target"]
    assert job["state"] == "failed"
    assert "with the stage at 1.5 mm" in job["message"]
    last = console.state.last_trial_result()
    assert last.status == "failed" and last.nearest is not None
    # Back in the world: the target less 2 mm in x, whatever frame the model planned in.
    assert last.nearest[0] == round(target["x_mm"] - 2.0, 2)
    shown = trial_markdown(last)
    assert "Why: UnreachableTargetError: the controller refused target" in shown
    assert f"nearest reachable point is ({target['x_mm'] - 2.0:.2f}" in shown


def test_a_refusal_without_a_point_keeps_the_reason(ready):
    console, _, _ = ready
    body = console.trial_body()
    body["target"] = {**body["target"], "theta_deg": 85.0}  # the fake runner refuses
    job = console.wait_job(console.post(f"{API}/jobs", json=body).json()["id"])
    assert job["state"] == "failed"
    last = console.state.last_trial_result()
    assert last.nearest is None and "cannot reach that heading" in last.error
    assert "Why:" in trial_markdown(last) and "Nearest" not in trial_markdown(last)
