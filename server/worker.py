"""The job worker: one thread owns the rig session and runs queued jobs one at a time.

The API and the scene only create job rows and put their ids on the queue; the worker
claims the session, runs the job's function with a :class:`JobContext` (a guarded view of
the rig, a cancel flag, progress reporting, the registry) and records how it ended. A second
job waits behind the first; it never runs beside it. The e-stop is the one exception to the
queue: :meth:`Worker.estop` vents from the caller's thread at once, latches, and cancels the
running and the queued jobs. While latched, no job is accepted and no command reaches the rig.

The controllers-side functions (collection, training, control) come in a :class:`Toolkit`,
so tests can run the worker against fakes without torch or the simulated bench.
"""

from __future__ import annotations

import importlib
import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from datetime import datetime
from typing import Any

import numpy as np

from hardware.errors import ConfigError, ConsoleError, EStopLatchedError, RigBusyError
from hardware.pose import Pose
from hardware.session import RigSession
from hardware.version import software_version
from server.db import jobs as job_store
from server.db import trials as trial_store
from server.db.engine import Database
from server.db.tables import utc_now
from server.errors import ConflictError, JobCancelledError, NotFoundError
from server.events import EventBus
from server.guard import GuardedRig, SnapshotHolder
from server.registry import CONTROLLER_MODEL_KIND, ModelRegistry, to_json

log = logging.getLogger(__name__)

WORKER_OWNER = "console worker"
PROGRESS_WRITE_S = 0.2  # progress reaches the store at most this often (events: always)


def _lazy(module: str, name: str) -> Callable[..., Any]:
    """`module.name`, imported on first call; a missing module is a clear ConfigError."""

    def call(*args: Any, **kwargs: Any) -> Any:
        try:
            target = getattr(importlib.import_module(module), name)
        except (ModuleNotFoundError, AttributeError) as e:
            raise ConfigError(f"{module}.{name} is not available in this build: {e}") from e
        return target(*args, **kwargs)

    call.__name__ = name
    return call


def _optional(module: str, name: str) -> Callable[..., Any] | None:
    """`module.name` when this build has it, else None (the API then answers 503)."""
    try:
        return getattr(importlib.import_module(module), name, None)
    except ModuleNotFoundError:
        return None


@dataclass(frozen=True)
class Toolkit:
    """The controllers-side functions jobs call (see docs/console.md for their contracts)."""

    collect_dataset: Callable[..., Any] = field(
        default_factory=lambda: _lazy("hardware.collect", "collect_dataset"))
    collection_protocol: Callable[..., Any] = field(
        default_factory=lambda: _lazy("hardware.collect", "CollectionProtocol"))
    train_model: Callable[..., Any] = field(
        default_factory=lambda: _lazy("controllers.training", "train_model"))
    save_model: Callable[..., Any] = field(
        default_factory=lambda: _lazy("controllers.models.artifact", "save_model"))
    load_model: Callable[..., Any] = field(
        default_factory=lambda: _lazy("controllers.models.artifact", "load_model"))
    build_controller: Callable[..., Any] = field(
        default_factory=lambda: _lazy("controllers.control", "build_controller"))
    make_target: Callable[..., Any] = field(
        default_factory=lambda: _lazy("controllers.control", "Target"))
    run_trial: Callable[..., Any] = field(
        default_factory=lambda: _lazy("controllers.control", "run_open_loop_trial"))
    run_experiment: Callable[..., Any] | None = field(default_factory=lambda: _optional(
        "controllers.experiments", "run_experiment"))


@dataclass(frozen=True)
class ActiveJobState:
    """What the worker is doing now, for the health check, the stream and the scene."""

    job_id: int
    kind: str
    params: dict[str, Any]
    progress: float = 0.0
    message: str = "running"
    predicted_states: tuple[tuple[float, ...], ...] = ()
    cancel: threading.Event = field(default_factory=threading.Event, repr=False,
                                    compare=False)


@dataclass
class JobContext:
    """What a job function gets: its parameters, the guarded rig and the console's parts."""

    job_id: int
    params: dict[str, Any]
    operator: str
    rig: GuardedRig
    cancel: threading.Event
    worker: Worker

    @property
    def registry(self) -> ModelRegistry:
        return self.worker.registry

    @property
    def toolkit(self) -> Toolkit:
        return self.worker.toolkit

    @property
    def db(self) -> Database:
        return self.worker.db

    def progress(self, fraction: float, message: str | None = None) -> None:
        """Record progress (0..1) and publish it; raises JobCancelledError once cancelled."""
        fraction = float(min(max(fraction, 0.0), 1.0))
        self.worker.set_progress(self.job_id, fraction, message)
        if self.cancel.is_set():
            raise JobCancelledError("the job was cancelled")


