"""E-stop latency: from the REST request to the VENT line reaching the firmware, under load.

``python -m benchmarks estop [--quick]``. The console runs as a child process served by
uvicorn on loopback, twice: on the simulated bench (the emulator in the console's process,
as ``catheter serve`` runs it), and on the serial backend against the standalone rig
(``python -m hardware.firmware`` on a pty, its camera as a snapshot URL, ``--vent-log``).
This process notes ``time.monotonic()`` just before each ``POST /api/v1/estop``; the
emulator notes when each VENT line arrives (``FirmwareEmulator.vent_arrivals_monotonic``
in process, the rig's vent log out of it; the same system-wide clock). The latency is their
difference, p50 / p99 / max.

The stages on the way, from stamps the console child takes (a profile of where the time
goes): request -> the ASGI app called (uvicorn accepted and parsed it), -> the console
latched (``Worker.estop``: routing, middleware), -> ``session.send_vent()`` entered, -> the
VENT line written to the port (from the event loop's thread, or the vent thread's when the
port's write lock was busy), -> it arrived at the firmware; and request -> response.

Baseline, same run: the e-stop on an idle console. Then under load, all at once:

- an experiment (Exp 1, SSM) as the worker's job: each e-stop cancels it, so it is
  resubmitted after every reset and pressed again at a seeded random moment into it;
- a separate ``catheter train`` process (NINK), restarted when it ends;
- a 50 MB CSV import (``POST /datasets/import``), repeated;
- 50 API clients (a child process of threads, loopback only) reading health, trials,
  jobs, datasets and Table I as fast as the console answers.

Goal: p99 <= 50 ms. Everything stops by itself: bounded sample counts, the loads are
stopped (and killed if they must be) when the samples are in, the children exit with the
parent (their stdin closes). ``--quick`` takes fewer samples, 10 MB imports and short
training runs (a couple of minutes); its figures are a smoke test, not the result.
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
QUICK = Plan(idle_samples=5, loaded_samples=15, collect_sizes=(150, 150), import_mb=10.0,
             imports=2, train_epochs=20)
RIG_SEED = 0  # the standalone rig's; the console's simulated bench has the default seed 0


# --------------------------------------------------------------------------- the console child
STAGES = ("asgi", "latched", "vent_called", "vent_written")
"""The console child's stamps of each e-stop, in the order they happen (time.monotonic)."""


class Stamps:
    """time.monotonic() of each stage of each e-stop in the console child (list appends are
    atomic under the GIL, and cheap: the stamps cost the path nothing measurable)."""

    def __init__(self) -> None:
        self.times: dict[str, list[float]] = {stage: [] for stage in STAGES}

    def note(self, stage: str) -> None:
        self.times[stage].append(time.monotonic())


class VentTimer:
    """A session that notes when ``send_vent()`` is entered; everything else passes
    through."""

    def __init__(self, session: Any, stamps: Stamps) -> None:
        self._session = session
        self._stamps = stamps

    def __getattr__(self, name: str) -> Any:
        return getattr(self._session, name)

    def send_vent(self) -> Any:
        self._stamps.note("vent_called")
        return self._session.send_vent()


def stamping_transport(stamps: Stamps) -> Any:
    """A transport factory: the serial port, noting when a VENT line is written."""
    from hardware.transport import SerialTransport

    class Stamping(SerialTransport):
        def write_line(self, line: bytes) -> None:
            if line.partition(b"*")[0].split(b" ")[1:] == [b"VENT"]:
                stamps.note("vent_written")
            super().write_line(line)

    return Stamping


LAG_PERIOD_S = 0.002
LAG_NOTED_S = 0.010


class EStopStamp:
    """ASGI wrapper: notes when ``POST /api/v1/estop`` reaches the app (parsed by uvicorn),
    and, from the lifespan on, every event-loop stall over LAG_NOTED_S (a task that sleeps
    LAG_PERIOD_S and notes how late it woke: (woke, late) pairs)."""

    def __init__(self, app: Any, stamps: Stamps) -> None:
        self.app = app
        self.stamps = stamps
        self.stalls: list[tuple[float, float]] = []

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] == "lifespan":
            import asyncio

            watch = asyncio.get_running_loop().create_task(self._watch_loop())
            try:
                await self.app(scope, receive, send)
            finally:
                watch.cancel()
            return
        if scope["type"] == "http" and scope["method"] == "POST" \
                and scope["path"] == f"{API}/estop":
            self.stamps.note("asgi")
        await self.app(scope, receive, send)

    async def _watch_loop(self) -> None:
        import asyncio

        while True:
            before = time.monotonic()
            await asyncio.sleep(LAG_PERIOD_S)
            woke = time.monotonic()
            late = woke - before - LAG_PERIOD_S
            if late > LAG_NOTED_S:
                self.stalls.append((woke, late))


