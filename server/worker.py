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

from controllers.control import METHOD_KINDS
from hardware.errors import ConfigError, ConsoleError, EStopLatchedError, RigBusyError
from hardware.pose import STATE_NAMES, Pose
from hardware.session import RigSession
from hardware.version import software_version
from server.db import jobs as job_store
from server.db import trials as trial_store
from server.db.engine import Database
from server.db.tables import ModelRow, utc_now
from server.errors import ConflictError, JobCancelledError, UnavailableError
from server.events import EventBus
from server.guard import GuardedRig, SnapshotHolder
from server.registry import ModelRegistry, to_json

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


@dataclass(frozen=True)
class ExperimentSpec:
    """How the console runs one of the paper's experiments.

    ``run(session, controllers, out_dir, seed, on_attempt, on_sample)`` drives the rig; it
    calls ``on_sample(start, sample)`` with each TrialSample as it is taken (``start``: the
    AttemptStart it belongs to: experiment, method, target_id, attempt, target,
    imaging_budget, steps, stage_offset_mm) and ``on_attempt`` with each finished Attempt
    (method, target_id, attempt, status, result: TrialResult, extra); ``state_columns`` are
    the states its models use.
    """

    state_columns: tuple[str, ...]
    attempts_per_method: int
    run: Callable[..., Any]


def paper_experiments() -> dict[str, ExperimentSpec]:
    """Exp 1 / Exp 2 from controllers.experiments, as far as this build has them."""
    try:
        module = importlib.import_module("controllers.experiments")
    except ModuleNotFoundError:
        return {}
    specs: dict[str, ExperimentSpec] = {}
    if hasattr(module, "run_exp1"):
        def exp1(session, controllers, out_dir, seed, on_attempt, on_sample):
            config = module.Exp1Config(seed=seed)
            return module.run_exp1(session, controllers, out_dir, config, progress=on_attempt,
                                    on_sample=on_sample)

        default = module.Exp1Config()
        specs["exp1"] = ExperimentSpec(("x_mm", "y_mm"),
                                       default.n_targets * len(default.imaging_budgets), exp1)
    if hasattr(module, "run_exp2"):
        def exp2(session, controllers, out_dir, seed, on_attempt, on_sample):
            config = module.Exp2Config(seed=seed)
            return module.run_exp2(session, controllers, out_dir, config, progress=on_attempt,
                                    on_sample=on_sample)

        from controllers.phantom import load_phantom

        specs["exp2"] = ExperimentSpec(
            STATE_NAMES, len(load_phantom().targets) * module.Exp2Config().attempts, exp2)
    return specs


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
    experiments: dict[str, ExperimentSpec] = field(
        default_factory=lambda: paper_experiments())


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

    def clear_predicted(self, job_id: int) -> None:
        """A new trial of the job (an experiment's next attempt) starts a fresh plan path."""
        with self._lock:
            if self._active is not None and self._active.job_id == job_id:
                self._active = replace(self._active, predicted_states=())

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
    return {f"{prefix}_{n}": v for n, v in zip(STATE_NAMES, values, strict=True)}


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