JobFunction = Callable[[JobContext], dict[str, Any]]


class Worker:
    """The single consumer of the job queue; the only thread that commands the rig."""

    def __init__(self, db: Database, session: RigSession, registry: ModelRegistry,
                 bus: EventBus, toolkit: Toolkit, *, control_steps: int,
                 control_period_s: float, max_queued: int, idle_refresh_s: float) -> None:
        self.db = db
        self.session = session
        self.registry = registry
        self.bus = bus
        self.toolkit = toolkit
        self.control_steps = control_steps
        self.control_period_s = control_period_s
        self.max_queued = max_queued
        self.idle_refresh_s = idle_refresh_s
        self.snapshot = SnapshotHolder(session.n_inputs)
        self.latched = threading.Event()
        self.latched_at: datetime | None = None
        self._queue: queue.Queue[int | None] = queue.Queue()
        self._lock = threading.Lock()
        self._queued: list[int] = []
        self._submitted_monotonic: dict[int, float] = {}
        self._progress_written = 0.0
        self._active: ActiveJobState | None = None
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._runners: dict[str, JobFunction] = {
            "trial": run_trial_job, "collect": run_collect_job,
            "train": run_train_job, "experiment": run_experiment_job,
        }

    # ----------------------------------------------------------------- lifetime
    def start(self) -> None:
        self.snapshot.refresh_from(self.session)
        self._sync_latch()
        self._thread = threading.Thread(target=self._loop, name="console-worker", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 30.0) -> None:
        """Cancel the running job, drop the queued ones and end the thread."""
        with self._lock:
            pending = list(self._queued)
        for job_id in pending:
            self._cancel_queued(job_id, "the console is shutting down")
        self._stopping.set()
        active = self.active
        if active is not None:
            active.cancel.set()
        self._queue.put(None)
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                log.error("the worker did not stop within %.0f s", timeout_s)

    # ----------------------------------------------------------------- queue
    def submit(self, kind: str, params: dict[str, Any], operator: str) -> int:
        """Record a queued job and hand it to the worker; returns the job id at once."""
        if kind not in self._runners:
            raise ConfigError(f"unknown job kind {kind!r}")
        if self.latched.is_set():
            raise EStopLatchedError("the e-stop is latched: reset it before submitting jobs")
        with self._lock:
            if len(self._queued) >= self.max_queued:
                raise RigBusyError(f"the rig is busy: {len(self._queued)} jobs are queued "
                                   f"(at most {self.max_queued}); try again later")
            with self.db.session() as s:
                job_id = job_store.create_job(s, kind, params, operator).id
            self._queued.append(job_id)
            self._submitted_monotonic[job_id] = time.monotonic()
        self._queue.put(job_id)
        self.bus.publish("job", job_id=job_id, state="queued", kind=kind, progress=0.0)
        return job_id

    def queued_ids(self) -> list[int]:
        with self._lock:
            return list(self._queued)

    @property
    def active(self) -> ActiveJobState | None:
        with self._lock:
            return self._active

    def cancel(self, job_id: int) -> None:
        """Cancel a queued job at once, or ask the running one to stop at its next step."""
        with self._lock:
            active = self._active if self._active and self._active.job_id == job_id else None
            queued = job_id in self._queued
        if active is not None:
            active.cancel.set()
            return
        if queued:
            self._cancel_queued(job_id, "cancelled before it started")
            return
        with self.db.session() as s:
            state = job_store.get_job(s, job_id).state
        raise ConflictError(f"job {job_id} is {state} and can no longer be cancelled")

    def _cancel_queued(self, job_id: int, reason: str) -> bool:
        with self._lock:
            if job_id not in self._queued:
                return False
            self._queued.remove(job_id)
            self._submitted_monotonic.pop(job_id, None)
            with self.db.session() as s:
                job_store.mark_finished(s, job_id, "cancelled", message=reason, error=reason)
        self.bus.publish("job", job_id=job_id, state="cancelled", message=reason)
        return True

    # ----------------------------------------------------------------- e-stop
    def estop(self) -> list[int]:
        """Vent now from this thread, latch, cancel running and queued jobs; their ids."""
        self.latched.set()
        self.latched_at = utc_now()
        try:
            self.session.vent()
        finally:
            cancelled = []
            with self._lock:
                active = self._active
                pending = list(self._queued)
            if active is not None:
                active.cancel.set()
                cancelled.append(active.job_id)
            cancelled += [j for j in pending if self._cancel_queued(j, "cancelled by e-stop")]
            self.snapshot.update(estop_latched=True, commanded_kpa=(0.0,) * self.session.n_inputs)
            self.bus.publish("estop", latched=True, cancelled_job_ids=cancelled)
            log.warning("e-stop: vented, cancelled jobs %s", cancelled)
        return cancelled

    def reset_estop(self) -> None:
        """Clear the latch in the firmware and here; refused while a job is still stopping."""
        if self.active is not None:
            raise ConflictError(f"job {self.active.job_id} is still stopping; retry shortly")
        self.session.reset_estop()
        self.latched.clear()
        self.latched_at = None
        self.snapshot.update(estop_latched=False)
        self.bus.publish("estop", latched=False, cancelled_job_ids=[])

    def _sync_latch(self) -> None:
        """A latch set in the firmware (e.g. before this process started) is honoured."""
        if self.snapshot.get().estop_latched and not self.latched.is_set():
            self.latched.set()
            self.latched_at = utc_now()

    # ----------------------------------------------------------------- running
    def set_progress(self, job_id: int, fraction: float, message: str | None) -> None:
        with self._lock:
            if self._active is not None and self._active.job_id == job_id:
                self._active = replace(self._active, progress=fraction,
                                       message=message or self._active.message)
        now = time.monotonic()
        if now - self._progress_written >= PROGRESS_WRITE_S:
            self._progress_written = now
            fields: dict[str, Any] = {"progress": fraction}
            if message:
                fields["message"] = message[:500]
            with self.db.session() as s:
                job_store.update_job(s, job_id, **fields)
        self.bus.publish("job", job_id=job_id, state="running", progress=fraction,
                         message=message)

    def add_predicted(self, job_id: int, state: tuple[float, ...]) -> None:
        with self._lock:
            if self._active is not None and self._active.job_id == job_id:
                self._active = replace(
                    self._active, predicted_states=(*self._active.predicted_states, state))

    def _loop(self) -> None:
        while True:
            try:
                job_id = self._queue.get(timeout=self.idle_refresh_s)
            except queue.Empty:
                self._refresh()
                continue
            if job_id is None:
                return
            with self._lock:
                if job_id not in self._queued:
                    continue  # cancelled while queued
                self._queued.remove(job_id)
            self._run(job_id)
            self._refresh()

    def _refresh(self) -> None:
        try:
            self.snapshot.refresh_from(self.session)
            self._sync_latch()
        except ConsoleError as e:
            log.warning("rig status unavailable: %s", e)
            self.snapshot.update(connected=False)

    def _run(self, job_id: int) -> None:
        with self.db.session() as s:
            row = job_store.mark_running(s, job_id)
            kind, params, operator = row.kind, dict(row.params), row.operator
        cancel = threading.Event()
        if self._stopping.is_set():
            cancel.set()
        with self._lock:
            self._active = ActiveJobState(job_id, kind, params, cancel=cancel)
        self.bus.publish("job", job_id=job_id, state="running", kind=kind, progress=0.0)
        state, message, result, error = "failed", "", None, None
        rig = GuardedRig(self.session, self.latched, cancel, self.snapshot)
        try:
            with self.session.claim(f"{WORKER_OWNER} (job {job_id})"):
                ctx = JobContext(job_id, params, operator, rig, cancel, self)
                result = self._runners[kind](ctx)
            state, message = "succeeded", "done"
        except (JobCancelledError, EStopLatchedError) as e:
            state, message, error = "cancelled", str(e), str(e)
        except ConsoleError as e:
            state = "cancelled" if cancel.is_set() else "failed"
            message, error = str(e), f"{type(e).__name__}: {e}"
        except Exception as e:  # a bug in a job must not kill the worker thread
            log.exception("job %d crashed", job_id)
            message, error = f"internal error: {e}", f"{type(e).__name__}: {e}"
        finally:
            with self._lock:
                self._active = None
                submitted = self._submitted_monotonic.pop(job_id, None)
        if result is not None and None not in (rig.first_command_monotonic, submitted):
            # The console's speed goal: submit -> first pressure command on the rig.
            result["first_command_latency_s"] = rig.first_command_monotonic - submitted
        with self.db.session() as s:
            job_store.mark_finished(s, job_id, state, message=message[:500], result=result,
                                    error=error[:2000] if error else None)
        self.bus.publish("job", job_id=job_id, state=state, message=message, result=result)
        log.info("job %d (%s) %s: %s", job_id, kind, state, message)


