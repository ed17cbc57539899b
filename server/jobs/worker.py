"""The job worker: one thread owns the rig session and runs queued jobs one at a time.

The API and the scene only create job rows and put their ids on the queue; the worker
claims the session, runs the job's function with a :class:`JobContext` (a guarded view of
the rig, a cancel flag, progress reporting, the registry) and records how it ended. A second
job waits behind the first; it never runs beside it. The e-stop is the one exception to the
queue: :meth:`Worker.estop` vents from the caller's thread at once, latches, and cancels the
running and the queued jobs. While latched, no job is accepted and no command reaches the rig.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import replace
from datetime import datetime
from typing import Any

from hardware.errors import ConfigError, ConsoleError, EStopLatchedError, RigBusyError
from hardware.session import RigSession
from server.db import jobs as job_store
from server.db.engine import Database
from server.db.tables import utc_now
from server.errors import ConflictError, JobCancelledError
from server.events import EventBus
from server.guard import GuardedRig, SnapshotHolder
from server.jobs.collect import run_collect_job
from server.jobs.context import ActiveJobState, JobContext, JobFunction
from server.jobs.experiment import run_experiment_job
from server.jobs.toolkit import Toolkit
from server.jobs.train import run_train_job
from server.jobs.trial import run_trial_job
from server.registry import ModelRegistry

log = logging.getLogger(__name__)

WORKER_OWNER = "console worker"
PROGRESS_WRITE_S = 0.2  # progress reaches the store at most this often (events: always)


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


