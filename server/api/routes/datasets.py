"""Datasets: list, collect one as a job, import a CSV recorded elsewhere.

The import takes the CSV itself as the request body (``Content-Type: text/csv``) and the
column roles as query parameters, so no multipart parser is needed.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Query, Request, status

from hardware.errors import DatasetError
from server import dataset_import
from server.api.deps import ConsoleDep, OperatorDep
from server.api.routes.jobs import job_public
from server.api.schemas import DatasetCollect, DatasetPublic, JobPublic
from server.dataset_import import NAME_PATTERN, check_size, parse_columns

router = APIRouter(prefix="/datasets", tags=["datasets"])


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
    """Import a CSV body (header row + numbers, with a 'trial' column); `catheter import` is
    the command-line twin (the same validation, server/dataset_import.py)."""
    body = await request.body()
    if not body:
        raise DatasetError("the request body is empty: send the CSV as text/csv")
    check_size(len(body))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{name}.csv"
        path.write_bytes(body)
        row = dataset_import.import_dataset(
            console.registry, path, name, parse_columns(input_columns),
            parse_columns(state_columns), operator, source=f"api import by {operator}")
    return DatasetPublic.model_validate(row)