# --------------------------------------------------------------------------- job functions
def _pose_fields(prefix: str, pose: Pose | None) -> dict[str, float | None]:
    values = (None, None, None) if pose is None else (pose.x_mm, pose.y_mm, pose.theta_deg)
    return {f"{prefix}_{n}": v for n, v in zip(("x_mm", "y_mm", "theta_deg"), values,
                                                strict=True)}


def _floats(values: Any) -> list[float] | None:
    if values is None:
        return None
    return [float(v) for v in np.asarray(values, dtype=float).ravel()]


def _predicted_fields(predicted: Any) -> dict[str, float | None]:
    """(x, y[, theta]) with None where the model does not predict a component."""
    values = [] if predicted is None else list(predicted)
    names = ("predicted_x_mm", "predicted_y_mm", "predicted_theta_deg")
    return {n: (None if i >= len(values) or values[i] is None else float(values[i]))
            for i, n in enumerate(names)}


def training_fraction(update: Any) -> float:
    """Progress of a training run from its per-epoch TrainProgress (epoch, max_epochs)."""
    return min(max(float(update.epoch) / max(float(update.max_epochs), 1.0), 0.0), 1.0)


def run_trial_job(ctx: JobContext) -> dict[str, Any]:
    """One open-loop trial (Algorithm 1); every sample is committed as it arrives."""
    p = ctx.params
    kit = ctx.toolkit
    model_row = ctx.registry.resolve(p["controller"], p.get("model_id"))
    model = ctx.registry.load(model_row)
    controller = kit.build_controller(p["controller"], model, ctx.rig.limits,
                                      control_period_s=ctx.worker.control_period_s)
    t = p["target"]
    target = kit.make_target(t["x_mm"], t["y_mm"], t.get("theta_deg"))
    steps = int(p.get("steps") or ctx.worker.control_steps)
    with ctx.db.session() as s:
        trial_id = trial_store.create_trial(
            s, job_id=ctx.job_id, experiment=p.get("experiment"), controller=p["controller"],
            model_id=model_row.id, model_hash=model_row.model_hash,
            target_x_mm=t["x_mm"], target_y_mm=t["y_mm"], target_theta_deg=t.get("theta_deg"),
            imaging_budget=p["imaging_budget"], stage_offset_mm=p.get("stage_offset_mm") or 0.0,
            steps=steps, seed=p.get("seed"),
            plant_config_hash=ctx.rig.provenance().get("plant_config_hash"),
            software_version=software_version(), operator=ctx.operator,
            provenance={"rig": ctx.rig.provenance(), "model": model_row.name,
                        "model_manifest_kind": model_row.kind},
        ).id
    ctx.worker.bus.publish("trial", trial_id=trial_id, job_id=ctx.job_id, status="running")
    seq = 0
    first_pose: list[Pose] = []

    def on_sample(sample: Any) -> None:
        nonlocal seq
        measured: Pose | None = sample.measured
        if measured is not None and not first_pose:
            first_pose.append(measured)
        predicted = _predicted_fields(sample.predicted)
        with ctx.db.session() as s:
            trial_store.add_sample(
                s, trial_id, seq, time_s=float(sample.time_s), phase=str(sample.phase),
                stage_mm=None if sample.stage_mm is None else float(sample.stage_mm),
                commanded_kpa=_floats(sample.p_cmd_kpa) or [],
                measured_kpa=_floats(sample.p_meas_kpa), **predicted,
                **_pose_fields("measured", measured),
            )
        if predicted["predicted_x_mm"] is not None:
            ctx.worker.add_predicted(ctx.job_id, tuple(
                v for v in predicted.values() if v is not None))
        ctx.worker.bus.publish(
            "sample", job_id=ctx.job_id, trial_id=trial_id, seq=seq, time_s=sample.time_s,
            phase=sample.phase, commanded_kpa=_floats(sample.p_cmd_kpa),
            measured_pose=None if measured is None else [measured.x_mm, measured.y_mm,
                                                         measured.theta_deg])
        seq += 1
        ctx.progress(min(seq / max(steps, 1), 0.99), f"step {seq} of about {steps}")

    try:
        result = kit.run_trial(ctx.rig, controller, target, steps,
                               imaging_budget=p["imaging_budget"],
                               stage_offset_mm=p.get("stage_offset_mm"),
                               on_sample=on_sample, cancel=ctx.cancel)
    except BaseException as e:
        status = "cancelled" if isinstance(e, JobCancelledError | EStopLatchedError) \
            or ctx.cancel.is_set() else "failed"
        with ctx.db.session() as s:
            trial_store.finish_trial(s, trial_id, status=status, finished_at=utc_now(),
                                     error=f"{type(e).__name__}: {e}"[:2000],
                                     **_pose_fields("initial", first_pose[0] if first_pose
                                                    else None))
        ctx.worker.bus.publish("trial", trial_id=trial_id, job_id=ctx.job_id, status=status)
        raise
    images = int(result.images_used)
    clipped = getattr(result.plan, "clipped_steps", None)
    with ctx.db.session() as s:
        trial_store.finish_trial(
            s, trial_id, status="succeeded", finished_at=utc_now(),
            position_error_mm=float(result.error_mm),
            orientation_error_deg=None if result.error_deg is None else float(result.error_deg),
            time_to_stable_s=None if result.time_to_stable_s is None
            else float(result.time_to_stable_s),
            images_used=images, clipped_steps=None if clipped is None else int(clipped),
            **_pose_fields("initial", first_pose[0] if first_pose else None),
            **_pose_fields("final", result.final_pose),
        )
    summary = {"trial_id": trial_id, "position_error_mm": float(result.error_mm),
               "orientation_error_deg": None if result.error_deg is None
               else float(result.error_deg),
               "time_to_stable_s": result.time_to_stable_s, "images_used": images}
    ctx.worker.bus.publish("trial", job_id=ctx.job_id, status="succeeded", **summary)
    return summary


