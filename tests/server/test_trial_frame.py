"""The stage and the model frame in the worker: homed at start-up, every trial from home,
planned in the model's frame, scored in the world's, and the stage back home after every
job (not after an e-stop). Real SSM models and the real planner on the fake rig's toy plant,
whose tip moves with the stage like the bench's."""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
import pytest
from server_fakes import (
    FakeToolkit,
    real_controllers_console,
    real_controllers_toolkit,
    running_console,
)

from controllers.control.frame import StageFrame
from hardware.pose import Pose
from server.jobs.model_frame import ModelFrameRig

API = "/api/v1"


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    with real_controllers_console(tmp_path_factory.mktemp("frame"), ("ssm",)) as app:
        app.model_id = app.models["ssm"]
        yield app


def test_the_worker_homes_the_stage_before_any_job(console):
    assert console.session.commands[0] == ("home", None)
    assert console.state.worker.stage_home.position_mm == 0.0


def test_a_target_beyond_the_bending_workspace_is_reached_with_the_auto_offset(console):
    outline = console.state.workspace_outline(console.model_id)
    y_mm = float(np.median(outline[:, 1]))
    beyond = {"x_mm": float(outline[:, 0].max() + 6.0), "y_mm": y_mm}
    r = console.post(f"{API}/jobs", json={"target": beyond, "controller": "ssm",
                                          "stage_offset_mm": "auto"})
    assert r.status_code == 202, r.text
    offset = r.json()["params"]["stage_offset_mm"]
    job = console.wait_job(r.json()["id"])
    assert job["state"] == "succeeded", job
    trial = console.client.get(f"{API}/trials/{job['result']['trial_id']}").json()
    # Scored against the world target, not the aim short of it the model planned to.
    final = trial["final_pose"]
    assert trial["target"]["x_mm"] == pytest.approx(beyond["x_mm"])
    assert trial["position_error_mm"] == pytest.approx(
        np.hypot(final["x_mm"] - beyond["x_mm"], final["y_mm"] - y_mm))
    assert trial["position_error_mm"] < 1.0
    # The samples are in the world frame: the plan ends at the aim, short by the offset.
    predicted = [s["predicted_pose"]["x_mm"] for s in trial["samples"]
                 if s["predicted_pose"] is not None]
    assert predicted[-1] == pytest.approx(beyond["x_mm"] - offset, abs=1.0)
    assert trial["samples"][-1]["stage_mm"] == pytest.approx(offset)
    assert trial["provenance"]["stage"] == {
        "start_mm": 0.0, "offset_mm": pytest.approx(offset), "offset_auto": True,
        "training_stage_mm": 0.0, "after_trial": "returns home after the trial",
        "model_frame_aim": pytest.approx({"x_mm": beyond["x_mm"] - offset, "y_mm": y_mm,
                                          "theta_deg": None})}
    assert console.session.stage == 0.0  # back home
    assert console.client.get(f"{API}/health").json()["stage_mm"] == 0.0


def test_a_trial_that_finds_the_stage_away_from_home_returns_it_first(console):
    console.session.stage = 7.0  # left there, as after an e-stop
    job = console.wait_job(console.submit())
    assert job["state"] == "succeeded", job
    trial = console.client.get(f"{API}/trials/{job['result']['trial_id']}").json()
    assert trial["samples"][0]["stage_mm"] == 0.0
    assert trial["provenance"]["stage"]["start_mm"] == 0.0


def test_a_model_trained_with_the_stage_elsewhere_plans_in_its_own_frame(tmp_path):
    """Its data were recorded with the stage at 5 mm, so its frame sits 5 mm ahead of the
    world's at home: planned without the shift, the tip would land 5 mm off."""
    fakes = FakeToolkit()
    with running_console(tmp_path, fakes, toolkit=real_controllers_toolkit(fakes)) as app:
        app.session.stage = 5.0
        model_id = app.train(app.collect(sizes=(60, 60, 60)), kind="ssm")
        assert app.session.stage == 0.0  # the collection ended with the stage home
        reach = app.state.registry.reach(app.state.registry.get_model(model_id))
        assert reach.frame.training_stage_mm == 5.0
        outline = app.state.workspace_outline(model_id)
        assert np.allclose(outline, reach.workspace.outline() - [5.0, 0.0])
        x_mm, y_mm = outline[:-1].mean(axis=0)
        r = app.post(f"{API}/jobs", json={"target": {"x_mm": x_mm, "y_mm": y_mm},
                                          "controller": "ssm"})
        job = app.wait_job(r.json()["id"])
        assert job["state"] == "succeeded", job
        assert job["result"]["position_error_mm"] < 1.0


def test_every_job_ends_with_the_stage_home_but_an_estop_moves_nothing(tmp_path):
    fakes = FakeToolkit()
    with running_console(tmp_path, fakes=fakes) as console:
        console.train(console.collect())
        fakes.hold, fakes.hold_at = threading.Event(), 2
        running = console.start_held()
        console.session.stage = 5.0  # the trial moved the stage
        console.post(f"{API}/jobs/{running}/cancel")
        assert console.wait_job(running)["state"] == "cancelled"
        assert console.session.stage == 0.0 and ("stage", 0.0) in console.session.commands

        running = console.start_held()
        console.session.stage = 5.0
        console.post(f"{API}/estop")
        fakes.hold.set()
        assert console.wait_job(running)["state"] == "cancelled"
        assert console.session.stage == 5.0  # latched: nothing moves


@dataclass
class StubRig:
    stage: float
    pose: Pose

    def stage_mm(self) -> float:
        return self.stage

    def measure_pose(self) -> Pose:
        return self.pose


@dataclass(frozen=True)
class Sample:
    stage_mm: float
    measured: Pose | None
    predicted: tuple[float | None, float | None, float | None] | None


@dataclass(frozen=True)
class Result:
    target: object
    final_pose: Pose
    error_mm: float
    error_deg: float | None


@dataclass(frozen=True)
class Goal:
    x_mm: float
    y_mm: float
    theta_deg: float | None


def test_the_model_frame_takes_out_the_stage_shift_from_the_training_position():
    rig = StubRig(12.0, Pose(90.0, 3.0, 10.0))
    view = ModelFrameRig(rig, StageFrame(training_stage_mm=5.0))
    assert view.measure_pose() == Pose(83.0, 3.0, 10.0)  # the base sits 7 mm further
    assert view.stage_mm() == 12.0  # the stage itself is the rig's
    world = view.sample_to_world(Sample(12.0, Pose(83.0, 3.0, 10.0), (80.0, 2.0, None)))
    assert world.measured == Pose(90.0, 3.0, 10.0) and world.predicted == (87.0, 2.0, None)
    assert view.sample_to_world(Sample(5.0, None, None)) == Sample(5.0, None, None)
    scored = view.scored_in_world(Result(Goal(76.0, 3.0, None), Pose(83.0, 3.0, 10.0), 7.0,
                                         None), Goal(91.0, 3.0, 12.0))
    assert scored.final_pose == Pose(90.0, 3.0, 10.0)
    assert scored.error_mm == pytest.approx(1.0) and scored.error_deg == pytest.approx(2.0)
    assert scored.target == Goal(91.0, 3.0, 12.0)
