"""One reachability check: what the scene draws, what the API accepts, what the panel is
told and what the controller plans with are one workspace per model (real SSM and PCC
models and the real planner, on the fake rig's toy plant)."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.path import Path as PolygonPath
from server_fakes import real_controllers_console

from controllers.control import Target

API = "/api/v1"


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    with real_controllers_console(tmp_path_factory.mktemp("reach"), ("ssm", "pcc")) as app:
        yield app


def targets_inside(outline: np.ndarray, count: int, seed: int) -> list[tuple[float, float]]:
    """`count` points drawn uniformly inside the outline (even-odd rule, as drawn)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    path = PolygonPath(outline)
    low, high = outline.min(axis=0), outline.max(axis=0)
    found: list[tuple[float, float]] = []
    while len(found) < count:
        xy = rng.uniform(low, high)
        if path.contains_point(xy):
            found.append((float(xy[0]), float(xy[1])))
    return found


@pytest.mark.parametrize("controller", ["ssm", "pcc"])
def test_every_target_inside_the_drawn_region_is_accepted_and_planned(console, controller):
    model_id = console.models[controller]
    registry = console.state.registry
    row = registry.get_model(model_id)
    reach = registry.reach(row)
    planner = registry.controller(row)
    assert planner.workspace(np.zeros(3)) is reach.workspace  # the same object
    outline = console.state.workspace_outline(model_id)
    assert np.allclose(outline, reach.outline_mm(0.0))
    for x_mm, y_mm in targets_inside(outline, 8, seed=len(controller)):
        r = console.post(f"{API}/jobs", json={"target": {"x_mm": x_mm, "y_mm": y_mm},
                                              "controller": controller,
                                              "model_id": model_id})
        assert r.status_code == 202, (x_mm, y_mm, r.text)
        # the controller's own check (what the worker plans with) agrees
        planner.workspace(np.zeros(3)).check(Target(x_mm, y_mm))
        job = console.wait_job(r.json()["id"])
        assert job["state"] == "succeeded", job


def test_the_scene_draws_the_default_models_workspace(console):
    state = console.state.latest_state()
    default = console.state.registry.scene_model()
    assert default.kind == "ssm"  # nnkm, lnkm, mbkm have none: ssm is first in the panel
    assert np.allclose(state.workspace_boundary_mm, console.state.workspace_outline(default.id))


def test_a_target_outside_gets_the_nearest_point_before_anything_is_queued(console):
    before = console.client.get(f"{API}/jobs").json()["total"]
    outline = console.state.workspace_outline(console.models["ssm"])
    far = {"x_mm": float(outline[:, 0].mean()), "y_mm": float(outline[:, 1].max() + 15.0)}
    r = console.post(f"{API}/jobs", json={"target": far, "controller": "ssm"})
    assert r.status_code == 422 and "nearest reachable point" in r.json()["detail"]
    nearest = r.json()["nearest"]
    assert console.client.get(f"{API}/jobs").json()["total"] == before
    check = console.state.check_target(target_x_mm=far["x_mm"], target_y_mm=far["y_mm"],
                                       target_theta_deg=None, controller="ssm",
                                       model_id=None, stage_offset_mm=0.0)
    assert not check.reachable and list(check.nearest) == nearest
    r = console.post(f"{API}/jobs", json={"target": {"x_mm": nearest[0], "y_mm": nearest[1]},
                                          "controller": "ssm"})
    assert r.status_code == 202, r.text
    assert console.wait_job(r.json()["id"])["state"] == "succeeded"


def test_auto_offset_takes_the_shared_rule_and_is_stored_as_a_number(console):
    outline = console.state.workspace_outline(console.models["ssm"])
    y_mm = float(np.median(outline[:, 1]))
    beyond = {"x_mm": float(outline[:, 0].max() + 6.0), "y_mm": y_mm}
    r = console.post(f"{API}/jobs", json={"target": beyond, "controller": "ssm"})
    assert r.status_code == 422
    check = console.state.check_target(target_x_mm=beyond["x_mm"], target_y_mm=y_mm,
                                       target_theta_deg=None, controller="ssm",
                                       model_id=None, stage_offset_mm=None)
    assert check.reachable and check.stage_offset_mm >= 6.0 - 1e-6
    r = console.post(f"{API}/jobs", json={"target": beyond, "controller": "ssm",
                                          "stage_offset_mm": "auto"})
    assert r.status_code == 202, r.text
    params = r.json()["params"]
    assert params["stage_offset_mm"] == pytest.approx(check.stage_offset_mm)
    assert params["stage_offset_auto"] is True
    console.wait_job(r.json()["id"])


def test_the_workspace_is_computed_once_per_model_and_dropped_with_it(console):
    registry = console.state.registry
    row = registry.get_model(console.models["pcc"])
    assert registry.reach(row) is registry.reach(registry.get_model(row.id))
    changed = type(row)(**{c: getattr(row, c) for c in ("id", "name", "kind", "dataset_id",
                                                         "path", "seed", "preset",
                                                         "state_columns")},
                        model_hash="0" * 64)
    assert registry.reach(changed) is not registry.reach(row)  # another artifact: rebuilt
    new_id = console.train(registry.get_model(row.id).dataset_id, kind="pcc", activate=False)
    new_row = registry.get_model(new_id)
    first = registry.reach(new_row)
    console.client.delete(f"{API}/models/{new_id}", headers=console.headers)
    assert all(key[0] != new_id for key in registry._prepared)
    assert first is not None