def run_collect_job(ctx: JobContext) -> dict[str, Any]:
    """Collect a dataset with the paper's protocol through the guarded rig and store it."""
    p = ctx.params
    kit = ctx.toolkit
    protocol = kit.collection_protocol(trial_sizes=tuple(p["trial_sizes"]))
    dataset = kit.collect_dataset(
        ctx.rig, protocol, seed=p["seed"],
        progress=lambda done, total: ctx.progress(0.99 * done / total,
                                                  f"{done} of {total} samples"))
    row = ctx.registry.add_dataset(dataset, p["name"], "collected", ctx.operator)
    return {"dataset_id": row.id, "name": row.name, "n_samples": row.n_samples}


def run_train_job(ctx: JobContext) -> dict[str, Any]:
    """Train a model on a stored dataset and register it (optionally as the active one)."""
    p = ctx.params
    kit = ctx.toolkit
    dataset = ctx.registry.load_dataset(p["dataset_id"])
    state_columns = ("x_mm", "y_mm") if p.get("position_only") else None

    def progress(update: Any) -> None:
        ctx.progress(0.99 * training_fraction(update),
                     f"training {getattr(update, 'phase', '')} epoch {update.epoch}")

    model, report = kit.train_model(p["kind"], dataset, preset=p["preset"], seed=p["seed"],
                                    state_columns=state_columns, progress=progress)
    row = ctx.registry.add_model(
        model, name=p["name"], kind=p["kind"], dataset_id=p["dataset_id"],
        preset=p["preset"], seed=p["seed"], metrics=to_json(report), operator=ctx.operator,
        activate=bool(p.get("activate")))
    return {"model_id": row.id, "name": row.name, "kind": row.kind}


