"""Fakes for the server's tests: a rig session, models, a controller and a trial runner.

Imported by name (`from server_fakes import ...`; pyproject puts tests/server on the path),
not through conftest.py, which holds only the fixtures.

The fake session implements the session contract of protocol version 2 (server/rig.py:
``zero_targets``, ``reconnect``, ``take_fault_events``, a status with the commanded targets,
the vent and latch state and the sensor faults) and has a toy plant (the tip moves with the
pressures), so the real `hardware.collect.collect_dataset` runs on it and the app, queue,
e-stop, storage and CSV paths are all exercised without the simulated bench or torch.
Faults are injected on it the way the driver would report them: a recovered fault
(``recover_fault``), an unplugged port (``unplug`` / ``replug``), a device error on the next
command (``fail_next``), the firmware latching by itself (``firmware_latch``).
A trial can be held at a step (``toolkit.hold``) to test queueing and cancel mid-trial.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from controllers.control import Workspace
from hardware.errors import (
    ConsoleError,
    DeviceConnectionError,
    EStopLatchedError,
    RigBusyError,
    UnreachableTargetError,
)
from hardware.limits import SafetyLimits
from hardware.pose import Pose
from hardware.session import FaultEvent, RigStatus
from server.app import create_app
from server.jobs import ExperimentSpec, Toolkit
from server.settings import Settings

# Run a test (or, as `pytestmark`, a module) on SQLite and on PostgreSQL (conftest.py).
BOTH_STORES = pytest.mark.parametrize(
    "database_url", ["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)],
    indirect=True)
WAIT_S = 60.0  # the deadline for a job to end: generous for a loaded CI machine
TOKEN = "s3cret-token-for-tests"
LOCAL_URL = "http://127.0.0.1"  # the Host the console answers to (TestClient's is foreign)


def toy_pose(p_kpa: np.ndarray, stage_mm: float) -> Pose:
    """Tip of the toy plant: bends sideways with p1 - p2, shortens a little with both."""
    p1, p2 = float(p_kpa[0]), float(p_kpa[1])
    return Pose(60.0 + stage_mm - 0.05 * (p1 + p2), 0.5 * (p1 - p2), 0.6 * (p1 - p2))


class FakeSession:
    """A RigSession look-alike on a virtual clock; vent latches like the firmware does."""

    is_simulated = True
    has_camera = True
    n_inputs = 2
    config = SimpleNamespace(control_period_s=0.5)

    def __init__(self) -> None:
        self.limits = SafetyLimits()
        self._lock = threading.RLock()
        self._owner: int | None = None
        self.pressures_kpa = np.zeros(2)
        self.stage = 0.0
        self.time_s = 0.0
        self.latched = False
        self.latch_reason = "none"
        self.vented = False
        self.sensor_faults = 0
        self.vents = 0
        self.vent_arrivals_monotonic: list[float] = []
        self.vent_threads: list[str] = []  # where each VENT line was written
        self.commands: list[tuple[str, Any]] = []
        self.last_pose: Pose | None = None
        self.closed = False
        self.plugged = True  # the port is there (reconnect succeeds)
        self.linked = True  # the session's link works
        self.reconnects = 0
        self.fault_events: list[FaultEvent] = []
        self.next_error: ConsoleError | None = None

    # ----------------------------------------------------------------- fault injection
    def recover_fault(self, kind: str, message: str) -> None:
        """A fault the driver's retries recovered: the job goes on, the event is queued."""
        self.fault_events.append(FaultEvent(kind, message, self.time_s))

    def unplug(self) -> None:
        self.plugged = self.linked = False

    def replug(self) -> None:
        self.plugged = True

    def fail_next(self, error: ConsoleError) -> None:
        """The next command answers with `error` (e.g. a pump fault, ERR INTERNAL)."""
        self.next_error = error

    def firmware_latch(self, reason: str, sensor_faults: int = 0) -> None:
        """The firmware vents and latches by itself (watchdog, sensor)."""
        self.latched, self.latch_reason, self.vented = True, reason, True
        self.sensor_faults = sensor_faults
        self.pressures_kpa = np.zeros(2)

    def _link(self) -> None:
        if not self.linked:
            raise DeviceConnectionError("fake: the serial port is gone")

    @contextmanager
    def claim(self, owner: str) -> Iterator[FakeSession]:
        me = threading.get_ident()
        with self._lock:
            if self._owner not in (None, me):
                raise RigBusyError(f"the rig is held by another thread, not {owner}")
            previous, self._owner = self._owner, me
        try:
            yield self
        finally:
            self._owner = previous

    def _command(self, name: str, value: Any) -> None:
        self._link()
        if self.next_error is not None:
            error, self.next_error = self.next_error, None
            raise error
        if self.latched:
            raise EStopLatchedError("firmware: e-stop latched")
        self.commands.append((name, value))

    def set_pressures_kpa(self, targets_kpa, command: str = "pressures") -> None:
        p = self.limits.check_pressures(targets_kpa)
        with self._lock:
            self._command(command, p.tolist())
            self.pressures_kpa = p
            self.vented = False

    def zero_targets(self) -> None:
        """PSET 0 unless latched (then the chambers are vented already)."""
        if self.latched:
            self.commands.append(("zero", "skipped: latched"))
            return
        self.set_pressures_kpa([0.0, 0.0], command="zero")

    def reconnect(self) -> None:
        if not self.plugged:
            raise DeviceConnectionError("fake: no device at the port")
        self.linked = True
        self.reconnects += 1
        self.recover_fault("reconnect", "fake: reopened the port")

    def take_fault_events(self) -> list[FaultEvent]:
        events, self.fault_events = self.fault_events, []
        return events

    def read_pressures_kpa(self) -> np.ndarray:
        self._link()
        return self.pressures_kpa.copy()

    def move_stage_mm(self, position_mm: float) -> None:
        self._command("stage", position_mm)
        self.stage = self.limits.check_stage(position_mm)

    def stage_mm(self) -> float:
        return self.stage

    def stage_moving(self) -> bool:
        return False

    def home_stage(self) -> None:
        self._command("home", None)
        self.stage = 0.0

    def send_vent(self) -> Callable[[], None]:
        """Immediate by contract: it does not take the session's lock; the firmware latches
        as the line arrives, and the reply (the callable) is there at once."""
        self.vent_arrivals_monotonic.append(time.monotonic())
        self.vent_threads.append(threading.current_thread().name)
        self.vents += 1
        self.latched, self.latch_reason, self.vented = True, "estop", True
        self.pressures_kpa = np.zeros(2)
        return lambda: None

    def reset_estop(self) -> None:
        self._link()
        self.latched, self.latch_reason = False, "none"

    def measure_pose(self) -> Pose:
        self._link()
        self.last_pose = toy_pose(self.pressures_kpa, self.stage)
        return self.last_pose

    def wait_s(self, dt_s: float) -> None:
        self.time_s += dt_s

    def now_s(self) -> float:
        return self.time_s

    def status(self) -> RigStatus:
        self._link()
        p = tuple(self.pressures_kpa.tolist())
        return RigStatus(connected=not self.closed, pressures_kpa=p, stage_mm=self.stage,
                         estop_latched=self.latched, time_s=self.time_s,
                         last_pose=self.last_pose, commanded_kpa=p,
                         latch_reason=self.latch_reason, vented=self.vented,
                         sensor_faults=self.sensor_faults, camera_available=True)

    def backbone_mm(self) -> np.ndarray:
        tip = toy_pose(self.pressures_kpa, self.stage)
        return np.array([[self.stage, 0.0], [tip.x_mm, tip.y_mm]])

    def provenance(self) -> dict:
        return {"backend": "fake", "plant_config_hash": "f" * 64}

    def close(self) -> None:
        self.closed = True


