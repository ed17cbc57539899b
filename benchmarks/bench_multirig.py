"""Several rigs, one PostgreSQL store: two console processes on two simulated rigs write
trials at once under a load mix, and nothing is lost or interleaved.

Both consoles start together on an empty database (so their migrations race for the lock),
share one artifact folder, collect a small dataset and train an SSM model each, then take
the load for `duration_s`: readers of health, the trial and job lists (also filtered by rig)
and a recent trial's samples, SSE streams, and posters of trial jobs, spread evenly over the
two consoles; loopback only. Afterwards every accepted job must have succeeded and the
store must hold, per rig, exactly the trials its jobs made, each with its samples numbered
0..n-1 in time order and its own job's target, and every stream of a console must have seen
the same job, sample and trial events of that console's jobs (none of the other's), with
one sample event per stored sample. The report gives the requests, errors, p50/p99 latency,
the largest gap between SSE state events, and the trials and samples per rig.

    python -m benchmarks multirig                 # 40 readers, 8 streams, 2 posters, 60 s
    python -m benchmarks multirig --quick         # the test's mix (tests/server)
    python -m benchmarks multirig --database-url postgresql+psycopg://...   # a real server

Without --database-url it starts a throwaway cluster (benchmarks/pg_cluster.py).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import gc
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from benchmarks.pg_cluster import PostgresCluster, free_port

API = "/api/v1"
REPO = Path(__file__).resolve().parents[1]
RIGS = ("rig-a", "rig-b")
START_TIMEOUT_S = 180.0
JOB_TIMEOUT_S = 120.0
POLL_S = 0.05
STREAM_EVENTS = ("job", "sample", "trial", "estop")
NEAREST = re.compile(r"nearest reachable point is \(([-\d.]+), ([-\d.]+)\) mm")
MID_PRESSURES = (0.25, 0.75)  # targets: where both chambers were in this part of their range
ROUTE_IDS = re.compile(r"/\d+")
REFUSED = "UnreachableTargetError"  # outside the model's own workspace: the job fails early


@dataclass(frozen=True)
class LoadMix:
    """The clients, in total over both consoles, and how long they run."""

    readers: int = 40
    streams: int = 8
    posters: int = 2
    duration_s: float = 60.0
    trial_steps: int = 20
    collect_sizes: tuple[int, ...] = (150, 150)
    in_flight_per_poster: int = 2
    warmup_targets: int = 8
    estop_at_end: bool = False  # after the load: POST /estop, then its reset, on each console


FULL = LoadMix()
QUICK = LoadMix(readers=6, streams=4, posters=2, duration_s=8.0, trial_steps=6,
                collect_sizes=(60, 60), warmup_targets=4)


@dataclass
class Report:
    rigs: tuple[str, ...] = RIGS
    requests: int = 0
    errors: list[str] = field(default_factory=list)
    latencies_ms: list[float] = field(default_factory=list)
    kinds: list[str] = field(default_factory=list)  # each request's route, beside its latency
    max_state_gap_s: float = 0.0
    jobs: dict[str, int] = field(default_factory=dict)
    refused: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    trials: dict[str, int] = field(default_factory=dict)
    samples: dict[str, int] = field(default_factory=dict)
    load_samples: dict[str, int] = field(default_factory=dict)  # of the load's trials
    stream_events: dict[str, str] = field(default_factory=dict)  # per rig: what each saw
    phases_s: dict[str, float] = field(default_factory=dict)  # wall time of each step
    problems: list[str] = field(default_factory=list)

    def percentile_ms(self, q: float) -> float:
        return float(np.percentile(self.latencies_ms, q)) if self.latencies_ms else float("nan")

    def slowest(self) -> str:
        """How the requests slower than p99 divide among the routes."""
        p99 = self.percentile_ms(99)
        slow = Counter(k for k, ms in zip(self.kinds, self.latencies_ms, strict=True)
                       if ms > p99)
        return ", ".join(f"{n} {kind}" for kind, n in slow.most_common()) or "none"

    def lines(self) -> list[str]:
        per_rig = ", ".join(f"{rig}: {self.jobs.get(rig, 0)} jobs, warm-up included "
                            f"({self.refused[rig]} load targets refused by the model), "
                            f"{self.trials.get(rig, 0)} trials, {self.samples.get(rig, 0)} "
                            "samples" for rig in self.rigs)
        return [
            f"requests {self.requests}, errors {len(self.errors)}"
            + (f" (first: {self.errors[0]})" if self.errors else ""),
            f"latency p50 {self.percentile_ms(50):.0f} ms, p99 {self.percentile_ms(99):.0f} ms,"
            f" max {max(self.latencies_ms, default=float('nan')):.0f} ms",
            f"slowest 1 %, by route: {self.slowest()}",
            f"largest gap between SSE state events {self.max_state_gap_s:.2f} s",
            *(f"streams on {rig}: {seen}" for rig, seen in self.stream_events.items()),
            per_rig,
            "phases: " + ", ".join(f"{k} {v:.1f} s" for k, v in self.phases_s.items()),
            "checks: " + ("all passed" if not self.problems else "; ".join(self.problems)),
        ]


# --------------------------------------------------------------------- the consoles
@dataclass
class ConsoleProcess:
    rig: str
    port: int
    process: subprocess.Popen
    log_path: Path

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def log_tail(self) -> str:
        return self.log_path.read_text(errors="replace")[-3000:]


def start_console(rig: str, seed: int, database_url: str, artifact_dir: Path, root: Path,
                  mix: LoadMix, extra_env: dict[str, str] | None = None) -> ConsoleProcess:
    """`catheter serve` for one simulated rig (no 3D console, no first-start training);
    `extra_env` adds or overrides settings."""
    port = free_port()
    env = {**os.environ, "CATHETER_DATABASE_URL": database_url, "CATHETER_RIG_ID": rig,
           "CATHETER_ARTIFACT_DIR": str(artifact_dir), "CATHETER_DATA_DIR": str(root / rig),
           "CATHETER_RIG_SEED": str(seed), "CATHETER_TRIAL_STEPS": str(mix.trial_steps),
           "CATHETER_SCENE_ENABLED": "false", "CATHETER_BOOTSTRAP": "off",
           "CATHETER_PORT": str(port), "CATHETER_HOST": "127.0.0.1", **(extra_env or {})}
    env.pop("CATHETER_ENV_FILE", None)
    log_path = root / f"{rig}.log"
    with log_path.open("w") as log:
        process = subprocess.Popen([sys.executable, "-m", "server.cli", "serve"], cwd=REPO,
                                   env=env, stdout=log, stderr=subprocess.STDOUT)
    return ConsoleProcess(rig, port, process, log_path)


def stop_consoles(consoles: list[ConsoleProcess]) -> None:
    """Ctrl-C to each at once (uvicorn's graceful shutdown: the worker zeroes the rig), then
    a kill for any still running after 30 s."""
    for console in consoles:
        if console.process.poll() is None:
            console.process.send_signal(signal.SIGINT)
    for console in consoles:
        try:
            console.process.wait(30)
        except subprocess.TimeoutExpired:
            console.process.kill()
            console.process.wait()


async def wait_up(http: httpx.AsyncClient, console: ConsoleProcess) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if console.process.poll() is not None:
            raise RuntimeError(f"console {console.rig} exited with "
                               f"{console.process.returncode}:\n{console.log_tail()}")
        with contextlib.suppress(httpx.TransportError):
            if (await http.get(f"{API}/health")).status_code == 200:
                return
        await asyncio.sleep(0.2)
    raise RuntimeError(f"console {console.rig} did not start:\n{console.log_tail()}")


async def finished_job(http: httpx.AsyncClient, job_id: int) -> dict[str, Any]:
    deadline = time.monotonic() + JOB_TIMEOUT_S
    while time.monotonic() < deadline:
        job = (await http.get(f"{API}/jobs/{job_id}")).json()
        if job["state"] not in ("queued", "running"):
            return job
        await asyncio.sleep(POLL_S)
    raise RuntimeError(f"job {job_id} did not finish within {JOB_TIMEOUT_S:.0f} s")


async def run_job(http: httpx.AsyncClient, path: str, body: dict) -> dict[str, Any]:
    r = await http.post(f"{API}/{path}", json=body)
    if r.status_code != 202:
        raise RuntimeError(f"POST {path}: {r.status_code} {r.text}")
    job = await finished_job(http, r.json()["id"])
    if job["state"] != "succeeded":
        raise RuntimeError(f"{path} job {job['id']} {job['state']}: {job['error']}")
    return job


async def prepare(http: httpx.AsyncClient, mix: LoadMix, seed: int) -> int:
    """Collect a dataset and train an active SSM model on this rig; the dataset's id."""
    job = await run_job(http, "datasets/collect",
                        {"trial_sizes": list(mix.collect_sizes), "seed": seed})
    dataset_id = job["result"]["dataset_id"]
    await run_job(http, "models/train", {"dataset_id": dataset_id, "kind": "ssm",
                                         "activate": True})
    return dataset_id


def candidate_targets(database_url: str, artifact_dir: Path, dataset_id: int, rig: str,
                      n: int, seed: int) -> list[dict[str, float]]:
    """Tip positions the rig measured while collecting (stage at 0 mm) with both chambers in
    the middle of their pressure range: inside the measured workspace, though not always
    inside the model's own (warm_up settles that)."""
    from hardware.dataset import Dataset
    from server.db import catalog
    from server.db.engine import Database

    db = Database.from_url(database_url, rig_id=rig)
    try:
        with db.session() as s:
            path = catalog.get_dataset(s, dataset_id).path
    finally:
        db.dispose()
    dataset = Dataset.load(artifact_dir / path)
    xy = np.column_stack([dataset.column("x_mm") - dataset.column("stage_mm"),
                          dataset.column("y_mm")])
    middle = np.ones(len(xy), dtype=bool)
    for column in dataset.input_columns:
        p = dataset.column(column)
        low, high = np.quantile(p, MID_PRESSURES)
        middle &= (p >= low) & (p <= high)
    xy = xy[middle] if middle.any() else xy
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    picked = xy[rng.choice(len(xy), n, replace=len(xy) < n)]
    return [{"x_mm": float(x), "y_mm": float(y)} for x, y in picked]


async def warm_up(http: httpx.AsyncClient, candidates: list[dict[str, float]],
                  warmup_jobs: list[int]) -> list[dict[str, float]]:
    """The targets the rig's model takes: each candidate is run once, and one the model
    refuses, at submit (422) or in the job, is replaced by the nearest point the refusal
    names, and tried once more. The load then posts these, so that its trials move the rig
    instead of failing at the first plan; the warm-up's jobs are checked with the rest."""
    confirmed = []
    for target in candidates:
        for _ in range(2):
            r = await http.post(f"{API}/jobs", json={"target": target, "controller": "ssm"})
            if r.status_code == 422:  # outside the model's reach: try the nearest point it names
                nearest_xy = r.json().get("nearest")
                if nearest_xy is None:
                    break
                target = {"x_mm": float(nearest_xy[0]), "y_mm": float(nearest_xy[1])}
                continue
            if r.status_code != 202:
                raise RuntimeError(f"warm-up trial refused at submit: {r.status_code} {r.text}")
            warmup_jobs.append(r.json()["id"])
            job = await finished_job(http, r.json()["id"])
            if job["state"] == "succeeded":
                confirmed.append(target)
                break
            nearest = NEAREST.search(job["error"] or "")
            if nearest is None:
                raise RuntimeError(f"warm-up trial {job['id']} {job['state']}: {job['error']}")
            target = {"x_mm": float(nearest[1]), "y_mm": float(nearest[2])}
    if not confirmed:
        raise RuntimeError("the model took none of the warm-up targets")
    return confirmed


# --------------------------------------------------------------------- the load
@dataclass
class Load:
    """What the clients saw, filled in as they run."""

    report: Report
    stop: asyncio.Event = field(default_factory=asyncio.Event)
    accepted: dict[str, list[int]] = field(default_factory=lambda: defaultdict(list))
    warmup: dict[str, list[int]] = field(default_factory=lambda: defaultdict(list))
    targets: dict[int, dict[str, float]] = field(default_factory=dict)
    latest_trial: dict[str, int] = field(default_factory=dict)
    streams: dict[str, list[list[dict[str, Any]]]] = field(
        default_factory=lambda: defaultdict(list))
    latched: set[str] = field(default_factory=set)

    async def timed(self, http: httpx.AsyncClient, method: str, url: str,
                    **kwargs: Any) -> httpx.Response | None:
        started = time.perf_counter()
        try:
            r = await http.request(method, url, **kwargs)
        except httpx.HTTPError as e:
            self.report.errors.append(f"{method} {url}: {type(e).__name__}: {e}")
            return None
        finally:
            self.report.requests += 1
        self.report.latencies_ms.append(1e3 * (time.perf_counter() - started))
        self.report.kinds.append(f"{method} {ROUTE_IDS.sub('/{id}', url.partition('?')[0])}"
                                 + ("?" if "?" in url else ""))
        if r.status_code >= 500 or (r.status_code >= 400 and r.status_code not in (409,)):
            self.report.errors.append(f"{method} {url}: {r.status_code} {r.text[:200]}")
        return r

    async def reader(self, http: httpx.AsyncClient, rig: str, k: int) -> None:
        """Health, the lists (all rigs' and this rig's), a recent trial and its CSV."""
        mine = f"{API}/trials?limit=20&rig={rig}"
        while not self.stop.is_set():
            trial = self.latest_trial.get(rig)
            recent = [f"{API}/health"] if trial is None else [
                f"{API}/trials/{trial}", f"{API}/trials/{trial}/samples.csv"]
            urls = [f"{API}/health", f"{API}/trials?limit=20", f"{API}/jobs?limit=20", mine,
                    f"{API}/jobs?state=running&rig={rig}", *recent]
            k += 1
            url = urls[k % len(urls)]
            r = await self.timed(http, "GET", url)
            if url == mine and r is not None and r.status_code == 200 and r.json()["items"]:
                self.latest_trial[rig] = r.json()["items"][0]["id"]
            if url.endswith("/health") and r is not None and r.status_code == 200:
                self._note_latch(rig, r.json())

    def _note_latch(self, rig: str, health: dict[str, Any]) -> None:
        """A latch nobody asked for (the firmware's watchdog, say) stops the posters' jobs
        (each is refused with 409 until a reset): the report says when and why."""
        if health["estop_latched"] and rig not in self.latched:
            self.latched.add(rig)
            self.report.problems.append(
                f"{rig} latched during the load ({health['latch_reason']}, at "
                f"{health['latched_at']})")

    async def poster(self, http: httpx.AsyncClient, rig: str,
                     targets: list[dict[str, float]], in_flight: int) -> None:
        pending: list[int] = []
        k = 0
        while not self.stop.is_set():
            pending = [j for j in pending if not await self._finished(http, j)]
            if len(pending) >= in_flight:
                await asyncio.sleep(POLL_S)
                continue
            target = targets[k % len(targets)]
            k += 1
            r = await self.timed(http, "POST", f"{API}/jobs",
                                 json={"target": target, "controller": "ssm"})
            if r is not None and r.status_code == 202:
                job_id = r.json()["id"]
                self.accepted[rig].append(job_id)
                self.targets[job_id] = target
                pending.append(job_id)
            else:
                await asyncio.sleep(0.2)  # busy (409): the queue is full

    async def _finished(self, http: httpx.AsyncClient, job_id: int) -> bool:
        r = await self.timed(http, "GET", f"{API}/jobs/{job_id}")
        return r is not None and r.status_code == 200 and r.json()["state"] not in (
            "queued", "running")

    async def stream(self, http: httpx.AsyncClient, rig: str, connected: asyncio.Event,
                     done: asyncio.Event) -> None:
        """Every event until `done`; the largest gap between state events."""
        events: list[dict[str, Any]] = []
        self.streams[rig].append(events)
        last_state: float | None = None
        event_type = None
        try:
            async with http.stream("GET", f"{API}/stream", timeout=None) as r:
                async for line in r.aiter_lines():
                    if line.startswith("event: "):
                        event_type = line.removeprefix("event: ")
                    elif line.startswith("data: ") and event_type == "state":
                        now = time.monotonic()
                        if last_state is not None:
                            self.report.max_state_gap_s = max(self.report.max_state_gap_s,
                                                              now - last_state)
                        last_state = now
                        connected.set()
                    elif line.startswith("data: ") and event_type in STREAM_EVENTS:
                        events.append({"event": event_type, **json.loads(line[6:])})
                    if done.is_set():
                        return
        except httpx.HTTPError as e:
            self.report.errors.append(f"stream on {rig}: {type(e).__name__}: {e}")


async def estop_and_reset(http: httpx.AsyncClient) -> None:
    """Latch and unlatch once (no job is running): every stream must see both events."""
    r = await http.post(f"{API}/estop")
    if r.status_code != 200:
        raise RuntimeError(f"POST /estop: {r.status_code} {r.text}")
    deadline = time.monotonic() + JOB_TIMEOUT_S
    while (r := await http.post(f"{API}/estop/reset")).status_code == 409 \
            and time.monotonic() < deadline:  # a job still stopping
        await asyncio.sleep(POLL_S)
    if r.status_code != 200:
        raise RuntimeError(f"POST /estop/reset: {r.status_code} {r.text}")


def spread(total: int, consoles: int) -> list[int]:
    """`total` clients over `consoles`, as evenly as possible (the first ones get more)."""
    return [total // consoles + (i < total % consoles) for i in range(consoles)]


async def drive(consoles: list[ConsoleProcess], mix: LoadMix, database_url: str,
                artifact_dir: Path) -> Load:
    limits = httpx.Limits(max_connections=mix.streams + mix.posters + 8)
    clients = {c.rig: httpx.AsyncClient(base_url=c.url, timeout=60.0, limits=limits)
               for c in consoles}
    # A client (one connection) per reader, as 40 dashboards would be: httpx's pool scans
    # all its connections on every request, which made one shared pool of 58 the load
    # generator's largest cost (docs/benchmarks.md, api_load).
    own: list[httpx.AsyncClient] = []

    def reader_client(console: ConsoleProcess) -> httpx.AsyncClient:
        own.append(httpx.AsyncClient(base_url=console.url, timeout=60.0))
        return own[-1]
    report = Report(rigs=tuple(c.rig for c in consoles))
    clock = time.perf_counter()

    def phase(name: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        report.phases_s[name] = now - clock
        clock = now

    try:
        await asyncio.gather(*(wait_up(clients[c.rig], c) for c in consoles))
        phase("start")
        datasets = await asyncio.gather(*(prepare(clients[c.rig], mix, seed)
                                          for seed, c in enumerate(consoles, 1)))
        phase("collect+train")
        load = Load(report)
        candidates = {c.rig: candidate_targets(database_url, artifact_dir, d, c.rig,
                                               mix.warmup_targets, seed)
                      for seed, (c, d) in enumerate(zip(consoles, datasets, strict=True), 1)}
        confirmed = await asyncio.gather(*(warm_up(clients[c.rig], candidates[c.rig],
                                                   load.warmup[c.rig]) for c in consoles))
        targets = {c.rig: t for c, t in zip(consoles, confirmed, strict=True)}
        phase("warm-up")
        # What the set-up left (numpy, the store, the dataset) out of the collector's full
        # passes: they stopped all the clients at once for 60 to 240 ms each at load 7
        # (docs/benchmarks.md), which the readers' latencies then counted.
        gc.collect()
        gc.freeze()
        done = asyncio.Event()
        n = len(consoles)
        streams = []
        for c, count in zip(consoles, spread(mix.streams, n), strict=True):
            for _ in range(count):
                connected = asyncio.Event()
                streams.append((asyncio.create_task(
                    load.stream(clients[c.rig], c.rig, connected, done)), connected))
        await asyncio.wait_for(asyncio.gather(*(e.wait() for _, e in streams)), 60)
        workers = [asyncio.create_task(load.reader(reader_client(c), c.rig, k))
                   for c, count in zip(consoles, spread(mix.readers, n), strict=True)
                   for k in range(count)]
        workers += [asyncio.create_task(load.poster(clients[c.rig], c.rig, targets[c.rig],
                                                    mix.in_flight_per_poster))
                    for c, count in zip(consoles, spread(mix.posters, n), strict=True)
                    for _ in range(count)]
        await asyncio.sleep(mix.duration_s)
        load.stop.set()
        await asyncio.gather(*workers)
        gc.unfreeze()
        phase("load")
        for rig, job_ids in load.accepted.items():
            for job_id in job_ids:
                job = await finished_job(clients[rig], job_id)
                if job["state"] == "failed" and REFUSED in (job["error"] or ""):
                    load.report.refused[rig] += 1
                elif job["state"] != "succeeded":
                    load.report.problems.append(f"job {job_id} on {rig} {job['state']}: "
                                                f"{job['error']}")
        if mix.estop_at_end:
            await asyncio.gather(*(estop_and_reset(clients[c.rig]) for c in consoles))
        await asyncio.sleep(1.0)  # the streams' last events
        done.set()
        await asyncio.sleep(1.0)  # a state event ends each stream's read
        for task, _ in streams:
            task.cancel()
        await asyncio.gather(*(t for t, _ in streams), return_exceptions=True)
        phase("drain")
        return load
    finally:
        for client in (*clients.values(), *own):
            await client.aclose()


# --------------------------------------------------------------------- the checks
def check_store(load: Load, database_url: str) -> None:
    """Per rig: the trials its accepted jobs made, nothing else, samples 0..n-1 in order."""
    from sqlalchemy import select

    from server.db.engine import Database
    from server.db.tables import TrialRow, TrialSampleRow

    report = load.report
    db = Database.from_url(database_url, rig_id="checker")
    try:
        with db.session() as s:
            trials = list(s.scalars(select(TrialRow).order_by(TrialRow.id)))
            samples: dict[int, list[TrialSampleRow]] = defaultdict(list)
            for row in s.scalars(select(TrialSampleRow).order_by(TrialSampleRow.id)):
                samples[row.trial_id].append(row)
    finally:
        db.dispose()
    by_rig: dict[str, list[TrialRow]] = defaultdict(list)
    for trial in trials:
        by_rig[trial.rig_id].append(trial)
    for rig in report.rigs:
        loaded = set(load.accepted.get(rig, []))
        accepted = loaded | set(load.warmup.get(rig, []))
        mine = [t for t in by_rig.get(rig, []) if t.job_id is not None]
        report.jobs[rig] = len(accepted)
        report.trials[rig] = len(mine)
        report.samples[rig] = sum(len(samples[t.id]) for t in mine)
        report.load_samples[rig] = sum(len(samples[t.id]) for t in mine if t.job_id in loaded)
        made = {t.job_id for t in mine}
        if made != accepted:
            report.problems.append(f"{rig}: {len(accepted - made)} accepted jobs without a "
                                   f"trial, {len(made - accepted)} trials of other jobs")
        if len(made) != len(mine):
            report.problems.append(f"{rig}: a job made more than one trial")
        for trial in mine:
            report.problems.extend(_trial_problems(trial, samples[trial.id],
                                                   load.targets.get(trial.job_id)))
    strangers = set(by_rig) - set(report.rigs)
    if strangers:
        report.problems.append(f"trials of unknown rigs: {sorted(strangers)}")


def _trial_problems(trial: Any, samples: list[Any], target: dict[str, float] | None
                    ) -> list[str]:
    problems = []
    name = f"trial {trial.id} ({trial.rig_id}, job {trial.job_id})"
    refused = trial.status == "failed" and REFUSED in (trial.error or "")
    if trial.status != "succeeded" and not refused:
        problems.append(f"{name} is {trial.status}")
    seqs = [x.seq for x in samples]
    if seqs != list(range(len(samples))):
        problems.append(f"{name}: samples stored out of sequence {seqs[:10]}...")
    times = [x.time_s for x in samples]
    if times != sorted(times):
        problems.append(f"{name}: sample times go backwards")
    phases = [x.phase for x in samples]
    moves = 0 if refused else trial.steps  # a refused target fails before the first move
    if not phases or phases[0] != "initial" or phases.count("move") != moves:
        problems.append(f"{name}: phases {phases[:5]}... (expected initial, {moves} moves)")
    if target is not None and (trial.target_x_mm, trial.target_y_mm) != (
            target["x_mm"], target["y_mm"]):
        problems.append(f"{name}: target {trial.target_x_mm, trial.target_y_mm} is not its "
                        f"job's {target}")
    return problems


def check_streams(load: Load, estops: int = 0) -> None:
    """Each console's streams saw the same events of its jobs, one per stored sample, and
    its `estops` e-stop events (latched and reset count one each)."""
    report = load.report
    for rig, streams in load.streams.items():
        mine = set(load.accepted.get(rig, []))
        others = {j for r, jobs in load.accepted.items() if r != rig for j in jobs}
        seen = []
        for events in streams:
            keyed = [(e["event"], e.get("job_id"), e.get("trial_id"), e.get("seq"),
                      e.get("state") or e.get("status") or e.get("latched"), e.get("progress"))
                     for e in events if e.get("job_id") in mine or e["event"] == "estop"]
            seen.append(keyed)
            if any(e.get("job_id") in others for e in events):
                report.problems.append(f"a stream on {rig} saw another rig's jobs")
        if any(s != seen[0] for s in seen[1:]):
            report.problems.append(f"the streams on {rig} saw different events "
                                   f"({[len(s) for s in seen]})")
        kinds = Counter(key[0] for key in seen[0]) if seen else Counter()
        report.stream_events[rig] = (
            f"{len(seen)} streams, each {sum(kinds.values())} events of this rig's load ("
            + ", ".join(f"{kinds[k]} {k}" for k in STREAM_EVENTS) + ")"
            + (", all the same" if all(s == seen[0] for s in seen) else ", NOT the same"))
        if kinds["estop"] != estops:
            report.problems.append(f"streams on {rig}: {kinds['estop']} estop events, "
                                   f"expected {estops}")
        samples = kinds["sample"]
        if samples != report.load_samples.get(rig, 0):
            report.problems.append(f"streams on {rig}: {samples} sample events for "
                                   f"{report.load_samples.get(rig, 0)} stored samples")


# --------------------------------------------------------------------- the run
def run(mix: LoadMix, database_url: str | None = None, rigs: tuple[str, ...] = RIGS,
        sqlite: bool = False, extra_env: dict[str, str] | None = None) -> Report:
    """Start a console per rig on `database_url` (else a throwaway PostgreSQL cluster, or
    with `sqlite` the embedded store) with the settings `extra_env` adds, load, check."""
    with tempfile.TemporaryDirectory(prefix="bench-multirig-") as tmp, \
            contextlib.ExitStack() as stack:
        root = Path(tmp)
        if sqlite:
            database_url = f"sqlite:///{root / 'console.db'}"
        elif database_url is None:
            cluster = stack.enter_context(PostgresCluster.start())
            database_url = cluster.create_database("multirig")
        artifact_dir = root / "shared-artifacts"
        consoles = [start_console(rig, seed, database_url, artifact_dir, root, mix, extra_env)
                    for seed, rig in enumerate(rigs, 1)]
        try:
            # A loop of its own, in a thread of its own: the caller may run one already
            # (pytest with playwright's sync API does).
            with ThreadPoolExecutor(1) as loop_thread:
                load = loop_thread.submit(lambda: asyncio.run(
                    drive(consoles, mix, database_url, artifact_dir))).result()
        except BaseException:
            stop_consoles(consoles)
            for console in consoles:
                print(f"--- {console.rig} log:\n{console.log_tail()}", file=sys.stderr)
            raise
        stopping = time.perf_counter()
        stop_consoles(consoles)
        load.report.phases_s["stop"] = time.perf_counter() - stopping
        check_store(load, database_url)
        check_streams(load, estops=2 if mix.estop_at_end else 0)
        for console in consoles:
            if console.process.returncode != 0:
                load.report.problems.append(f"console {console.rig} exited with "
                                            f"{console.process.returncode}")
            if load.report.errors or load.report.problems:  # what the console said of it
                print(f"--- {console.rig} log:\n{console.log_tail()}", file=sys.stderr)
        return load.report


def one_consoles_share(mix: LoadMix) -> LoadMix:
    """Half the clients: what each of the two consoles gets."""
    return replace(mix, readers=mix.readers // 2, streams=mix.streams // 2,
                   posters=max(1, mix.posters // 2))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").partition("\n")[0])
    parser.add_argument("--quick", action="store_true", help="the test's small mix")
    parser.add_argument("--database-url", default=None,
                        help="an empty PostgreSQL database (default: a throwaway cluster)")
    parser.add_argument("--duration-s", type=float, default=None)
    parser.add_argument("--no-baseline", action="store_true",
                        help="skip the baseline: one console on SQLite with half the clients")
    args = parser.parse_args(argv or [])
    mix = QUICK if args.quick else FULL
    if args.duration_s is not None:
        mix = replace(mix, duration_s=args.duration_s)
    runs = [("two consoles, one PostgreSQL store", mix, {"database_url": args.database_url})]
    if not args.no_baseline:
        runs.append(("baseline: one console, SQLite, half the clients",
                     one_consoles_share(mix), {"rigs": RIGS[:1], "sqlite": True}))
    reports = []
    for title, run_mix, options in runs:
        print(f"== {title}: {run_mix.readers} readers, {run_mix.streams} SSE streams, "
              f"{run_mix.posters} posters, {run_mix.duration_s:.0f} s, {run_mix.trial_steps} "
              "steps per trial")
        started = time.perf_counter()
        reports.append(run(run_mix, **options))
        print("\n".join(reports[-1].lines()))
        print(f"wall time {time.perf_counter() - started:.0f} s (setup and checks included)")
    if len(reports) == 2:
        shared, alone = reports
        p50, p99 = (shared.percentile_ms(q) / alone.percentile_ms(q) for q in (50, 99))
        per_console = sum(shared.trials.values()) / len(shared.rigs)
        print(f"ratio shared / baseline: p50 {p50:.2f}, p99 {p99:.2f}, trials per console "
              f"{per_console / max(1, sum(alone.trials.values())):.2f}")
    if any(r.errors or r.problems for r in reports):
        sys.exit(1)


if __name__ == "__main__":
    main(sys.argv[1:])