class TrialRecorder:
    """Writes one trial and its samples to the store, each sample in its own commit, and
    publishes them on the live stream; used live by trials and after each experiment
    attempt."""

    def __init__(self, ctx: JobContext, model_row: ModelRow, controller: str,
                 target: dict[str, Any], steps: int, imaging_budget: int,
                 stage_offset_mm: float | None, experiment: str | None = None) -> None:
        self.ctx = ctx
        self.seq = 0
        self.first_pose: Pose | None = None
        provenance = ctx.rig.provenance()
        with ctx.db.session() as s:
            self.trial_id = trial_store.create_trial(
                s, job_id=ctx.job_id, experiment=experiment, controller=controller,
                model_id=model_row.id, model_hash=model_row.model_hash,
                target_x_mm=target["x_mm"], target_y_mm=target["y_mm"],
                target_theta_deg=target.get("theta_deg"),
                imaging_budget=int(imaging_budget),
                stage_offset_mm=float(stage_offset_mm or 0.0), steps=steps,
                seed=ctx.params.get("seed"),
                plant_config_hash=provenance.get("plant_config_hash"),
                software_version=software_version(), operator=ctx.operator,
                provenance={"rig": provenance, "model": model_row.name,
                            "model_kind": model_row.kind},
            ).id
        ctx.worker.clear_predicted(ctx.job_id)
        ctx.worker.bus.publish("trial", trial_id=self.trial_id, job_id=ctx.job_id,
                               status="running")

    def sample(self, sample: Any) -> None:
        """Store one TrialSample (time_s, phase, p_cmd_kpa, p_meas_kpa, stage_mm,
        predicted, measured) and publish it."""
        measured: Pose | None = sample.measured
        if measured is not None and self.first_pose is None:
            self.first_pose = measured
        predicted = _predicted_fields(sample.predicted)
        with self.ctx.db.session() as s:
            trial_store.add_sample(
                s, self.trial_id, self.seq, time_s=float(sample.time_s),
                phase=str(sample.phase),
                stage_mm=None if sample.stage_mm is None else float(sample.stage_mm),
                commanded_kpa=_floats(sample.p_cmd_kpa) or [],
                measured_kpa=_floats(sample.p_meas_kpa), **predicted,
                **_pose_fields("measured", measured),
            )
        if predicted["predicted_x_mm"] is not None:
            self.ctx.worker.add_predicted(self.ctx.job_id, tuple(
                v for v in predicted.values() if v is not None))
        self.ctx.worker.bus.publish(
            "sample", job_id=self.ctx.job_id, trial_id=self.trial_id, seq=self.seq,
            time_s=sample.time_s, phase=sample.phase, commanded_kpa=_floats(sample.p_cmd_kpa),
            measured_pose=None if measured is None else [measured.x_mm, measured.y_mm,
                                                         measured.theta_deg])
        self.seq += 1

    def finish(self, result: Any, **extra_provenance: Any) -> dict[str, Any]:
        """Record a TrialResult; returns the summary the job reports."""
        images = int(result.images_used)
        with self.ctx.db.session() as s:
            row = trial_store.finish_trial(
                s, self.trial_id, status="succeeded", finished_at=utc_now(),
                position_error_mm=float(result.error_mm),
                orientation_error_deg=_optional_float(result.error_deg),
                time_to_stable_s=_optional_float(result.time_to_stable_s),
                images_used=images, clipped_steps=int(result.plan.clipped_steps),
                **_pose_fields("initial", self.first_pose),
                **_pose_fields("final", result.final_pose),
            )
            if extra_provenance:
                row.provenance = {**row.provenance, **extra_provenance}
        summary = {"trial_id": self.trial_id, "position_error_mm": float(result.error_mm),
                   "orientation_error_deg": _optional_float(result.error_deg),
                   "time_to_stable_s": _optional_float(result.time_to_stable_s),
                   "images_used": images}
        self.ctx.worker.bus.publish("trial", job_id=self.ctx.job_id, status="succeeded",
                                    **summary)
        return summary

    def fail(self, error: BaseException) -> None:
        cancelled = isinstance(error, JobCancelledError | EStopLatchedError) \
            or self.ctx.cancel.is_set()
        status = "cancelled" if cancelled else "failed"
        with self.ctx.db.session() as s:
            trial_store.finish_trial(s, self.trial_id, status=status, finished_at=utc_now(),
                                     error=f"{type(error).__name__}: {error}"[:2000],
                                     **_pose_fields("initial", self.first_pose))
        self.ctx.worker.bus.publish("trial", trial_id=self.trial_id, job_id=self.ctx.job_id,
                                    status=status)