@dataclass
class FakeModel:
    kind: str
    state_columns_: tuple[str, ...] = ("x_mm", "y_mm", "theta_deg")

    @property
    def manifest(self) -> dict:
        return {"kind": self.kind, "state_columns": list(self.state_columns_),
                "metrics": {"rmse_mm": 0.5}}


@dataclass(frozen=True)
class FakeTarget:
    x_mm: float
    y_mm: float
    theta_deg: float | None = None


@dataclass(frozen=True)
class FakeSample:
    time_s: float
    phase: str
    p_cmd_kpa: np.ndarray | None
    p_meas_kpa: np.ndarray | None
    stage_mm: float
    predicted: tuple[float, float, float | None] | None
    measured: Pose | None


@dataclass(frozen=True)
class FakeProgress:
    phase: str
    epoch: int
    max_epochs: int


@dataclass(frozen=True)
class FakePlan:
    pressures_kpa: np.ndarray
    clipped_steps: int = 0


@dataclass(frozen=True)
class FakeResult:
    target: FakeTarget
    final_pose: Pose
    error_mm: float
    error_deg: float | None
    time_to_stable_s: float | None
    samples: list[FakeSample]
    plan: FakePlan
    images_used: int = 0


@dataclass
class FakeController:
    """The toy plant's inverse; its workspace is the toy plant's real one (a static map)."""

    method: str
    model: FakeModel
    limits: SafetyLimits
    control_period_s: float = 0.5
    prepared_from: list[np.ndarray] = field(default_factory=list)

    def prepare(self, rest_state: np.ndarray) -> None:
        self.prepared_from.append(np.asarray(rest_state))

    def workspace(self, rest_state: np.ndarray) -> Workspace:
        if not hasattr(self, "_workspace"):
            n = len(self.model.state_columns_)

            def settled(p_kpa: np.ndarray) -> np.ndarray:
                return np.array([toy_pose(p, 0.0).as_array(n) for p in p_kpa])

            low, high = self.limits.min_pressure_kpa, self.limits.max_pressure_kpa
            self._workspace = Workspace.from_steady_state_map(settled, np.full(2, low),
                                                              np.full(2, high))
        return self._workspace

    def pressures_for(self, target: FakeTarget) -> np.ndarray:
        """Invert the toy plant for y (x follows), clipped to the limits."""
        d = float(np.clip(2.0 * target.y_mm, -60.0, 60.0))
        return np.array([max(d, 0.0), max(-d, 0.0)])


