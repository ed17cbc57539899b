"""Datasets: list, collect one as a job, import a CSV recorded elsewhere.

The import takes the CSV itself as the request body (``Content-Type: text/csv``) and the
column roles as query parameters, so no multipart parser is needed. It is ``async`` and
does no work on the event loop: the body streams into a child process
(server.dataset_import) that parses it and writes the dataset folder; the store's short
reads and writes run in the thread pool.
"""

from __future__ import annotations

import shutil
import uuid
from typing import Annotated

from fastapi import APIRouter, Query, Request, status
from starlette.concurrency import run_in_threadpool

from server.api.deps import ConsoleDep, OperatorDep
from server.api.routes.jobs import job_public
from server.api.schemas import DatasetCollect, DatasetPublic, JobPublic
from server.dataset_import import import_csv_stream
from server.errors import ConflictError

router = APIRouter(prefix="/datasets", tags=["datasets"])

MAX_CSV_BYTES = 64 * 1024 * 1024
NAME_PATTERN = r"^[\w.-]+$"


def _columns(text: str) -> list[str]:
    return [c.strip() for c in text.split(",") if c.strip()]


@router.get("", response_model=list[DatasetPublic])
def list_datasets(console: ConsoleDep) -> list[DatasetPublic]:
    return [DatasetPublic.model_validate(r) for r in console.registry.list_datasets()]


@router.get("/{dataset_id}", response_model=DatasetPublic)
def get_dataset(dataset_id: int, console: ConsoleDep) -> DatasetPublic:
    return DatasetPublic.model_validate(console.registry.get_dataset(dataset_id))


@router.post("/collect", status_code=status.HTTP_202_ACCEPTED, response_model=JobPublic)
def collect_dataset(request: DatasetCollect, console: ConsoleDep,
                    operator: OperatorDep) -> JobPublic:
    """Collect with the paper's random-walk protocol as a job (it drives the rig)."""
    return job_public(console, console.submit_collect(request, operator))


@router.post("/import", status_code=status.HTTP_201_CREATED, response_model=DatasetPublic)
async def import_dataset(
    request: Request,
    console: ConsoleDep,
    operator: OperatorDep,
    name: Annotated[str, Query(min_length=1, max_length=120, pattern=NAME_PATTERN)],
    input_columns: Annotated[str, Query(description="comma-separated")] = "p1_cmd_kpa,p2_cmd_kpa",
    state_columns: Annotated[str, Query(description="comma-separated")] = "x_mm,y_mm,theta_deg",
) -> DatasetPublic:
    """Import a CSV body (header row + numbers, with a 'trial' column)."""
    registry = console.registry
    if await run_in_threadpool(registry.dataset_name_taken, name):
        raise ConflictError(f"a dataset named {name!r} exists already")
    staged = registry.datasets_dir / f".import-{uuid.uuid4().hex}"
    try:
        await import_csv_stream(
            request.stream(), staged, name=name, input_columns=_columns(input_columns),
            state_columns=_columns(state_columns), source=f"api import by {operator}",
            max_bytes=MAX_CSV_BYTES)
        row = await run_in_threadpool(registry.add_imported_dataset, staged, name, operator)
    finally:
        await run_in_threadpool(shutil.rmtree, staged, True)  # gone once moved into place
    return DatasetPublic.model_validate(row)