def serve(port: int, data_dir: Path, log_path: Path, serial_port: str | None,
          camera_source: str | None, calibration_path: Path | None) -> int:
    """The console on the simulated bench, or on the serial backend at `serial_port`; at
    exit the stamps (and on the simulator the emulator's VENT arrivals) go to `log_path`."""
    import logging

    import uvicorn

    from hardware.bench import SimulatedBench
    from hardware.session import open_bench_session, open_session
    from server.app import create_app
    from server.settings import load_settings

    stamps = Stamps()
    benches: list[SimulatedBench] = []
    transport = stamping_transport(stamps)

    def open_rig(config: Any) -> VentTimer:
        if config.backend == "serial":
            return VentTimer(open_session(config, transport_factory=transport), stamps)
        benches.append(SimulatedBench.build(config))
        return VentTimer(open_bench_session(benches[-1], config, transport_factory=transport),
                         stamps)

    def on_ready(console: Any) -> None:
        estop = console.worker.estop

        def timed() -> Any:
            stamps.note("latched")
            return estop()

        console.worker.estop = timed

    logging.basicConfig(level=logging.ERROR)  # not a warning line per e-stop
    # one rig identity on both paths: the standalone rig serves the bench the data came from,
    # so the serial console uses the models the simulated one trained (models are per rig)
    rig: dict[str, Any] = {"bootstrap": "off", "rig_id": "bench-estop"}
    if serial_port is not None:
        rig.update(hardware_backend="serial", serial_port=serial_port,
                   camera_source=camera_source, calibration_path=calibration_path)
    settings = load_settings(data_dir=data_dir, port=port, scene_enabled=False, **rig)
    app = create_app(settings, open_rig=open_rig, on_ready=on_ready)
    stamped = EStopStamp(app, stamps)
    with contextlib.suppress(KeyboardInterrupt):
        uvicorn.run(stamped, host="127.0.0.1", port=port, log_level="warning",
                    timeout_graceful_shutdown=5)
    arrivals = list(benches[0].firmware.vent_arrivals_monotonic) if benches else None
    log_path.write_text(json.dumps({**stamps.times, "vent_arrived": arrivals,
                                    "loop_stalls": stamped.stalls}))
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
def importer(url: str, csv: Path, count: int, prefix: str) -> int:
    """Import `csv` up to `count` times (as <prefix>-0, <prefix>-1, ...) or until stdin
    closes."""
    stop = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
    done = 0
    with httpx.Client(base_url=url, timeout=WAIT_S) as http:
        while not stop.is_set() and done < count:
            with csv.open("rb") as fh:
                r = http.post(f"{API}/datasets/import", params={"name": f"{prefix}-{done}"},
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
            str(self.plan.imports), "--prefix", f"load-{self.tmp.name}", stdout=subprocess.PIPE)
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
            if r.status_code != 202:
                raise RuntimeError(f"the experiment was refused: {r.status_code} {r.text}")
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
    over = sum(v > GOAL_P99_MS for v in values_ms)
    return (f"p50 {statistics.median(values_ms):.1f} ms, p99 {p99_ms(values_ms):.1f} ms, "
            f"max {max(values_ms):.1f} ms (n={len(values_ms)}, {over} over "
            f"{GOAL_P99_MS:.0f} ms)")


def p99_ms(values_ms: list[float]) -> float:
    ordered = sorted(values_ms)
    return ordered[min(len(ordered) - 1, int(np.ceil(0.99 * len(ordered))) - 1)]


STAGE_WORDS = {
    "asgi": "the ASGI app called (accepted, parsed)",
    "latched": "the console latched (Worker.estop)",
    "vent_called": "session.send_vent() entered",
    "vent_written": "the VENT line written",
    "vent_arrived": "VENT at the firmware",
}


def report(name: str, samples: Samples, log: dict) -> list[float]:
    """Print each stage's latency from the request, and request -> response; returns the
    request -> VENT-at-the-firmware latencies."""
    print(f"{name}:")
    vent_ms: list[float] = []
    for stage, words in STAGE_WORDS.items():
        values, missing = latencies_ms(samples.sent, log[stage])
        print(f"  request -> {words}: {describe(values)}"
              + (f"; {missing} e-stops without it" if missing else ""))
        if stage == "vent_arrived":
            vent_ms = values
    answered = [1e3 * (a - s) for s, a in zip(samples.sent, samples.answered, strict=True)]
    print(f"  request -> response: {describe(answered)}")
    first, last = samples.sent[0], samples.answered[-1]
    stalls = [late for woke, late in log["loop_stalls"] if first <= woke <= last + 1.0]
    if stalls:
        print(f"  event-loop stalls over {1e3 * LAG_NOTED_S:.0f} ms meanwhile: {len(stalls)}, "
              f"longest {1e3 * max(stalls):.0f} ms, {sum(stalls):.1f} s in all over "
              f"{last - first:.0f} s")
    return vent_ms


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").partition("\n")[0])
    sub = parser.add_subparsers(dest="role")
    parser.add_argument("--quick", action="store_true",
                        help="fewer samples, 10 MB imports, short training (a smoke test)")
    parser.add_argument("--path", choices=("simulator", "serial", "both"), default="both",
                        help="which rig to measure on (default both)")
    serve_p = sub.add_parser("serve", help="(internal) the console child")
    serve_p.add_argument("--port", type=int, required=True)
    serve_p.add_argument("--data-dir", type=Path, required=True)
    serve_p.add_argument("--stamps", type=Path, required=True)
    serve_p.add_argument("--serial-port", default=None)
    serve_p.add_argument("--camera-source", default=None)
    serve_p.add_argument("--calibration-path", type=Path, default=None)
    clients_p = sub.add_parser("clients", help="(internal) the API clients child")
    clients_p.add_argument("--url", required=True)
    clients_p.add_argument("--n", type=int, required=True)
    clients_p.add_argument("--duration-s", type=float, required=True)
    importer_p = sub.add_parser("importer", help="(internal) the CSV import child")
    importer_p.add_argument("--url", required=True)
    importer_p.add_argument("--csv", type=Path, required=True)
    importer_p.add_argument("--count", type=int, required=True)
    importer_p.add_argument("--prefix", required=True)
    args = parser.parse_args(argv or [])
    if args.role == "serve":
        sys.exit(serve(args.port, args.data_dir, args.stamps, args.serial_port,
                       args.camera_source, args.calibration_path))
    if args.role == "clients":
        sys.exit(clients(args.url, args.n, args.duration_s))
    if args.role == "importer":
        sys.exit(importer(args.url, args.csv, args.count, args.prefix))
    paths = ("simulator", "serial") if args.path == "both" else (args.path,)
    measure(QUICK if args.quick else FULL, paths)