@dataclass
class FakeToolkit:
    """Build a Toolkit of fakes; `hold` pauses every trial at step `hold_at` until set (or,
    with `release_on_cancel`, until the trial is cancelled)."""

    hold: threading.Event | None = None
    hold_at: int = 1
    release_on_cancel: bool = True
    reached: threading.Event = field(default_factory=threading.Event)
    trained: list[tuple[str, str]] = field(default_factory=list)

    def run_trial(self, session, controller: FakeController, target: FakeTarget, steps: int,
                  imaging_budget: int = 0, stage_offset_mm: float | None = None,
                  on_sample: Callable | None = None, cancel=None) -> FakeResult:
        if target.theta_deg is not None and abs(target.theta_deg) > 80.0:
            raise UnreachableTargetError("the fake catheter cannot reach that heading")
        samples = []
        final = controller.pressures_for(target)
        x0 = session.measure_pose()
        samples.append(FakeSample(session.now_s(), "initial", None,
                                  session.read_pressures_kpa(), session.stage_mm(), None, x0))
        on_sample(samples[-1])
        for k in range(1, steps + 1):
            if self.hold is not None and k == self.hold_at:
                self.reached.set()
                deadline = time.monotonic() + WAIT_S
                while not (self.hold.wait(0.01) or (self.release_on_cancel and cancel.is_set())
                           or time.monotonic() > deadline):
                    pass
            p = final * k / steps
            session.set_pressures_kpa(p)
            session.wait_s(0.5)
            x, y, _ = toy_pose(p, session.stage_mm()).as_array(3)
            predicted = (float(x), float(y), None)  # like a position-only model
            samples.append(FakeSample(session.now_s(), "execute", p,
                                      session.read_pressures_kpa(), session.stage_mm(),
                                      predicted, None))
            on_sample(samples[-1])
        pose = session.measure_pose()
        samples.append(FakeSample(session.now_s(), "final", final, session.read_pressures_kpa(),
                                  session.stage_mm(), None, pose))
        on_sample(samples[-1])
        err_deg = None if target.theta_deg is None else abs(pose.theta_deg - target.theta_deg)
        return FakeResult(target, pose, float(np.hypot(pose.x_mm - target.x_mm,
                                                       pose.y_mm - target.y_mm)),
                          err_deg, 0.5 * steps, samples,
                          FakePlan(np.outer(np.arange(1, steps + 1) / steps, final)),
                          images_used=min(imaging_budget, steps - 1))

    def train_model(self, kind, dataset, preset="fast", seed=0, state_columns=None,
                    progress=None):
        self.trained.append((kind, preset))
        for done in range(1, 4):
            if progress is not None:
                progress(FakeProgress("joint", done, 3))
        columns = tuple(state_columns or dataset.state_columns)
        return FakeModel(kind, columns), {"kind": kind, "rmse_mm": np.float64(0.25)}

    @staticmethod
    def save_model(model: FakeModel, folder: Path) -> Path:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "model.json").write_text(json.dumps(
            {"kind": model.kind, "state_columns": list(model.state_columns_)}))
        return folder

    @staticmethod
    def load_model(folder: Path) -> FakeModel:
        data = json.loads((Path(folder) / "model.json").read_text())
        return FakeModel(data["kind"], tuple(data["state_columns"]))

    def toolkit(self, experiments: dict[str, ExperimentSpec] | None = None) -> Toolkit:
        return Toolkit(train_model=self.train_model, save_model=self.save_model,
                       load_model=self.load_model, build_controller=FakeController,
                       make_target=FakeTarget, run_trial=self.run_trial,
                       experiments=experiments or {})


def wait_until(condition: Callable[[], Any], what: str, timeout_s: float = WAIT_S) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"never: {what}"
        time.sleep(0.01)


