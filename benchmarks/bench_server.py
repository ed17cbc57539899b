"""The console's speed on the simulated bench: submit -> first command, its profile, API reads.

Goal: a submitted trial's first pressure command leaves within 100 ms of the POST when the
rig is idle (planning included), for every controller, and a health read answers in a few
ms. Measured through the real app (FastAPI TestClient, SQLite in a temporary folder) for all
five controllers, each on a model trained (fast preset) on one simulated dataset.

Two worker set-ups run in the same process, so their ratio is fair:

- ``per job`` (the baseline, what the worker did before issue 12): every job plans with a
  controller built for it, which samples its workspace and sets up its MPC at the first
  plan (emulated through the toolkit's ``run_trial``, which swaps in a fresh controller);
- ``registry`` (what the worker does now, server/jobs/trial.py): the job plans with the
  registry's controller, built and prepared once per model at load or activation
  (``ModelRegistry.controller``).

The profile then times, in process, each piece of the path from the POST to the first
command: the API's model lookup and reachability check, building a controller, its one-time
preparation (workspace from the rest state, the MPC's QP), a plan once prepared, and the
start image (the camera frame and the marker tracker). The latency table also gives how long
the POST took to answer (202), the part of the path before the worker takes the job. A
target the model refuses as unreachable is counted, not timed. Targets are tip positions the
bench really reached while collecting, drawn with a fixed seed.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from fastapi.testclient import TestClient
from matplotlib.path import Path as PolygonPath

from controllers.control import (
    METHOD_KINDS,
    METHODS,
    Target,
    build_controller,
    run_open_loop_trial,
)
from controllers.control.reach import ModelReach
from server.app import ConsoleState, create_app
from server.jobs import Toolkit
from server.settings import Settings

API = "/api/v1"
LOCAL_URL = "http://127.0.0.1"  # the Host the console answers to (TestClient's is foreign)
TRIALS = 5
HEALTH_READS = 200
PROFILE_REPEATS = 5
STEPS = 20


def _finished(client: TestClient, job_id: int) -> dict:
    while True:
        job = client.get(f"{API}/jobs/{job_id}").json()
        if job["state"] in ("succeeded", "failed", "cancelled"):
            return job
        time.sleep(0.01)


def _wait(client: TestClient, job_id: int) -> dict:
    job = _finished(client, job_id)
    if job["state"] != "succeeded":
        raise RuntimeError(f"job {job_id} {job['state']}: {job['error']}")
    return job


def _ms(values: list[float]) -> str:
    return f"{1e3 * statistics.median(values):.1f}" if values else "-"


def _timed(call: Callable[[], Any], repeats: int = PROFILE_REPEATS) -> list[float]:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        call()
        times.append(time.perf_counter() - started)
    return times


def _targets_inside(outline: np.ndarray, count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    path = PolygonPath(outline)
    low, high = outline.min(axis=0), outline.max(axis=0)
    found = []
    while len(found) < count:
        xy = rng.uniform(low, high)
        if path.contains_point(xy):
            found.append(xy)
    return np.array(found)


@dataclass
class Latencies:
    """Submit -> first command of each trial, how long the POST took to answer, refusals."""

    first_command_s: list[float] = field(default_factory=list)
    post_s: list[float] = field(default_factory=list)
    refused: int = 0


def _latencies(client: TestClient, controller: str, targets: np.ndarray) -> Latencies:
    out = Latencies()
    for x_mm, y_mm in targets:
        started = time.perf_counter()
        r = client.post(f"{API}/jobs", json={
            "target": {"x_mm": float(x_mm), "y_mm": float(y_mm)}, "controller": controller})
        answered = time.perf_counter() - started
        job = _finished(client, r.json()["id"]) if r.status_code == 202 else None
        if job is None or job["state"] != "succeeded":
            out.refused += 1
            continue
        out.first_command_s.append(job["result"]["first_command_latency_s"])
        out.post_s.append(answered)
    return out


def _profile(console: ConsoleState, controller: str, target: Target) -> dict[str, list[float]]:
    """Each piece of the POST -> first command path, in process."""
    registry, toolkit = console.registry, console.worker.toolkit
    row = registry.resolve(controller, None)
    model = registry.load(row)
    reach = registry.reach(row)
    dataset = registry.load_dataset(row.dataset_id)
    x0 = reach.rest_state

    def build() -> Any:
        return toolkit.build_controller(controller, model, registry.limits,
                                        control_period_s=registry.control_period_s)

    def cold_plan() -> None:
        build().plan(x0, target, STEPS, u_prev_kpa=np.zeros(2))

    prepared = registry.controller(row)

    def start_image() -> None:
        with console.session.claim("benchmark"):
            console.session.measure_pose()

    return {
        "model lookup": _timed(lambda: registry.resolve(controller, None)),
        "reach check": _timed(lambda: console.stage_offset(row, target, 0.0)),
        "build controller": _timed(build),
        "prepare (workspace + QP)": _timed(
            lambda: ModelReach.of(build(), dataset, row.state_columns)),
        "first plan, per job": _timed(cold_plan),
        "plan, prepared": _timed(
            lambda: prepared.plan(x0, target, STEPS, u_prev_kpa=np.zeros(2))),
        "start image": _timed(start_image),
    }


def _train_all(client: TestClient, dataset_id: int) -> None:
    for controller in METHODS:
        r = client.post(f"{API}/models/train", json={
            "dataset_id": dataset_id, "kind": METHOD_KINDS[controller], "activate": True})
        _wait(client, r.json()["id"])


def _fresh_controller_trial(session: Any, controller: Any, *args: Any, **kwargs: Any) -> Any:
    """The baseline: the trial plans with a controller built for this job (its workspace
    sampled and its MPC set up at the first plan), not the registry's prepared one."""
    fresh = build_controller(controller.method, controller.model, controller.limits,
                             control_period_s=controller.control_period_s)
    return run_open_loop_trial(session, fresh, *args, **kwargs)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        settings = Settings(data_dir=Path(tmp), scene_enabled=False, bootstrap="off",
                            trial_steps=STEPS)
        per_job: dict[str, Latencies] = {}
        cached: dict[str, Latencies] = {}
        profiles: dict[str, dict[str, list[float]]] = {}
        baseline = replace(Toolkit(), run_trial=_fresh_controller_trial)
        with TestClient(create_app(settings, toolkit=baseline), base_url=LOCAL_URL) as client:
            console = client.app.state.console
            r = client.post(f"{API}/datasets/collect", json={"trial_sizes": [150, 150, 150]})
            dataset_id = _wait(client, r.json()["id"])["result"]["dataset_id"]
            _train_all(client, dataset_id)
            targets = {}
            for seed, controller in enumerate(METHODS):
                row = console.registry.resolve(controller, None)
                targets[controller] = _targets_inside(
                    console.workspace_outline(row.id), TRIALS, seed)
                per_job[controller] = _latencies(client, controller, targets[controller])
                profiles[controller] = _profile(console, controller,
                                                Target(*targets[controller][0]))
            started = time.perf_counter()
            for _ in range(HEALTH_READS):
                client.get(f"{API}/health")
            health_ms = 1e3 * (time.perf_counter() - started) / HEALTH_READS
        # The same data directory, the worker as it is.
        with TestClient(create_app(settings), base_url=LOCAL_URL) as client:
            for controller in METHODS:
                cached[controller] = _latencies(client, controller, targets[controller])
    _report(per_job, cached, profiles, health_ms)