def run_experiment_job(ctx: JobContext) -> dict[str, Any]:
    """Exp 1 or Exp 2: the experiment script picks targets; each attempt is a stored trial."""
    runner = ctx.toolkit.run_experiment
    if runner is None:
        raise ConfigError("no experiment runner (controllers.experiments) in this build")
    p = ctx.params
    experiment = p["experiment"]
    controllers = p.get("controllers") or list(CONTROLLER_MODEL_KIND)
    done: list[dict[str, Any]] = []

    def run_one(controller: str, target_x_mm: float, target_y_mm: float,
                target_theta_deg: float | None = None, stage_offset_mm: float | None = None,
                imaging_budget: int = 0) -> dict[str, Any]:
        if controller not in controllers:
            raise NotFoundError(f"controller {controller!r} is not part of this run")
        trial_ctx = JobContext(ctx.job_id, {
            "controller": controller, "model_id": None, "experiment": experiment,
            "target": {"x_mm": target_x_mm, "y_mm": target_y_mm,
                       "theta_deg": target_theta_deg},
            "imaging_budget": imaging_budget, "stage_offset_mm": stage_offset_mm,
            "seed": p.get("seed"),
        }, ctx.operator, ctx.rig, ctx.cancel, ctx.worker)
        outcome = run_trial_job(trial_ctx)
        done.append(outcome)
        return outcome

    report = runner(experiment, session=ctx.rig, run_trial=run_one, controllers=controllers,
                    seed=p.get("seed", 0), cancel=ctx.cancel)
    return {"experiment": experiment, "trial_ids": [d["trial_id"] for d in done],
            "report": to_json(report) if report is not None else None}