def health(console: Console) -> dict:
    return console.client.get("/api/v1/health").json()


def make_settings(tmp_path: Path, **overrides: Any) -> Settings:
    values: dict[str, Any] = dict(data_dir=tmp_path / "data", scene_enabled=False,
                                  bootstrap="off", stream_interval_s=0.05, trial_steps=4)
    values.update(overrides)
    return Settings(**values)

@dataclass
class Console:
    """A running app on fakes: the client, its session and toolkit."""

    client: TestClient
    session: FakeSession
    fakes: FakeToolkit
    headers: dict[str, str]

    @property
    def state(self):
        return self.client.app.state.console

    def wait_job(self, job_id: int, states=("succeeded", "failed", "cancelled")) -> dict:
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:
            job = self.client.get(f"/api/v1/jobs/{job_id}").json()
            if job["state"] in states:
                return job
            time.sleep(0.01)
        raise AssertionError(f"job {job_id} never reached {states}: {job}")

    def post(self, url: str, headers: dict[str, str] | None = None, **kwargs) -> Any:
        return self.client.post(url, headers={**self.headers, **(headers or {})}, **kwargs)

    def collect(self, sizes=(30, 30), name: str | None = None) -> int:
        body = {"trial_sizes": list(sizes), "seed": 1, **({"name": name} if name else {})}
        r = self.post("/api/v1/datasets/collect", json=body)
        assert r.status_code == 202, r.text
        job = self.wait_job(r.json()["id"])
        assert job["state"] == "succeeded", job
        return job["result"]["dataset_id"]

    def trial_body(self) -> dict:
        """A trial request inside the model's workspace outline, off its centre line (the
        pressures are not zero): halfway from the centroid to the outline's highest y."""
        outline = self.state.workspace_outline(None)[:-1]
        centre = outline.mean(axis=0)
        x, y = (centre + outline[np.argmax(outline[:, 1])]) / 2.0
        return {"target": {"x_mm": float(x), "y_mm": float(y)}, "controller": "ssm"}

    def submit(self) -> int:
        r = self.post("/api/v1/jobs", json=self.trial_body())
        assert r.status_code == 202, r.text
        return r.json()["id"]

    def start_held(self) -> int:
        """Submit a trial and wait until it holds at the toolkit's `hold_at` step."""
        self.fakes.reached.clear()
        job_id = self.submit()
        assert self.fakes.reached.wait(WAIT_S), "the trial never reached its hold"
        return job_id

    def train(self, dataset_id: int, kind: str = "ssm", activate: bool = True) -> int:
        r = self.post("/api/v1/models/train",
                      json={"dataset_id": dataset_id, "kind": kind, "activate": activate})
        assert r.status_code == 202, r.text
        job = self.wait_job(r.json()["id"])
        assert job["state"] == "succeeded", job
        return job["result"]["model_id"]


def real_controllers_toolkit(fakes: FakeToolkit) -> Toolkit:
    """The fake rig with the real models, controllers and planner (no torch kinds)."""
    from controllers.control import Target, build_controller, run_open_loop_trial
    from controllers.models.artifact import load_model, save_model
    from controllers.training import train_model

    return replace(fakes.toolkit(), train_model=train_model, save_model=save_model,
                   load_model=load_model, build_controller=build_controller,
                   make_target=Target, run_trial=run_open_loop_trial)


@contextmanager
def real_controllers_console(tmp_path: Path, kinds: tuple[str, ...],
                             sizes: tuple[int, ...] = (60, 60, 60)) -> Iterator[Console]:
    """A console on the fake rig with the real models and planner: one collected dataset
    and a trained model of each of `kinds` (``console.models[kind]`` is its id)."""
    fakes = FakeToolkit()
    with running_console(tmp_path, fakes, toolkit=real_controllers_toolkit(fakes)) as app:
        dataset_id = app.collect(sizes=sizes)
        app.models = {kind: app.train(dataset_id, kind=kind) for kind in kinds}
        yield app


@contextmanager
def running_console(tmp_path: Path, fakes: FakeToolkit | None = None,
                    experiments: dict[str, ExperimentSpec] | None = None,
                    toolkit: Toolkit | None = None, **overrides: Any) -> Iterator[Console]:
    session = FakeSession()
    fakes = fakes or FakeToolkit()
    settings = make_settings(tmp_path, **overrides)
    app = create_app(settings, open_rig=lambda _config: session,
                     toolkit=toolkit or fakes.toolkit(experiments))
    headers = {"Authorization": f"Bearer {TOKEN}"} if settings.api_token else {}
    with TestClient(app, base_url=LOCAL_URL) as client:
        yield Console(client, session, fakes, headers)
