"""First start: collect the default dataset and train the default models, then cache them."""

from __future__ import annotations

from fastapi.testclient import TestClient
from server_fakes import FakeSession, FakeToolkit, running_console

from server.app import create_app
from server.settings import Settings

API = "/api/v1"
KINDS = ["link", "mbkm", "nink", "pcc", "ssm"]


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
        assert console.session.commands == []  # nothing collected again
        models = console.client.get(f"{API}/models").json()
        assert sorted(m["name"] for m in models) == [f"default-{k}" for k in KINDS]
        assert all(m["is_active"] for m in models)
    assert len(fakes.trained) == 5


def test_bootstrap_off_and_progress_reports(tmp_path):
    with running_console(tmp_path / "off", bootstrap="off") as console:
        assert console.client.get(f"{API}/datasets").json() == []

    steps: list[tuple[str, int, int]] = []
    settings = Settings(data_dir=tmp_path / "on", scene_enabled=False, bootstrap="small")
    app = create_app(settings, open_rig=lambda _c: FakeSession(),
                     toolkit=FakeToolkit().toolkit(),
                     bootstrap_progress=lambda step, done, total: steps.append((step, done,
                                                                               total)))
    with TestClient(app):
        pass
    assert steps[0] == ("collect", 1, 600) and ("collect", 600, 600) in steps
    assert {s for s, _, _ in steps} == {"collect", *(f"train {k}" for k in KINDS)}
    assert ("train pcc", 100, 100) in steps