@contextlib.contextmanager
def console_child(tmp: Path, name: str, *rig: str) -> Iterator[tuple[httpx.Client, Path]]:
    """The console child (its rig options `rig`) and a client of it; on the way out it is
    stopped, and its log of stamps is what the path yields."""
    port = free_port()
    log_path = tmp / f"stamps-{name}.json"
    console = child("serve", "--port", str(port), "--data-dir", str(tmp / "data"),
                    "--stamps", str(log_path), *rig)
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=WAIT_S) as http:
            _wait_up(http, console)
            yield http, log_path
    finally:
        console.send_signal(signal.SIGINT)
        console.wait(120.0)


def measure_path(name: str, http: httpx.Client, plan: Plan, tmp: Path, dataset: Path,
                 rng: random.Random) -> tuple[Samples, Samples, Loads]:
    """The idle baseline, then the e-stops under load, on one running console."""
    with httpx.Client(base_url=http.base_url, timeout=WAIT_S) as estop:
        idle = press_estops(http, estop, plan.idle_samples, rng, with_experiment=False)
        (tmp / name).mkdir()
        loads = Loads(str(http.base_url).rstrip("/"), plan, tmp / name, dataset)
        with loads.running():
            loaded = press_estops(http, estop, plan.loaded_samples, rng, with_experiment=True)
    return idle, loaded, loads


def measure(plan: Plan, paths: tuple[str, ...]) -> None:
    from hardware.firmware.launch import start_rig

    results: list[tuple[str, Samples, Samples, Loads, dict]] = []
    with tempfile.TemporaryDirectory(prefix="bench-estop-") as tmp_name:
        tmp = Path(tmp_name)
        rng = random.Random(plan.seed)
        with console_child(tmp, "prepare") as (http, _):  # the data both paths use
            collected = run_job(http, "/datasets/collect",
                                {"trial_sizes": list(plan.collect_sizes), "seed": 0})
            dataset_id = collected["result"]["dataset_id"]
            name = http.get(f"{API}/datasets/{dataset_id}").json()["name"]
            run_job(http, "/models/train", {"dataset_id": dataset_id, "kind": "ssm",
                                            "position_only": True, "activate": True})
        dataset = tmp / "data" / "datasets" / name
        for path in paths:
            if path == "simulator":
                with console_child(tmp, path) as (http, log_path):
                    idle, loaded, loads = measure_path(path, http, plan, tmp, dataset, rng)
                log = json.loads(log_path.read_text())
            else:
                vent_log, calibration = tmp / "vents.log", tmp / "camera.json"
                rig = start_rig("--seed", str(RIG_SEED), "--vent-log", str(vent_log),
                                "--camera-port", "0", "--calibration-out", str(calibration))
                try:
                    with console_child(tmp, path, "--serial-port", rig.port,
                                       "--camera-source", str(rig.camera_url),
                                       "--calibration-path", str(calibration)) as (
                            http, log_path):
                        idle, loaded, loads = measure_path(path, http, plan, tmp, dataset,
                                                           rng)
                finally:
                    rig.stop()
                log = {**json.loads(log_path.read_text()),
                       "vent_arrived": [float(t) for t in vent_log.read_text().split()]}
            results.append((path, idle, loaded, loads, log))
    for path, idle, loaded, loads, log in results:
        where = ("the simulated bench, in the console's process" if path == "simulator"
                 else "the serial backend, the standalone rig on a pty")
        print(f"== {where}")
        print(f"loads while measuring: {loads.counts['importer'].get('imports')} imports of "
              f"{plan.import_mb:.0f} MB, {loads.trainings_done} finished catheter train runs, "
              f"{plan.clients} clients that made {loads.counts['clients'].get('requests')} "
              f"requests; {loaded.into_running} of {len(loaded.sent)} e-stops landed in a "
              "running experiment")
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
