"""Repository functions for jobs: the durable record of what the worker was asked to do.

A job belongs to the rig whose console took it: only that console's worker runs, cancels
or, after a crash, interrupts it; every console lists them all.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from server.db.rows import assign_fields, insert_row, rig_of, row_by_id
from server.db.tables import JobRow, TrialRow, utc_now
from server.errors import ConflictError

UNFINISHED = ("queued", "running")
FINISHED = ("succeeded", "failed", "cancelled", "interrupted")
NEVER_STARTED = "the console stopped before the job started"
STOPPED_RUNNING = ("the console stopped while the job ran (a crash or a kill); the samples "
                   "recorded so far are kept")


def create_job(session: Session, kind: str, params: dict[str, Any], operator: str) -> JobRow:
    return insert_row(session, JobRow(kind=kind, state="queued", progress=0.0, message="queued",
                                      params=params, result=None, error=None,
                                      operator=operator, rig_id=rig_of(session)))


def get_job(session: Session, job_id: int) -> JobRow:
    return row_by_id(session, JobRow, job_id, "job")


def refuse_another_rigs_job(session: Session, job_id: int) -> None:
    """ConflictError naming the rig when `job_id` belongs to another console's rig: only the
    worker that holds a rig can stop its job."""
    job = get_job(session, job_id)
    here = rig_of(session)
    if job.rig_id != here:
        raise ConflictError(f"job {job_id} ({job.state}) belongs to rig {job.rig_id!r}, not to "
                            f"this console's rig {here!r}; cancel it on that rig's console")


def list_jobs(
    session: Session, state: str | None = None, offset: int = 0, limit: int = 50,
    rig: str | None = None,
) -> tuple[list[JobRow], int]:
    query = select(JobRow)
    if state is not None:
        query = query.where(JobRow.state == state)
    if rig is not None:
        query = query.where(JobRow.rig_id == rig)
    total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    rows = session.scalars(query.order_by(JobRow.id.desc()).offset(offset).limit(limit))
    return list(rows), total


def unfinished_jobs(session: Session) -> list[JobRow]:
    """Queued and running jobs of every rig, oldest first (the names they will create and
    the models they will use are taken on a shared store too)."""
    query = select(JobRow).where(JobRow.state.in_(UNFINISHED)).order_by(JobRow.id)
    return list(session.scalars(query))


def update_job(session: Session, job_id: int, **fields: Any) -> JobRow:
    return assign_fields(session, get_job(session, job_id), fields)


def mark_running(session: Session, job_id: int) -> JobRow:
    return update_job(session, job_id, state="running", started_at=utc_now(),
                      message="running")


def mark_finished(
    session: Session, job_id: int, state: str, *, message: str,
    result: dict[str, Any] | None = None, error: str | None = None,
) -> JobRow:
    if state not in FINISHED:
        raise ValueError(f"{state!r} is not a final job state")
    progress = 1.0 if state == "succeeded" else get_job(session, job_id).progress
    return update_job(session, job_id, state=state, finished_at=utc_now(), message=message,
                      result=result, error=error, progress=progress)


def interrupt_unfinished(session: Session) -> int:
    """Jobs and trials a previous process of this rig's console left open (it crashed or
    was killed) end as interrupted, their samples kept; returns how many jobs. Another rig's
    open jobs are that rig's console's, running now perhaps: they are left alone."""
    now = utc_now()
    rig = rig_of(session)
    count = 0
    for state, reason in (("queued", NEVER_STARTED), ("running", STOPPED_RUNNING)):
        jobs = session.execute(
            update(JobRow).where(JobRow.state == state, JobRow.rig_id == rig)
            .values(state="interrupted", error=reason, message=reason, finished_at=now)
        )
        count += jobs.rowcount or 0
    session.execute(
        update(TrialRow).where(TrialRow.status == "running", TrialRow.rig_id == rig)
        .values(status="interrupted", error=STOPPED_RUNNING, finished_at=now)
    )
    return count
