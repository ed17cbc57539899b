"""The API under load for 60 s: one console (`catheter serve`, the simulated bench, its
embedded SQLite store) with 40 readers, 8 SSE streams and 2 posters of trial jobs.

The readers cycle through health, the trial and job lists and a recent trial with its
samples CSV; each poster keeps two trials in flight. After the load the console is
e-stopped and reset once (no job running), so the streams carry estop events too. The
report gives the requests, the errors (a transport error or any 4xx/5xx but the queue's
409), p50/p99/max latency, the largest gap between SSE state events, and what each stream
saw: every stream must have got the same job, sample, trial and estop events, one sample
event per stored sample (none dropped). Goals: 0 errors, p99 <= 250 ms.

The baseline, in the same run: the same console with one reader alone (no streams, no
posters), for the ratio of the loaded latencies to the unloaded ones. With
``--compare-cache`` the same load runs first with the read cache off
(``CATHETER_READ_CACHE=false``: every read from the store, as before issue 13's cache), for
the ratio of the two. The load generator's own CPU (this process's, over the load) is
reported beside: on 2 cores it competes with the console.

    python -m benchmarks api_load                  # 60 s, then the 15 s baseline
    python -m benchmarks api_load --duration-s 20  # shorter
    python -m benchmarks api_load --duration-s 20 --compare-cache --no-baseline

The clients and their checks are benchmarks/bench_multirig.py's (which runs the same mix
on two consoles sharing a PostgreSQL store).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace

from benchmarks.bench_multirig import LoadMix, Report, run

RIG = "bench-rig"
LOAD = LoadMix(readers=40, streams=8, posters=2, duration_s=60.0, estop_at_end=True)
BASELINE = replace(LOAD, readers=1, streams=0, posters=0, duration_s=15.0, estop_at_end=False)
P99_GOAL_MS = 250.0


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").partition("\n")[0])
    parser.add_argument("--duration-s", type=float, default=LOAD.duration_s)
    parser.add_argument("--no-baseline", action="store_true")
    parser.add_argument("--compare-cache", action="store_true",
                        help="run the load with the read cache off first")
    args = parser.parse_args(argv or [])
    load = replace(LOAD, duration_s=args.duration_s)
    runs = [("load", load, {})]
    if args.compare_cache:
        runs.insert(0, ("load, read cache off", load, {"CATHETER_READ_CACHE": "false"}))
    if not args.no_baseline:
        runs.append(("baseline: one reader alone", BASELINE, {}))
    reports: dict[str, Report] = {}
    for title, mix, env in runs:
        print(f"== {title}: {mix.readers} readers, {mix.streams} SSE streams, {mix.posters} "
              f"posters, {mix.duration_s:.0f} s, {mix.trial_steps} steps per trial")
        started, cpu = time.perf_counter(), time.process_time()
        reports[title] = run(mix, rigs=(RIG,), sqlite=True, extra_env=env)
        print("\n".join(reports[title].lines()))
        print(f"wall time {time.perf_counter() - started:.0f} s (setup and checks included), "
              f"load generator CPU {time.process_time() - cpu:.0f} s (setup included)")
    loaded = reports["load"]
    for title in ("load, read cache off", "baseline: one reader alone"):
        if title in reports:
            other = reports[title]
            p50, p99 = (loaded.percentile_ms(q) / other.percentile_ms(q) for q in (50, 99))
            print(f"ratio load / {title}: p50 {p50:.2f}, p99 {p99:.2f}")
    met = not loaded.errors and loaded.percentile_ms(99) <= P99_GOAL_MS
    print(f"goals (0 errors, p99 <= {P99_GOAL_MS:.0f} ms): {'met' if met else 'NOT met'}")
    if any(r.errors or r.problems for r in reports.values()):
        sys.exit(1)


if __name__ == "__main__":
    main(sys.argv[1:])
