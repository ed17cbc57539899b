"""First start: collect the default dataset and train the default models (and the variants
the experiments need), then cache them."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

from fastapi.testclient import TestClient
from server_fakes import FakeSession, FakeToolkit, running_console

from server.app import create_app
from server.jobs import ExperimentSpec
from server.settings import Settings

API = "/api/v1"
KINDS = ["link", "mbkm", "nink", "pcc", "ssm"]
POSE = ["x_mm", "y_mm", "theta_deg"]


def no_attempts(*_args) -> SimpleNamespace:
    """An experiment script that resolves its models (the job does) and runs nothing."""
    return SimpleNamespace(files={})


# Exp 1 plans on positions only; Exp 2 on the full pose, the defaults' own states.
EXPERIMENTS = {"exp1": ExperimentSpec(("x_mm", "y_mm"), 6, no_attempts),
               "exp2": ExperimentSpec(tuple(POSE), 8, no_attempts)}


def test_first_start_also_trains_the_position_only_models_exp1_needs(tmp_path):
    fakes = FakeToolkit()
    with running_console(tmp_path, fakes=fakes, experiments=EXPERIMENTS,
                         bootstrap="small") as console:
        models = {m["name"]: m for m in console.client.get(f"{API}/models").json()}
        assert sorted(models) == sorted([f"default-{k}" for k in KINDS]
                                        + [f"default-{k}-xy" for k in KINDS])
        for kind in KINDS:
            full, xy = models[f"default-{kind}"], models[f"default-{kind}-xy"]
            assert full["state_columns"] == POSE and full["is_active"]
            assert xy["state_columns"] == ["x_mm", "y_mm"] and not xy["is_active"]
        registry = console.state.registry
        for controller in ("nnkm", "lnkm", "mbkm", "ssm", "pcc"):
            assert registry.resolve_for_states(controller, ("x_mm", "y_mm")).name.endswith("-xy")
            assert registry.resolve(controller, None).state_columns == POSE  # trials: full pose
        for experiment in ("exp1", "exp2"):  # accepted at once, every controller (no 404)
            r = console.post(f"{API}/experiments", json={"experiment": experiment})
            assert r.status_code == 202, r.text
            assert console.wait_job(r.json()["id"])["state"] == "succeeded"
    assert sorted(fakes.trained) == sorted([(k, "fast") for k in KINDS] * 2)

    (tmp_path / "data" / "console.db").unlink()  # the store is lost; the folders remain
    with running_console(tmp_path, fakes=fakes, experiments=EXPERIMENTS,
                         bootstrap="small") as console:
        models = console.client.get(f"{API}/models").json()
        assert len(models) == 10 and sorted(m["name"] for m in models if m["is_active"]) == [
            f"default-{k}" for k in KINDS]
    assert len(fakes.trained) == 10  # nothing trained again


def test_first_start_collects_and_trains_then_a_restart_is_quick(tmp_path):
    fakes = FakeToolkit()
    with running_console(tmp_path, fakes=fakes, bootstrap="small") as console:
        datasets = console.client.get(f"{API}/datasets").json()
        assert [(d["name"], d["n_samples"]) for d in datasets] == [("default", 600)]
        models = console.client.get(f"{API}/models").json()
        assert sorted(m["kind"] for m in models) == KINDS
        assert all(m["is_active"] and m["preset"] == "fast" for m in models)
        assert {c["name"]: c["active_model_id"] is not None
                for c in console.client.get(f"{API}/controllers").json()} == dict.fromkeys(
            ["nnkm", "lnkm", "mbkm", "ssm", "pcc"], True)
    assert sorted(k for k, _ in fakes.trained) == KINDS

    with running_console(tmp_path, fakes=fakes, bootstrap="small") as console:
        assert len(console.client.get(f"{API}/models").json()) == 5
    assert len(fakes.trained) == 5  # nothing trained again

    (tmp_path / "data" / "console.db").unlink()  # the store is lost; the folders remain
    with running_console(tmp_path, fakes=fakes, bootstrap="small") as console:
        assert console.session.commands == [("home", None)]  # nothing collected again
        models = console.client.get(f"{API}/models").json()
        assert sorted(m["name"] for m in models) == [f"default-{k}" for k in KINDS]
        assert all(m["is_active"] for m in models)
    assert len(fakes.trained) == 5


def _first_start_steps(data_dir, bootstrap: str) -> list[tuple[str, int, int]]:
    """The progress reports of one first start with the fakes."""
    steps: list[tuple[str, int, int]] = []
    settings = Settings(data_dir=data_dir, scene_enabled=False, bootstrap=bootstrap)
    app = create_app(settings, open_rig=lambda _c: FakeSession(),
                     toolkit=FakeToolkit().toolkit(EXPERIMENTS),
                     bootstrap_progress=lambda step, done, total: steps.append((step, done,
                                                                               total)))
    with TestClient(app):
        pass
    return steps


def test_bootstrap_off_and_progress_reports(tmp_path):
    with running_console(tmp_path / "off", bootstrap="off") as console:
        assert console.client.get(f"{API}/datasets").json() == []

    steps = _first_start_steps(tmp_path / "on", "small")
    assert steps[0] == ("collect", 1, 600) and ("collect", 600, 600) in steps
    assert {s for s, _, _ in steps} == {"collect", *(f"train {k}" for k in KINDS),
                                        *(f"train {k}-xy" for k in KINDS)}
    assert ("train pcc", 100, 100) in steps and ("train nink-xy", 100, 100) in steps


def test_bootstrap_paper3x_collects_the_set_that_measured_best(tmp_path):
    assert ("collect", 7586, 7586) in _first_start_steps(tmp_path, "paper3x")


def test_a_restart_preloads_the_active_models(tmp_path, monkeypatch):
    fakes = FakeToolkit()
    with running_console(tmp_path, fakes=fakes, bootstrap="small"):
        pass
    loaded: list[str] = []
    real_load = FakeToolkit.load_model

    def recording_load(folder):
        loaded.append(Path(folder).name)
        return real_load(folder)

    monkeypatch.setattr(FakeToolkit, "load_model", staticmethod(recording_load))
    with running_console(tmp_path, fakes=fakes, bootstrap="small") as console:
        active = sorted(m["name"] for m in console.client.get(f"{API}/models").json()
                        if m["is_active"])
        assert len(active) == 5
        assert sorted(loaded) == active  # the folders are named after the models
