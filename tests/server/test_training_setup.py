"""The console's training: the device setting, and the first start's models trained at once
by a toolkit that can (controllers.training.parallel.Trainer in the real console)."""

from __future__ import annotations

import dataclasses

import pytest
from fastapi.testclient import TestClient
from server_fakes import LOCAL_URL, FakeSession, FakeToolkit, make_settings
from test_bootstrap import EXPERIMENTS, KINDS

from hardware.errors import DatasetError
from server.app import create_app, default_toolkit
from server.settings import Settings, load_settings

API = "/api/v1"


def test_the_device_setting_reaches_the_trainer(monkeypatch: pytest.MonkeyPatch) -> None:
    assert Settings().training_device == "auto"
    monkeypatch.setenv("CATHETER_TRAINING_DEVICE", "cpu")
    settings = load_settings()
    assert settings.training_device == "cpu"
    assert default_toolkit(settings).train_model.device == "cpu"
    with pytest.raises(ValueError, match="training_device"):
        Settings(training_device="tpu")


class TrainsMany:
    """A train_model that can also train many at once, like the real Trainer; the PCC job
    fails, as a job in a worker process may."""

    def __init__(self, fakes: FakeToolkit) -> None:
        self.fakes = fakes
        self.batches: list[list[tuple[str, tuple[str, ...] | None]]] = []

    def __call__(self, *args, **kwargs):
        return self.fakes.train_model(*args, **kwargs)

    def train_many(self, dataset, jobs, progress=None, return_exceptions=False, pool=None):
        self.batches.append([(job.kind, job.state_columns) for job in jobs])
        for index, job in enumerate(jobs):
            if job.kind == "pcc" and job.state_columns is not None:
                yield index, DatasetError("the PCC model predicts poses only")
                continue
            yield index, self.fakes.train_model(
                job.kind, dataset, preset=job.preset, seed=job.seed,
                state_columns=job.state_columns,
                progress=lambda update, index=index: progress(index, update))


def test_the_first_start_trains_its_models_in_one_batch(tmp_path) -> None:
    fakes = FakeToolkit()
    many = TrainsMany(fakes)
    toolkit = dataclasses.replace(fakes.toolkit(EXPERIMENTS), train_model=many)
    steps: list[tuple[str, int, int]] = []
    app = create_app(make_settings(tmp_path, bootstrap="small"), open_rig=lambda _c: FakeSession(),
                     toolkit=toolkit,
                     bootstrap_progress=lambda step, done, total: steps.append((step, done,
                                                                               total)))
    with TestClient(app, base_url=LOCAL_URL) as client:
        names = sorted(m["name"] for m in client.get(f"{API}/models").json())
    assert len(many.batches) == 1 and len(many.batches[0]) == 10
    assert names == sorted([f"default-{k}" for k in KINDS]
                           + [f"default-{k}-xy" for k in KINDS if k != "pcc"])
    assert ("train nink-xy", 100, 100) in steps and ("train pcc", 100, 100) in steps
    assert ("train pcc-xy", 100, 100) not in steps


class StartsWorkers(TrainsMany):
    """A TrainsMany that can start its workers early, as the real Trainer can."""

    def __init__(self, fakes: FakeToolkit, events: list[str]) -> None:
        super().__init__(fakes)
        self.events = events

    def start_workers(self):
        self.events.append("workers started")
        events = self.events

        class Pool:
            def close(self) -> None:
                events.append("workers closed")

        return Pool()

    def train_many(self, dataset, jobs, progress=None, return_exceptions=False, pool=None):
        self.events.append("trained in the started workers" if pool is not None
                           else "trained in new workers")
        yield from super().train_many(dataset, jobs, progress, return_exceptions)


def test_the_first_start_starts_its_workers_before_collecting_and_a_restart_none(
        tmp_path) -> None:
    fakes = FakeToolkit()
    events: list[str] = []
    base = dataclasses.replace(fakes.toolkit(EXPERIMENTS), train_model=StartsWorkers(fakes,
                                                                                     events))

    def collect(*args, **kwargs):
        events.append("collect")
        return base_collect(*args, **kwargs)

    base_collect = base.collect_dataset
    toolkit = dataclasses.replace(base, collect_dataset=collect)
    settings = make_settings(tmp_path, bootstrap="small")
    with TestClient(create_app(settings, open_rig=lambda _c: FakeSession(), toolkit=toolkit),
                    base_url=LOCAL_URL):
        pass
    assert events == ["workers started", "collect", "trained in the started workers",
                      "workers closed"]
    events.clear()
    with TestClient(create_app(settings, open_rig=lambda _c: FakeSession(), toolkit=toolkit),
                    base_url=LOCAL_URL):
        pass
    # The dataset is there: no collection to overlap, no early workers; the one model the
    # fakes always fail (PCC on x, y) is tried again in workers of its own.
    assert events == ["trained in new workers"]
