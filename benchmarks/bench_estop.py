"""E-stop latency: from the REST request to the VENT line reaching the firmware, under load.

``python -m benchmarks estop [--quick]``. The console runs as a child process on the
simulated bench, served by uvicorn on loopback; this process sends ``POST /api/v1/estop``
and notes ``time.monotonic()`` just before; the emulator notes when each VENT line arrives
(``FirmwareEmulator.vent_arrivals_monotonic``, the same system-wide clock). The latency is
their difference, p50 / p99 / max. Beside it: request -> ``session.vent()`` called (the
server's own path; measured by a wrapper around the session in the console process) and
request -> response.

Baseline, same run: the e-stop on an idle console. Then under load, all at once:

- an experiment (Exp 1, SSM) as the worker's job: each e-stop cancels it, so it is
  resubmitted after every reset and pressed again at a seeded random moment into it;
- a separate ``catheter train`` process (NINK), restarted when it ends;
- a 50 MB CSV import (``POST /datasets/import``), repeated;
- 50 API clients (a child process of threads, loopback only) reading health, trials,
  jobs, datasets and Table I as fast as the console answers.

Goal: p99 <= 50 ms. Everything stops by itself: bounded sample counts, the loads are
stopped (and killed if they must be) when the samples are in, the children exit with the
parent (their stdin closes).

Until the hardware branch of issue 10 is merged, the emulator records no VENT arrivals; the
benchmark then says so and reports the request -> ``session.vent()`` latency only (on
protocol 1 the vent also waits for the session lock, which a ``wait_s`` holds).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import random
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np

API = "/api/v1"
GOAL_P99_MS = 50.0
WAIT_S = 600.0
CLIENT_READS = ("/health", "/trials?limit=50", "/jobs?limit=50", "/datasets",
                "/summary/table1?experiment=")


@dataclass(frozen=True)
class Plan:
    """How much of each load; --quick shrinks what takes long, not what loads the console."""

    idle_samples: int
    loaded_samples: int
    collect_sizes: tuple[int, ...]
    import_mb: float
    imports: int
    train_epochs: int | None
    clients: int = 50
    seed: int = 0


FULL = Plan(idle_samples=30, loaded_samples=200, collect_sizes=(150, 150, 150),
            import_mb=50.0, imports=12, train_epochs=None)
QUICK = Plan(idle_samples=5, loaded_samples=20, collect_sizes=(150, 150, 150), import_mb=10.0,
             imports=2, train_epochs=20)


# --------------------------------------------------------------------------- the console child
class VentTimer:
    """A session that notes when ``vent()`` is entered; everything else passes through."""

    def __init__(self, session: Any) -> None:
        self._session = session
        self.called_monotonic: list[float] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self._session, name)

    def vent(self) -> None:
        self.called_monotonic.append(time.monotonic())
        self._session.vent()


def serve(port: int, data_dir: Path, log_path: Path) -> int:
    """The console on the simulated bench; at exit, the vent times go to `log_path`."""
    import logging

    import uvicorn

    from hardware.bench import SimulatedBench
    from server.app import create_app, open_console_rig
    from server.settings import load_settings

    benches: list[SimulatedBench] = []
    timers: list[VentTimer] = []
    build = SimulatedBench.build

    def keep_bench(config: Any) -> SimulatedBench:
        benches.append(build(config))
        return benches[-1]

    def open_rig(config: Any) -> VentTimer:
        SimulatedBench.build = keep_bench
        try:
            timers.append(VentTimer(open_console_rig(config)))
        finally:
            SimulatedBench.build = build
        return timers[-1]

    logging.basicConfig(level=logging.ERROR)  # not a warning line per e-stop
    settings = load_settings(data_dir=data_dir, port=port, scene_enabled=False,
                             bootstrap="off")
    app = create_app(settings, open_rig=open_rig)
    with contextlib.suppress(KeyboardInterrupt):
        uvicorn.run(app, host="127.0.0.1", port=port, log_level="warning",
                    timeout_graceful_shutdown=5)
    firmware = benches[0].firmware if benches else None
    arrivals = (list(firmware.vent_arrivals_monotonic)
                if firmware is not None and hasattr(firmware, "vent_arrivals_monotonic")
                else None)
    log_path.write_text(json.dumps({
        "vent_called_monotonic": timers[0].called_monotonic if timers else [],
        "vent_arrivals_monotonic": arrivals}))
    return 0


# --------------------------------------------------------------------------- the clients child
def clients(url: str, n: int, duration_s: float) -> int:
    """`n` threads reading the API in a loop until `duration_s` or until stdin closes."""
    stop = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
    deadline = time.monotonic() + duration_s
    counts = [0] * n

    def read(i: int) -> None:
        with httpx.Client(base_url=url, timeout=60.0) as http:
            k = i
            while not stop.is_set() and time.monotonic() < deadline:
                with contextlib.suppress(httpx.HTTPError):
                    http.get(f"{API}{CLIENT_READS[k % len(CLIENT_READS)]}")
                    counts[i] += 1
                k += 1

    threads = [threading.Thread(target=read, args=(i,), daemon=True) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    print(json.dumps({"requests": sum(counts)}), flush=True)
    return 0


# --------------------------------------------------------------------------- the importer child
def importer(url: str, csv: Path, count: int) -> int:
    """Import `csv` up to `count` times (as load-0, load-1, ...) or until stdin closes."""
    stop = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
    done = 0
    with httpx.Client(base_url=url, timeout=WAIT_S) as http:
        while not stop.is_set() and done < count:
            with csv.open("rb") as fh:
                r = http.post(f"{API}/datasets/import", params={"name": f"load-{done}"},
                              content=iter(lambda: fh.read(1 << 20), b""),
                              headers={"Content-Type": "text/csv"})
            if r.status_code != 201:
                print(f"  (import {done} answered {r.status_code}: {r.text[:200]})",
                      flush=True)
            done += 1
    print(json.dumps({"imports": done}), flush=True)
    return 0


# --------------------------------------------------------------------------- the orchestrator
@dataclass
class Samples:
    """Send and response times of each e-stop, in order (time.monotonic)."""

    sent: list[float] = field(default_factory=list)
    answered: list[float] = field(default_factory=list)
    into_running: int = 0  # how many landed in a running experiment (it was cancelled)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def child(*args: str, **popen: Any) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "benchmarks.bench_estop", *args],
                            stdin=subprocess.PIPE, **popen)


def wait_job(http: httpx.Client, job_id: int, states=("succeeded", "failed", "cancelled")
             ) -> dict:
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        job = http.get(f"{API}/jobs/{job_id}").json()
        if job["state"] in states:
            return job
        time.sleep(0.05)
    raise RuntimeError(f"job {job_id} never reached {states}")


def run_job(http: httpx.Client, path: str, body: dict) -> dict:
    r = http.post(f"{API}{path}", json=body)
    r.raise_for_status()
    job = wait_job(http, r.json()["id"])
    if job["state"] != "succeeded":
        raise RuntimeError(f"{path} {job['state']}: {job['error']}")
    return job


def write_csv(path: Path, megabytes: float, seed: int) -> None:
    """A dataset CSV of about `megabytes` (random walks in the rig's ranges, seeded)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    rows = int(megabytes * 1e6 / 62)
    data = np.column_stack([np.arange(rows) // 500, rng.uniform(0, 60, (rows, 2)),
                            rng.normal(70, 10, rows), rng.normal(0, 20, rows),
                            rng.normal(0, 30, rows)])
    with path.open("w") as fh:
        fh.write("trial,p1_cmd_kpa,p2_cmd_kpa,x_mm,y_mm,theta_deg\n")
        np.savetxt(fh, data, fmt=["%d", "%.9f", "%.9f", "%.9f", "%.9f", "%.9f"], delimiter=",")


class Loads:
    """The experiment is driven by the measuring loop; these three run in processes of
    their own, so that this one only measures."""

    def __init__(self, url: str, plan: Plan, tmp: Path, dataset_folder: Path) -> None:
        self.url, self.plan, self.tmp = url, plan, tmp
        self.dataset_folder = dataset_folder
        self.stop = threading.Event()
        self.trainings_done = 0
        self.counts: dict[str, Any] = {}
        self._children: dict[str, subprocess.Popen] = {}
        self._train: subprocess.Popen | None = None
        self._supervisor: threading.Thread | None = None

    @contextlib.contextmanager
    def running(self) -> Iterator[Loads]:
        csv = self.tmp / "import.csv"
        write_csv(csv, self.plan.import_mb, self.plan.seed)
        self._children["clients"] = child(
            "clients", "--url", self.url, "--n", str(self.plan.clients), "--duration-s",
            str(WAIT_S), stdout=subprocess.PIPE)
        self._children["importer"] = child(
            "importer", "--url", self.url, "--csv", str(csv), "--count",
            str(self.plan.imports), stdout=subprocess.PIPE)
        self._supervisor = threading.Thread(target=self._train_loop, daemon=True)
        self._supervisor.start()
        try:
            yield self
        finally:
            self.stop.set()
            for name, process in self._children.items():
                self.counts[name] = _end(process)
            self._supervisor.join(60.0)

    def _train_loop(self) -> None:
        command = [sys.executable, "-m", "server.cli", "train", "--dataset",
                   str(self.dataset_folder), "--kind", "nink", "--preset", "fast",
                   "--out", str(self.tmp / "train-out")]
        if self.plan.train_epochs is not None:
            command += ["--max-epochs", str(self.plan.train_epochs)]
        while not self.stop.is_set():
            train = subprocess.Popen(command, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            while train.poll() is None and not self.stop.wait(0.5):
                pass
            if train.poll() is None:
                train.terminate()
                train.wait(30.0)
            else:
                self.trainings_done += 1


def _end(process: subprocess.Popen) -> dict[str, Any]:
    """Close a load child's stdin (it stops), wait, kill if it must; its last JSON line."""
    try:
        out, _ = process.communicate(timeout=120.0)
    except subprocess.TimeoutExpired:
        process.kill()
        out, _ = process.communicate()
    lines = (out or b"").decode(errors="replace").strip().splitlines()
    with contextlib.suppress(IndexError, json.JSONDecodeError):
        return json.loads(lines[-1])
    return {}


def press_estops(http: httpx.Client, estop: httpx.Client, n: int, rng: random.Random,
                 with_experiment: bool) -> Samples:
    """`n` e-stops, each `rng`-timed into a fresh experiment (or on the idle console)."""
    samples = Samples()
    for _ in range(n):
        job_id = None
        if with_experiment:
            r = http.post(f"{API}/experiments", json={"experiment": "exp1",
                                                      "controllers": ["ssm"], "seed": 0})
            r.raise_for_status()
            job_id = r.json()["id"]
            wait_job(http, job_id, ("running", "succeeded", "failed", "cancelled"))
        time.sleep(rng.uniform(0.3, 1.5))
        samples.sent.append(time.monotonic())
        r = estop.post(f"{API}/estop")
        samples.answered.append(time.monotonic())
        r.raise_for_status()
        if job_id is not None and wait_job(http, job_id)["state"] == "cancelled":
            samples.into_running += 1
        deadline = time.monotonic() + WAIT_S
        while http.post(f"{API}/estop/reset").status_code == 409:  # still stopping
            if time.monotonic() > deadline:
                raise RuntimeError("the e-stop could not be reset")
            time.sleep(0.05)
    return samples


def latencies_ms(sent: list[float], events: list[float]) -> tuple[list[float], int]:
    """Each request's latency to the first event after it (before the next request);
    the count of requests with none."""
    out, missing = [], 0
    for i, t in enumerate(sent):
        end = sent[i + 1] if i + 1 < len(sent) else float("inf")
        after = [e for e in events if t <= e < end]
        if after:
            out.append(1e3 * (after[0] - t))
        else:
            missing += 1
    return out, missing


def describe(values_ms: list[float]) -> str:
    if not values_ms:
        return "no samples"
    ordered = sorted(values_ms)
    p99 = ordered[min(len(ordered) - 1, int(np.ceil(0.99 * len(ordered))) - 1)]
    return (f"p50 {statistics.median(ordered):.1f} ms, p99 {p99:.1f} ms, max {ordered[-1]:.1f} ms "
            f"(n={len(ordered)})")


def p99_ms(values_ms: list[float]) -> float:
    ordered = sorted(values_ms)
    return ordered[min(len(ordered) - 1, int(np.ceil(0.99 * len(ordered))) - 1)]


def report(name: str, samples: Samples, log: dict) -> list[float]:
    called, missing_calls = latencies_ms(samples.sent, log["vent_called_monotonic"])
    answered = [1e3 * (a - s) for s, a in zip(samples.sent, samples.answered, strict=True)]
    print(f"{name}:")
    arrivals = log["vent_arrivals_monotonic"]
    vent_ms: list[float] = []
    if arrivals is None:
        print("  request -> VENT at the firmware: not recorded (the emulator has no "
              "vent_arrivals_monotonic before the protocol-2 hardware branch)")
    else:
        vent_ms, missing = latencies_ms(samples.sent, arrivals)
        print(f"  request -> VENT at the firmware: {describe(vent_ms)}"
              + (f"; {missing} e-stops with no VENT seen" if missing else ""))
    print(f"  request -> session.vent() called: {describe(called)}"
          + (f"; {missing_calls} never called" if missing_calls else ""))
    print(f"  request -> response: {describe(answered)}")
    return vent_ms or called


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").partition("\n")[0])
    sub = parser.add_subparsers(dest="role")
    parser.add_argument("--quick", action="store_true", help="fewer samples, shorter training")
    serve_p = sub.add_parser("serve", help="(internal) the console child")
    serve_p.add_argument("--port", type=int, required=True)
    serve_p.add_argument("--data-dir", type=Path, required=True)
    serve_p.add_argument("--vent-log", type=Path, required=True)
    clients_p = sub.add_parser("clients", help="(internal) the API clients child")
    clients_p.add_argument("--url", required=True)
    clients_p.add_argument("--n", type=int, required=True)
    clients_p.add_argument("--duration-s", type=float, required=True)
    importer_p = sub.add_parser("importer", help="(internal) the CSV import child")
    importer_p.add_argument("--url", required=True)
    importer_p.add_argument("--csv", type=Path, required=True)
    importer_p.add_argument("--count", type=int, required=True)
    args = parser.parse_args(argv or [])
    if args.role == "serve":
        sys.exit(serve(args.port, args.data_dir, args.vent_log))
    if args.role == "clients":
        sys.exit(clients(args.url, args.n, args.duration_s))
    if args.role == "importer":
        sys.exit(importer(args.url, args.csv, args.count))
    measure(QUICK if args.quick else FULL)


def measure(plan: Plan) -> None:
    with tempfile.TemporaryDirectory(prefix="bench-estop-") as tmp_name:
        tmp = Path(tmp_name)
        port = free_port()
        url = f"http://127.0.0.1:{port}"
        log_path = tmp / "vent-log.json"
        console = child("serve", "--port", str(port), "--data-dir", str(tmp / "data"),
                        "--vent-log", str(log_path))
        try:
            with httpx.Client(base_url=url, timeout=WAIT_S) as http, \
                    httpx.Client(base_url=url, timeout=WAIT_S) as estop:
                _wait_up(http, console)
                collected = run_job(http, "/datasets/collect",
                                    {"trial_sizes": list(plan.collect_sizes), "seed": 0})
                dataset = http.get(f"{API}/datasets/{collected['result']['dataset_id']}")
                run_job(http, "/models/train", {
                    "dataset_id": collected["result"]["dataset_id"], "kind": "ssm",
                    "position_only": True, "activate": True})
                rng = random.Random(plan.seed)
                idle = press_estops(http, estop, plan.idle_samples, rng, with_experiment=False)
                loads = Loads(url, plan, tmp, tmp / "data" / "datasets" / dataset.json()["name"])
                with loads.running():
                    loaded = press_estops(http, estop, plan.loaded_samples, rng,
                                          with_experiment=True)
                print(f"loads while measuring: {loads.counts['importer'].get('imports')} "
                      f"imports of {plan.import_mb:.0f} MB, {loads.trainings_done} finished "
                      f"catheter train runs, {plan.clients} clients that made "
                      f"{loads.counts['clients'].get('requests')} requests; "
                      f"{loaded.into_running} of {len(loaded.sent)} e-stops landed in a "
                      "running experiment")
        finally:
            console.send_signal(signal.SIGINT)
            console.wait(120.0)
        log = json.loads(log_path.read_text())
    idle_ms = report("idle console (baseline)", idle, log)
    loaded_ms = report("under load (experiment job, catheter train, import, 50 clients)",
                       loaded, log)
    if idle_ms and loaded_ms:
        ratio = p99_ms(loaded_ms) / max(p99_ms(idle_ms), 1e-3)
        verdict = "met" if p99_ms(loaded_ms) <= GOAL_P99_MS else "missed"
        print(f"p99 under load / idle: {ratio:.1f}x; goal p99 <= {GOAL_P99_MS:.0f} ms: "
              f"{verdict}")


def _wait_up(http: httpx.Client, console: subprocess.Popen) -> None:
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        if console.poll() is not None:
            raise RuntimeError(f"the console exited with {console.returncode}")
        with contextlib.suppress(httpx.TransportError):
            if http.get(f"{API}/health").status_code == 200:
                return
        time.sleep(0.2)
    raise RuntimeError("the console did not start")


if __name__ == "__main__":
    main(sys.argv[1:])