def _report(per_job: dict[str, Latencies], cached: dict[str, Latencies],
            profiles: dict[str, dict[str, list[float]]], health_ms: float) -> None:
    print(f"submit -> first pressure command, medians of {TRIALS} trials (ms; goal <= 100):")
    print("| controller | per job | max | registry | max | ratio | POST -> 202 | refused |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for controller in METHODS:
        a, b = per_job[controller].first_command_s, cached[controller].first_command_s
        ratio = (f"{statistics.median(a) / statistics.median(b):.1f}x" if a and b else "-")
        print(f"| {controller} | {_ms(a)} | {_ms([max(a)]) if a else '-'} | {_ms(b)} | "
              f"{_ms([max(b)]) if b else '-'} | {ratio} | {_ms(cached[controller].post_s)} | "
              f"{per_job[controller].refused} / {cached[controller].refused} |")
    pieces = list(next(iter(profiles.values())))
    print(f"\nprofile of the path, medians of {PROFILE_REPEATS} (ms):")
    print("| controller | " + " | ".join(pieces) + " |")
    print("| --- |" + " ---: |" * len(pieces))
    for controller, profile in profiles.items():
        print(f"| {controller} | " + " | ".join(_ms(profile[p]) for p in pieces) + " |")
    print(f"\nGET /health: {health_ms:.1f} ms per read")


if __name__ == "__main__":
    main()
