"""The console's speed on the simulated bench: submit -> first command, its profile, API reads.

Goal: a submitted trial's first pressure command leaves within 100 ms of the POST when the
rig is idle (planning included), for every controller, and a health read answers in a few
ms. Measured through the real app (FastAPI TestClient, SQLite in a temporary folder) for all
five controllers, each on a model trained (fast preset) on one simulated dataset.

Two worker set-ups run in the same process, so their ratio is fair:

- ``per job``: the controller is built for every job and samples its workspace and sets up
  its MPC at the first plan (what ``server/worker.py`` does today);
- ``registry``: the job plans with the registry's controller, built once per model at load
  or activation (``ModelRegistry.controller``; wired here through the toolkit's
  ``build_controller``, as the worker will call it directly).

The profile then times, in process, each piece of the path from the POST to the first
command: the API's model lookup and reachability check, building a controller, its one-time
preparation (workspace from the rest state, the MPC's QP), and a plan once prepared. A
target the model refuses as unreachable is counted, not timed. Targets are tip positions the
bench really reached while collecting, drawn with a fixed seed.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from fastapi.testclient import TestClient
from matplotlib.path import Path as PolygonPath

from controllers.control import METHOD_KINDS, METHODS, Target, build_controller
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


def _latencies(client: TestClient, controller: str, targets: np.ndarray
               ) -> tuple[list[float], int]:
    latencies, refused = [], 0
    for x_mm, y_mm in targets:
        r = client.post(f"{API}/jobs", json={
            "target": {"x_mm": float(x_mm), "y_mm": float(y_mm)}, "controller": controller})
        job = _finished(client, r.json()["id"]) if r.status_code == 202 else None
        if job is None or job["state"] != "succeeded":
            refused += 1
            continue
        latencies.append(job["result"]["first_command_latency_s"])
    return latencies, refused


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
    return {
        "model lookup": _timed(lambda: registry.resolve(controller, None)),
        "reach check": _timed(lambda: console.stage_offset(row, target, 0.0)),
        "build controller": _timed(build),
        "prepare (workspace + QP)": _timed(
            lambda: ModelReach.of(build(), dataset, row.state_columns)),
        "first plan, per job": _timed(cold_plan),
        "plan, prepared": _timed(
            lambda: prepared.plan(x0, target, STEPS, u_prev_kpa=np.zeros(2))),
    }


def _train_all(client: TestClient, dataset_id: int) -> None:
    for controller in METHODS:
        r = client.post(f"{API}/models/train", json={
            "dataset_id": dataset_id, "kind": METHOD_KINDS[controller], "activate": True})
        _wait(client, r.json()["id"])


def main() -> None:
    holder: dict[str, ConsoleState] = {}

    def registry_controller(method: str, model: Any, limits: Any, **options: Any) -> Any:
        """The registry's own controller once the app runs; while it starts (and prepares
        the active models) the registry itself builds them."""
        if "console" not in holder:
            return build_controller(method, model, limits, **options)
        registry = holder["console"].registry
        return registry.controller(registry.resolve(method, None))

    with tempfile.TemporaryDirectory() as tmp:
        settings = Settings(data_dir=Path(tmp), scene_enabled=False, bootstrap="off",
                            trial_steps=STEPS)
        per_job: dict[str, tuple[list[float], int]] = {}
        cached: dict[str, tuple[list[float], int]] = {}
        profiles: dict[str, dict[str, list[float]]] = {}
        with TestClient(create_app(settings), base_url=LOCAL_URL) as client:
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
        # The same data directory, the registry's controllers wired in through the toolkit.
        toolkit = replace(Toolkit(), build_controller=registry_controller)
        with TestClient(create_app(settings, toolkit=toolkit), base_url=LOCAL_URL) as client:
            holder["console"] = client.app.state.console
            for controller in METHODS:
                cached[controller] = _latencies(client, controller, targets[controller])
    _report(per_job, cached, profiles, health_ms)


def _report(per_job: dict[str, tuple[list[float], int]],
            cached: dict[str, tuple[list[float], int]],
            profiles: dict[str, dict[str, list[float]]], health_ms: float) -> None:
    print(f"submit -> first pressure command, medians of {TRIALS} trials (ms; goal <= 100):")
    print("| controller | per job | max | registry | max | ratio | refused |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for controller in METHODS:
        a, refused_a = per_job[controller]
        b, refused_b = cached[controller]
        ratio = (f"{statistics.median(a) / statistics.median(b):.1f}x" if a and b else "-")
        print(f"| {controller} | {_ms(a)} | {_ms([max(a)]) if a else '-'} | {_ms(b)} | "
              f"{_ms([max(b)]) if b else '-'} | {ratio} | {refused_a} / {refused_b} |")
    pieces = list(next(iter(profiles.values())))
    print(f"\nprofile of the path, medians of {PROFILE_REPEATS} (ms):")
    print("| controller | " + " | ".join(pieces) + " |")
    print("| --- |" + " ---: |" * len(pieces))
    for controller, profile in profiles.items():
        print(f"| {controller} | " + " | ".join(_ms(profile[p]) for p in pieces) + " |")
    print(f"\nGET /health: {health_ms:.1f} ms per read")


if __name__ == "__main__":
    main()
