"""What each read of the load mix costs the console alone: latency and the console's CPU per
request, with the read cache on (the console as it is) and off (the baseline: every read
from the store, as before issue 13's caching), in the same run.

Two consoles (`catheter serve`, simulated bench, SQLite, no 3D console) start side by side,
one with ``CATHETER_READ_CACHE=false``; each collects a small dataset, trains an SSM model
and runs a few trials. Then, one endpoint at a time and one console at a time (the other is
idle), a single client sends `requests` sequential GETs: the latency is the client's, the
CPU is the console process's own (user + system, from /proc) over those requests, less what
the console burns idle over the same time (its worker's status refresh and the firmware
emulator's threads, measured before). CPU per request is what bounds the throughput of 40
closed-loop readers on 2 cores, and it is less disturbed by other jobs on the machine than
the latency is.

    python -m benchmarks api_reads                  # 300 requests per endpoint and console
    python -m benchmarks api_reads --requests 100
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import httpx
import numpy as np

from benchmarks.bench_multirig import (
    API,
    QUICK,
    ConsoleProcess,
    candidate_targets,
    finished_job,
    prepare,
    start_console,
    stop_consoles,
    wait_up,
    warm_up,
)

CONFIGS = {"baseline (cache off)": {"CATHETER_READ_CACHE": "false"},
           "cache on": {"CATHETER_READ_CACHE": "true"}}
MIX = replace(QUICK, trial_steps=20, warmup_targets=4)
IDLE_S = 3.0
TICKS_S = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    """User + system CPU time of process `pid` so far (all its threads)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / TICKS_S


@dataclass
class Timing:
    latencies_ms: list[float]
    cpu_ms_per_request: float

    def line(self) -> str:
        p50, p99 = np.percentile(self.latencies_ms, [50, 99])
        return (f"p50 {p50:6.2f} ms, p99 {p99:6.2f} ms, console CPU "
                f"{self.cpu_ms_per_request:6.2f} ms/request")


def endpoints(rig: str, trial_id: int, job_id: int) -> dict[str, str]:
    return {"health": f"{API}/health",
            "trials?limit=20": f"{API}/trials?limit=20",
            "trials?limit=20&rig": f"{API}/trials?limit=20&rig={rig}",
            "jobs?limit=20": f"{API}/jobs?limit=20",
            "jobs?state=running&rig": f"{API}/jobs?state=running&rig={rig}",
            "jobs/{id}": f"{API}/jobs/{job_id}",
            "trials/{id}": f"{API}/trials/{trial_id}",
            "trials/{id}/samples.csv": f"{API}/trials/{trial_id}/samples.csv"}


async def idle_rate(console: ConsoleProcess) -> float:
    """CPU seconds per second the console spends with no request."""
    start, started = cpu_s(console.process.pid), time.perf_counter()
    await asyncio.sleep(IDLE_S)
    return (cpu_s(console.process.pid) - start) / (time.perf_counter() - started)


async def time_endpoint(http: httpx.AsyncClient, console: ConsoleProcess, url: str,
                        requests: int, idle: float) -> Timing:
    for _ in range(5):  # warm: the first answer fills a cache; the rest are what repeats
        (await http.get(url)).raise_for_status()
    latencies = []
    start, started = cpu_s(console.process.pid), time.perf_counter()
    for _ in range(requests):
        t0 = time.perf_counter()
        r = await http.get(url)
        latencies.append(1e3 * (time.perf_counter() - t0))
        r.raise_for_status()
    busy = cpu_s(console.process.pid) - start - idle * (time.perf_counter() - started)
    return Timing(latencies, 1e3 * max(busy, 0.0) / requests)


async def set_up(http: httpx.AsyncClient, console: ConsoleProcess, root: Path,
                 seed: int) -> tuple[int, int]:
    """A dataset, a model and a few finished trials; the newest trial's and job's ids."""
    await wait_up(http, console)
    dataset_id = await prepare(http, MIX, seed)
    url = f"sqlite:///{root / console.rig / 'console.db'}"
    candidates = candidate_targets(url, root / console.rig / "artifacts", dataset_id, console.rig,
                                   MIX.warmup_targets, seed)
    jobs: list[int] = []
    await warm_up(http, candidates, jobs)
    job = await finished_job(http, jobs[-1])
    return job["result"]["trial_id"], job["id"]


async def measure(consoles: list[tuple[str, ConsoleProcess]], root: Path, requests: int
                  ) -> dict[str, dict[str, Timing]]:
    clients = {label: httpx.AsyncClient(base_url=c.url, timeout=60.0) for label, c in consoles}
    try:
        ids = await asyncio.gather(*(set_up(clients[label], c, root, seed)
                                     for seed, (label, c) in enumerate(consoles, 1)))
        idle = {label: await idle_rate(c) for label, c in consoles}
        for label, _ in consoles:
            print(f"{label}: idle console CPU {1e3 * idle[label]:.0f} ms/s")
        results: dict[str, dict[str, Timing]] = {label: {} for label, _ in consoles}
        names = endpoints(consoles[0][1].rig, *ids[0])
        for name in names:
            for (label, console), (trial_id, job_id) in zip(consoles, ids, strict=True):
                url = endpoints(console.rig, trial_id, job_id)[name]
                results[label][name] = await time_endpoint(clients[label], console, url,
                                                           requests, idle[label])
        return results
    finally:
        for client in clients.values():
            await client.aclose()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").partition("\n")[0])
    parser.add_argument("--requests", type=int, default=300, help="per endpoint and console")
    args = parser.parse_args(argv or [])
    with tempfile.TemporaryDirectory(prefix="bench-api-reads-") as tmp:
        root = Path(tmp)
        consoles = []
        for seed, (label, env) in enumerate(CONFIGS.items(), 1):
            rig = f"reads-{seed}"
            url = f"sqlite:///{root / rig / 'console.db'}"
            consoles.append((label, start_console(rig, seed, url, root / rig / "artifacts",
                                                  root, MIX, extra_env=env)))
        try:
            results = asyncio.run(measure(consoles, root, args.requests))
        finally:
            stop_consoles([c for _, c in consoles])
    base_label, new_label = CONFIGS
    for name in results[base_label]:
        base, new = results[base_label][name], results[new_label][name]
        print(f"{name}:")
        print(f"  {base_label:>20}: {base.line()}")
        print(f"  {new_label:>20}: {new.line()}")
        cpu_ratio = base.cpu_ms_per_request / max(new.cpu_ms_per_request, 1e-9)
        p50_ratio = np.median(base.latencies_ms) / np.median(new.latencies_ms)
        print(f"  {'ratio':>20}: CPU {cpu_ratio:.1f}x, p50 {p50_ratio:.1f}x")


if __name__ == "__main__":
    main(sys.argv[1:])
