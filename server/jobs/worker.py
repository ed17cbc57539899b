"""The job worker: one thread owns the rig session and runs queued jobs one at a time.

The API and the scene only create job rows and put their ids on the queue; the worker
claims the session, runs the job's function with a :class:`JobContext` (a guarded view of
the rig, a cancel flag, progress reporting, the registry) and records how it ended. A second
job waits behind the first; it never runs beside it.

Every way out of a job (succeeded, failed, cancelled, crashed) ends with zero targets
(``session.zero_targets()``, outside the guard, unless latched: then the chambers are vented
already), and then with the stage back home (server/jobs/stage.py: the worker homes it when
it starts, and every trial starts there). VENT is only for the e-stop and the firmware's
watchdog.

The e-stop is the one exception to the queue: :meth:`Worker.estop` latches, writes the VENT
line from the calling thread (its reply is awaited on a thread of its own) and sets the
running job's cancel flag, all in memory and at once; the queued jobs' rows are marked
cancelled afterwards on another thread. ``_lock`` guards only in-memory state and is never
held across I/O, so the e-stop, the health check and the stream never wait for the
database or the rig.

While idle, the worker refreshes the rig snapshot from ``session.status()`` (health reads
it), takes over a latch the firmware reports (its watchdog's, say) with its reason, logs the
faults the driver recovered, and tries ``session.reconnect()`` while the rig is
disconnected.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from concurrent.futures import Future
from dataclasses import dataclass, replace
from typing import Any

from hardware.errors import ConfigError, ConsoleError, EStopLatchedError, RigBusyError
from server.db import jobs as job_store
from server.db.engine import Database
from server.errors import ConflictError
from server.events import EventBus
from server.guard import GuardedRig, SnapshotHolder
from server.jobs.collect import run_collect_job
from server.jobs.context import ActiveJobState, JobContext, JobFunction
from server.jobs.ending import JobOutcome, ended_by, succeeded
from server.jobs.estop import ESTOP_REASON, NOT_LATCHED, EStopLatch, Venter
from server.jobs.experiment import run_experiment_job
from server.jobs.stage import StageHome
from server.jobs.toolkit import Toolkit
from server.jobs.train import run_train_job
from server.jobs.trial import run_trial_job
from server.registry import ModelRegistry
from server.rig import ConsoleRig

log = logging.getLogger(__name__)

WORKER_OWNER = "console worker"
PROGRESS_WRITE_S = 0.2  # progress reaches the store at most this often (events: always)
RECONNECT_INTERVAL_S = 2.0  # while disconnected, the idle worker tries this often


@dataclass(frozen=True)
class QueuedJob:
    """A submitted job as the worker keeps it in memory (its row is in the store)."""

    kind: str
    params: dict[str, Any]
    operator: str
    submitted_monotonic: float


@dataclass(frozen=True)
class EStop:
    """What an e-stop did: the jobs it cancelled, and the vent, still in flight."""

    cancelled_job_ids: list[int]
    vented: Future[None]


class Worker:
    """The single consumer of the job queue; the only thread that commands the rig."""

    def __init__(self, db: Database, session: ConsoleRig, registry: ModelRegistry,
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
        self.latch = EStopLatch()
        self.stage_home = StageHome(control_period_s)
        self._venter = Venter(session.send_vent)
        self._queue: queue.Queue[int | None] = queue.Queue()
        self._lock = threading.Lock()  # in-memory state only: never held across I/O
        self._submit_lock = threading.Lock()  # one capacity check + insert at a time
        self._queued: dict[int, QueuedJob] = {}
        self._progress_written = 0.0
        self._next_reconnect = 0.0
        self._active: ActiveJobState | None = None
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._runners: dict[str, JobFunction] = {
            "trial": run_trial_job, "collect": run_collect_job,
            "train": run_train_job, "experiment": run_experiment_job,
        }

    # ----------------------------------------------------------------- lifetime
    def start(self) -> None:
        """Home the stage (before any job can run), then take jobs."""
        self._refresh()
        self._home_stage()
        self._thread = threading.Thread(target=self._loop, name="console-worker", daemon=True)
        self._thread.start()

    def _home_stage(self) -> None:
        try:
            with self.session.claim(f"{WORKER_OWNER} (homing the stage)"):
                self.stage_home.home(self.session)
        except ConsoleError as e:  # latched, say: the first trial homes it
            log.warning("the stage was not homed at start-up: %s", e)
        self._refresh()

    def start_stage_mm(self) -> float:
        """Where the next trial's stage stands when it starts: home (or, until homed, where
        the stage is now); what the API checks a target's stage offset from."""
        home = self.stage_home.position_mm
        return self.snapshot.get().stage_mm if home is None else home

    def stop(self, timeout_s: float = 30.0) -> None:
        """Cancel the running job, drop the queued ones and end the thread."""
        self._stopping.set()
        self._cancel_queued_rows(self._take_queued(), "the console is shutting down")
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
        with self._submit_lock:
            self._refuse_while_latched()
            with self._lock:
                waiting = len(self._queued)
            if waiting >= self.max_queued:
                raise RigBusyError(f"the rig is busy: {waiting} jobs are queued "
                                   f"(at most {self.max_queued}); try again later")
            with self.db.session() as s:
                job_id = job_store.create_job(s, kind, params, operator).id
            with self._lock:  # an e-stop after the check above must still see this job
                stopped = self.latch.is_set()
                if not stopped:
                    self._queued[job_id] = QueuedJob(kind, params, operator, time.monotonic())
        if stopped:
            self._cancel_queued_rows([job_id], "cancelled by e-stop")
            self._refuse_while_latched()
        self._queue.put(job_id)
        self.bus.publish("job", job_id=job_id, state="queued", kind=kind, progress=0.0)
        return job_id

    def _refuse_while_latched(self) -> None:
        if self.latch.is_set():
            raise EStopLatchedError("the e-stop is latched: reset it before submitting jobs")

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
            queued = self._queued.pop(job_id, None) is not None
        if active is not None:
            active.cancel.set()
            return
        if queued:
            self._cancel_queued_rows([job_id], "cancelled before it started")
            return
        with self.db.session() as s:
            state = job_store.get_job(s, job_id).state
        raise ConflictError(f"job {job_id} is {state} and can no longer be cancelled")

    def _take_queued(self) -> list[int]:
        with self._lock:
            taken = list(self._queued)
            self._queued.clear()
        return taken

    def _cancel_queued_rows(self, job_ids: list[int], reason: str) -> None:
        for job_id in job_ids:
            with self.db.session() as s:
                job_store.mark_finished(s, job_id, "cancelled", message=reason, error=reason)
            self.bus.publish("job", job_id=job_id, state="cancelled", message=reason)

    # ----------------------------------------------------------------- e-stop
    def estop(self) -> EStop:
        """Latch, vent and cancel now, touching nothing that long work holds.

        The latch is set first (the guard then refuses every further command), the VENT
        line is written from this thread (its reply awaited on another), the running job's
        cancel flag is set and the queue is emptied in memory; the queued jobs' rows are
        marked cancelled on another thread.
        """
        self.latch.trip(ESTOP_REASON)
        vented = self._venter.request()
        with self._lock:  # one look at both: a job is either running, queued, or not yet
            active = self._active  # popped (and then starts cancelled, see _loop)
            pending = list(self._queued)
            self._queued.clear()
        if active is not None:
            active.cancel.set()
        vented.add_done_callback(self._after_vent)
        cancelled = ([] if active is None else [active.job_id]) + pending
        self.bus.publish("estop", latched=True, cancelled_job_ids=cancelled)
        threading.Thread(target=self._record_estop, args=(cancelled, pending),
                         name="estop-bookkeeping", daemon=True).start()
        return EStop(cancelled, vented)

    def _record_estop(self, cancelled: list[int], pending: list[int]) -> None:
        """Off the e-stop's path (the log and the store are I/O): the log line, the queued
        jobs' rows."""
        log.warning("e-stop: latched, vent sent, cancelled jobs %s", cancelled)
        self._cancel_queued_rows(pending, "cancelled by e-stop")

    def _after_vent(self, vented: Future[None]) -> None:
        if vented.exception() is None:
            self.snapshot.update(estop_latched=True, vented=True, latch_reason=ESTOP_REASON,
                                 commanded_kpa=(0.0,) * self.session.n_inputs)

    def reset_estop(self) -> None:
        """Clear the latch in the firmware and here, once nothing is still stopping.

        Latched means the console's latch (what health and GET /estop show), or, with no
        job running, the firmware's as last read; a job's snapshot may be stale, so while
        one runs only the console's latch counts."""
        active = self.active
        firmware_latched = active is None and self.snapshot.get().estop_latched
        if not (self.latch.is_set() or firmware_latched):
            raise ConflictError("nothing to reset: the e-stop is not latched")
        if active is not None:
            raise ConflictError(f"job {active.job_id} is still stopping after the e-stop; "
                                "retry shortly")
        self.session.reset_estop()
        self.latch.clear()
        self.snapshot.update(estop_latched=False, latch_reason=NOT_LATCHED)
        self.bus.publish("estop", latched=False, cancelled_job_ids=[])
        log.warning("e-stop reset")

    # ----------------------------------------------------------------- progress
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

    def take_faults(self, job_id: int | None) -> list[dict[str, Any]]:
        """The faults the driver recovered since the last call, logged and published; as
        JSON for the record of the job or trial they happened in."""
        events = [{"kind": e.kind, "message": e.message, "time_s": float(e.time_s)}
                  for e in self.session.take_fault_events()]
        for event in events:
            log.warning("recovered rig fault (job %s): %s: %s", job_id, event["kind"],
                        event["message"])
            self.bus.publish("fault", job_id=job_id, **event)
        return events

    # ----------------------------------------------------------------- the thread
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
                job = self._queued.pop(job_id, None)
                if job is not None:  # else: cancelled while queued
                    cancel = threading.Event()
                    if self._stopping.is_set() or self.latch.is_set():
                        cancel.set()
                    self._active = ActiveJobState(job_id, job.kind, job.params, cancel=cancel)
            if job is not None:
                self._run(job_id, job, cancel)
                self._refresh()

    def _refresh(self) -> None:
        """Idle: read the rig's status into the snapshot; reconnect while disconnected."""
        try:
            status = self.session.status()
        except ConsoleError as e:
            log.warning("rig status unavailable: %s", e)
            self.snapshot.update(connected=False)
            self._reconnect()
            return
        self.snapshot.record_status(status, self.session.backbone_mm())
        reason = status.latch_reason if status.latch_reason != NOT_LATCHED else ESTOP_REASON
        if status.estop_latched and self.latch.trip(reason):
            log.warning("the firmware is latched (%s): jobs are refused until a reset", reason)
        self.take_faults(None)
        if not status.connected:
            self._reconnect()

    def _reconnect(self) -> None:
        now = time.monotonic()
        if now < self._next_reconnect:
            return
        self._next_reconnect = now + RECONNECT_INTERVAL_S
        try:
            self.session.reconnect()
        except ConsoleError as e:
            log.warning("rig still disconnected: %s", e)
            return
        log.warning("rig reconnected")
        self.stage_home.forget()  # a restarted firmware has lost it
        self._next_reconnect = 0.0
        self._refresh()

    def _run(self, job_id: int, job: QueuedJob, cancel: threading.Event) -> None:
        with self.db.session() as s:
            job_store.mark_running(s, job_id)
        self.bus.publish("job", job_id=job_id, state="running", kind=job.kind, progress=0.0)
        self.take_faults(None)  # recovered while idle: no job's
        rig = GuardedRig(self.session, self.latch, cancel, self.snapshot)
        try:
            outcome = self._execute(job_id, job, rig, cancel)
        finally:
            with self._lock:
                self._active = None
        self.take_faults(job_id)
        result = outcome.result
        if result is not None and rig.first_command_monotonic is not None:
            # The console's speed goal: submit -> first pressure command on the rig.
            result["first_command_latency_s"] = (rig.first_command_monotonic
                                                 - job.submitted_monotonic)
        with self.db.session() as s:
            job_store.mark_finished(s, job_id, outcome.state, message=outcome.message[:500],
                                    result=result,
                                    error=outcome.error[:2000] if outcome.error else None)
        self.bus.publish("job", job_id=job_id, state=outcome.state, message=outcome.message,
                         result=result)
        log.info("job %d (%s) %s: %s", job_id, job.kind, outcome.state, outcome.message)

    def _execute(self, job_id: int, job: QueuedJob, rig: GuardedRig,
                 cancel: threading.Event) -> JobOutcome:
        """Run the job in the claim and end it at zero targets whichever way it ends."""
        try:
            with self.session.claim(f"{WORKER_OWNER} (job {job_id})"):
                try:
                    ctx = JobContext(job_id, job.params, job.operator, rig, cancel, self)
                    outcome = succeeded(self._runners[job.kind](ctx))
                except Exception as e:
                    if not isinstance(e, ConsoleError):  # a bug must not kill the worker
                        log.exception("job %d crashed", job_id)
                    outcome = self.outcome_of(e, cancel)
                finally:
                    problem = self._end_at_zero()
                    self._end_at_home()
        except RigBusyError as e:  # the claim itself: someone else holds the rig
            return ended_by(e, cancelled=False, operator_latched=False,
                            firmware_latch_reason="none")
        return outcome if problem is None else outcome.with_problem(problem)

    def _end_at_zero(self) -> str | None:
        """Zero targets after a job (unless latched: vented already); the problem, if any."""
        if self.latch.is_set():
            return None
        try:
            self.session.zero_targets()
        except ConsoleError as e:
            log.error("could not zero the chambers after the job: %s", e)
            return f"zeroing the chambers failed: {type(e).__name__}: {e}"
        self.snapshot.update(commanded_kpa=(0.0,) * self.session.n_inputs)
        return None

    def _end_at_home(self) -> None:
        """Return the stage home after a job (unless latched: nothing moves then); a failure
        is logged, and the next trial returns it before it starts."""
        if self.latch.is_set():
            return
        try:
            self.stage_home.return_home(self.session, stop=self.latch.is_set)
        except ConsoleError as e:
            log.error("could not return the stage home after the job: %s", e)

    def outcome_of(self, error: BaseException, cancel: threading.Event) -> JobOutcome:
        """How a job (and its trial) that raised `error` ended, and why."""
        return ended_by(error, cancelled=cancel.is_set(), operator_latched=self.latch.is_set(),
                        firmware_latch_reason=self._firmware_latch_reason(error))

    def _firmware_latch_reason(self, error: BaseException) -> str:
        if not isinstance(error, EStopLatchedError) or self.latch.is_set():
            return "none"
        try:
            return str(self.session.status().latch_reason)
        except ConsoleError as e:
            return f"unknown: {e}"
