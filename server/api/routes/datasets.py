"""Datasets: list, collect one as a job, import a CSV recorded elsewhere.

The import takes the CSV itself as the request body (``Content-Type: text/csv``, UTF-8, a
byte-order mark allowed) and the column roles as query parameters, so no multipart parser
is needed. It is ``async`` and
does no work on the event loop: the body streams into a child process
(server.dataset_import) that parses it and writes the dataset folder; the store's short
reads and writes run in the thread pool.
"""

from __future__ import annotations

import shutil
from typing import Annotated

from fastapi import APIRouter, Query, Request, status
from starlette.concurrency import run_in_threadpool

from server.api.deps import ConsoleDep, OperatorDep
from server.api.params import IdPath
from server.api.responses import errors
from server.api.routes.jobs import job_public
from server.api.schemas import DatasetCollect, DatasetPublic, JobPublic
from server.api.schemas.common import NAME_PATTERN
from server.dataset_import import (
    MAX_CSV_BYTES,
    check_new_name,
    import_csv_stream,
    parse_columns,
    staged_folder,
)

router = APIRouter(prefix="/datasets", tags=["datasets"])

PRINTABLE = r"^[^\x00-\x1f\x7f]*$"  # no control characters (a NUL cannot be an argument)
CSV_BODY = {"requestBody": {
    "required": True, "description": "the CSV: a header row, then numbers; a 'trial' column",
    "content": {"text/csv": {"schema": {"type": "string"}}}}}


@router.get("", response_model=list[DatasetPublic])
def list_datasets(console: ConsoleDep) -> list[DatasetPublic]:
    return [DatasetPublic.model_validate(r) for r in console.registry.list_datasets()]


@router.get("/{dataset_id}", response_model=DatasetPublic, responses=errors(404))
def get_dataset(dataset_id: IdPath, console: ConsoleDep) -> DatasetPublic:
    return DatasetPublic.model_validate(console.registry.get_dataset(dataset_id))


@router.post("/collect", status_code=status.HTTP_202_ACCEPTED, response_model=JobPublic,
             responses=errors(409))
def collect_dataset(request: DatasetCollect, console: ConsoleDep,
                    operator: OperatorDep) -> JobPublic:
    """Collect with the paper's random-walk protocol as a job (it drives the rig)."""
    return job_public(console, console.submit_collect(request, operator))


@router.post("/import", status_code=status.HTTP_201_CREATED, response_model=DatasetPublic,
             responses=errors(409), openapi_extra=CSV_BODY)
async def import_dataset(
    request: Request,
    console: ConsoleDep,
    operator: OperatorDep,
    name: Annotated[str, Query(
        min_length=1, max_length=120, pattern=NAME_PATTERN,
        description="1 to 120 letters, digits, '_', '.' or '-', not starting with '.'")],
    input_columns: Annotated[str, Query(max_length=2000, pattern=PRINTABLE,
                                        description="comma-separated")] = "p1_cmd_kpa,p2_cmd_kpa",
    state_columns: Annotated[str, Query(max_length=2000, pattern=PRINTABLE,
                                        description="comma-separated")] = "x_mm,y_mm,theta_deg",
    filename: Annotated[str | None, Query(
        min_length=1, max_length=255, pattern=PRINTABLE,
        description="the uploaded file's name, recorded as imported_from and named in "
                    "errors; default <name>.csv")] = None,
) -> DatasetPublic:
    """Import a CSV body (header row + numbers, with a 'trial' column; UTF-8, at most
    64 MB); `catheter import` is the command-line twin (the same checks and parse,
    server/dataset_import.py)."""
    registry = console.registry
    await run_in_threadpool(check_new_name, registry, name)
    staged = staged_folder(registry)
    try:
        await import_csv_stream(
            request.stream(), staged, name=name, input_columns=parse_columns(input_columns),
            state_columns=parse_columns(state_columns), source=f"api import by {operator}",
            origin=filename or f"{name}.csv", max_bytes=MAX_CSV_BYTES)
        row = await run_in_threadpool(registry.add_imported_dataset, staged, name, operator)
    finally:
        await run_in_threadpool(shutil.rmtree, staged, True)  # gone once moved into place
    return DatasetPublic.model_validate(row)
