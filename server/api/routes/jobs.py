"""Jobs: submit a trial (202 + id), list, show status and progress, cancel."""

from __future__ import annotations

from fastapi import APIRouter, Response, status

from server.api.deps import ConsoleDep, OperatorDep
from server.api.params import IdPath, LimitQuery, OffsetQuery
from server.api.responses import errors, json_answer
from server.api.schemas import JobCreate, JobPublic, JobState, Page
from server.api.schemas.rigs import RigQuery
from server.db import jobs as job_store

router = APIRouter(prefix="/jobs", tags=["jobs"])


def job_public(console: ConsoleDep, job_id: int) -> JobPublic:
    with console.db.session() as s:
        return JobPublic.model_validate(job_store.get_job(s, job_id))


@router.post("", status_code=status.HTTP_202_ACCEPTED, response_model=JobPublic,
             responses=errors(404, 409))
def submit_job(request: JobCreate, console: ConsoleDep, operator: OperatorDep) -> JobPublic:
    """Queue an open-loop trial; the target and model are checked before it is queued."""
    return job_public(console, console.submit_trial(request, operator))


@router.get("", response_model=Page[JobPublic])
def list_jobs(console: ConsoleDep, state: JobState | None = None,
              offset: OffsetQuery = 0, limit: LimitQuery = 50,
              rig: RigQuery = None) -> Response:
    with console.db.session() as s:
        rows, total = job_store.list_jobs(s, state, offset, limit, rig)
        items = [JobPublic.model_validate(r) for r in rows]
    return json_answer(Page[JobPublic](items=items, total=total, offset=offset, limit=limit))


@router.get("/{job_id}", response_model=JobPublic, responses=errors(404))
def get_job(job_id: IdPath, console: ConsoleDep) -> Response:
    return json_answer(job_public(console, job_id))


@router.post("/{job_id}/cancel", response_model=JobPublic, responses=errors(404, 409))
def cancel_job(job_id: IdPath, console: ConsoleDep, _operator: OperatorDep) -> JobPublic:
    """A queued job ends at once; a running one stops before its next rig command. Another
    rig's job is 409: only the console that drives that rig can stop it."""
    with console.db.session() as s:
        job_store.refuse_another_rigs_job(s, job_id)
    console.worker.cancel(job_id)
    return job_public(console, job_id)
