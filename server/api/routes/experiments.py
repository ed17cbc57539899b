"""Experiments: Exp 1 or Exp 2 as one scripted job (each attempt is a stored trial).

Answers 503 with the reason when this build has no experiment runner.
"""

from __future__ import annotations

from fastapi import APIRouter, status

from server.api.deps import ConsoleDep, OperatorDep
from server.api.responses import errors
from server.api.routes.jobs import job_public
from server.api.schemas import ExperimentCreate, JobPublic

router = APIRouter(prefix="/experiments", tags=["experiments"])


@router.post("", status_code=status.HTTP_202_ACCEPTED, response_model=JobPublic,
             responses=errors(404, 409))
def run_experiment(request: ExperimentCreate, console: ConsoleDep,
                   operator: OperatorDep) -> JobPublic:
    return job_public(console, console.submit_experiment(request, operator))