def _optional_float(value: Any) -> float | None:
    return None if value is None else float(value)


def _controller(ctx: JobContext, method: str, model_row: ModelRow) -> Any:
    return ctx.toolkit.build_controller(method, ctx.registry.load(model_row), ctx.rig.limits,
                                        control_period_s=ctx.worker.control_period_s)


def run_trial_job(ctx: JobContext) -> dict[str, Any]:
    """One open-loop trial (Algorithm 1); every sample is committed as it arrives."""
    p = ctx.params
    model_row = ctx.registry.resolve(p["controller"], p.get("model_id"))
    controller = _controller(ctx, p["controller"], model_row)
    t = p["target"]
    target = ctx.toolkit.make_target(t["x_mm"], t["y_mm"], t.get("theta_deg"))
    steps = int(p.get("steps") or ctx.worker.control_steps)
    recorder = TrialRecorder(ctx, model_row, p["controller"], t, steps, p["imaging_budget"],
                             p.get("stage_offset_mm"))

    def on_sample(sample: Any) -> None:
        recorder.sample(sample)
        ctx.progress(min(recorder.seq / max(steps, 1), 0.99),
                     f"step {recorder.seq} of about {steps}")

    try:
        result = ctx.toolkit.run_trial(ctx.rig, controller, target, steps,
                                       imaging_budget=p["imaging_budget"],
                                       stage_offset_mm=p.get("stage_offset_mm"),
                                       on_sample=on_sample, cancel=ctx.cancel)
    except BaseException as e:
        recorder.fail(e)
        raise
    return recorder.finish(result)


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
    """Exp 1 or Exp 2 as one job: the experiment script drives the rig, and each attempt
    becomes a stored trial labelled with the experiment, its samples committed as they
    arrive (like a single trial's)."""
    p = ctx.params
    name = p["experiment"]
    spec = ctx.toolkit.experiments.get(name)
    if spec is None:
        raise UnavailableError(f"this build has no {name} runner in controllers.experiments")
    methods = p.get("controllers") or list(METHOD_KINDS)
    rows = {m: ctx.registry.resolve_for_states(m, spec.state_columns) for m in methods}
    controllers = {m: _controller(ctx, m, row) for m, row in rows.items()}
    expected = spec.attempts_per_method * len(methods)
    trial_ids: list[int] = []
    open_trial: dict[Any, TrialRecorder] = {}  # the attempt whose samples are arriving

    def on_sample(start: Any, sample: Any) -> None:
        if start not in open_trial:
            open_trial.clear()
            target = {"x_mm": start.target.x_mm, "y_mm": start.target.y_mm,
                      "theta_deg": start.target.theta_deg}
            open_trial[start] = TrialRecorder(
                ctx, rows[start.method], start.method, target, start.steps,
                start.imaging_budget, start.stage_offset_mm, experiment=name)
        open_trial[start].sample(sample)

    def on_attempt(attempt: Any) -> None:
        (recorder,) = open_trial.values()
        open_trial.clear()
        recorder.finish(attempt.result, attempt={
            "target_id": attempt.target_id, "attempt": attempt.attempt,
            "status": attempt.status, **to_json(getattr(attempt, "extra", {}))})
        trial_ids.append(recorder.trial_id)
        ctx.progress(min(len(trial_ids) / expected, 0.99),
                     f"{len(trial_ids)} of {expected} attempts")

    out_dir = ctx.registry.data_dir / "experiments" / f"{name}-job{ctx.job_id}"
    try:
        outcome = spec.run(ctx.rig, controllers, out_dir, int(p.get("seed") or 0), on_attempt,
                           on_sample)
    except BaseException as e:
        for recorder in open_trial.values():  # the attempt it stopped in
            recorder.fail(e)
        raise
    files = {k: str(v) for k, v in getattr(outcome, "files", {}).items()}
    return {"experiment": name, "trial_ids": trial_ids, "files": files}
