"""Trials: list with filters and paging, one trial with its time series, CSV and MCAP
export."""

from __future__ import annotations

import csv
import io
from datetime import UTC, datetime
from functools import lru_cache
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, Query
from fastapi.responses import Response

from controllers.phantom import Phantom, load_phantom
from server.api.deps import ConsoleDep
from server.api.params import ExperimentQuery, IdPath, LimitQuery, OffsetQuery
from server.api.responses import errors, json_answer
from server.api.schemas import Page, PosePublic, TrialDetail, TrialPublic, TrialSamplePublic
from server.api.schemas.common import DB_INT_MAX, ControllerName, JobState
from server.api.schemas.rigs import RigQuery
from server.db import trials as trial_store
from server.db.tables import TrialRow, TrialSampleRow
from server.errors import QueryError

router = APIRouter(prefix="/trials", tags=["trials"])

SAMPLE_CSV_COLUMNS = (
    "trial_id", "seq", "time_s", "phase", "stage_mm", "p1_cmd_kpa", "p2_cmd_kpa",
    "p1_meas_kpa", "p2_meas_kpa", "predicted_x_mm", "predicted_y_mm", "predicted_theta_deg",
    "measured_x_mm", "measured_y_mm", "measured_theta_deg",
)
TRIAL_CSV_COLUMNS = (
    "id", "job_id", "rig_id", "experiment", "controller", "model_id", "model_hash", "status",
    "target_x_mm", "target_y_mm", "target_theta_deg", "imaging_budget", "stage_offset_mm",
    "steps", "final_x_mm", "final_y_mm", "final_theta_deg", "position_error_mm",
    "orientation_error_deg", "time_to_stable_s", "images_used", "clipped_steps", "fault_count",
    "seed", "plant_config_hash", "software_version", "operator", "error", "started_at",
    "finished_at",
)


WHEN = ("ISO 8601: a date, or a date and time; without a time zone it is UTC")


def _utc(value: datetime | None) -> datetime | None:
    """A time without a zone (``2026-12-16``, ``2026-12-16T22:30:00``) is taken as UTC."""
    if value is None:
        return None
    try:
        return value.replace(tzinfo=value.tzinfo or UTC).astimezone(UTC)
    except OverflowError:
        raise QueryError(f"{value.isoformat()} is outside the years 1 to 9999 in UTC") from None


def trial_filter(
    since: Annotated[datetime | None, Query(description=f"started at or after ({WHEN})")] = None,
    until: Annotated[datetime | None, Query(description=f"started before ({WHEN})")] = None,
    controller: ControllerName | None = None,
    model_id: Annotated[int | None, Query(ge=1, le=DB_INT_MAX)] = None,
    status: JobState | None = None,
    experiment: ExperimentQuery = None,
    rig: RigQuery = None,
) -> trial_store.TrialFilter:
    return trial_store.TrialFilter(_utc(since), _utc(until), controller, model_id, status,
                                   experiment, rig)


FilterDep = Annotated[trial_store.TrialFilter, Depends(trial_filter)]

SortKey = Literal[tuple(f"{sign}{name}" for name in trial_store.SORTABLE_FIELDS
                        for sign in ("", "-"))]  # type: ignore[valid-type]


def trial_sort(
    sort: Annotated[SortKey, Query(description="a field; a leading '-' sorts descending; "
                                               "NULLs come last")] = "-id",
) -> trial_store.TrialSort:
    return trial_store.TrialSort.parse(sort)


SortDep = Annotated[trial_store.TrialSort, Depends(trial_sort)]


def _pose(row: Any, prefix: str) -> PosePublic | None:
    x, y = getattr(row, f"{prefix}_x_mm"), getattr(row, f"{prefix}_y_mm")
    if x is None or y is None:
        return None
    return PosePublic(x_mm=x, y_mm=y, theta_deg=getattr(row, f"{prefix}_theta_deg"))


def _trial_fields(row: TrialRow) -> dict[str, Any]:
    fields = {name: getattr(row, name) for name in TrialPublic.model_fields
              if hasattr(row, name)}
    fields.update(target=_pose(row, "target"), initial_pose=_pose(row, "initial"),
                  final_pose=_pose(row, "final"))
    return fields


def trial_public(row: TrialRow) -> TrialPublic:
    return TrialPublic(**_trial_fields(row))


def sample_public(row: TrialSampleRow) -> TrialSamplePublic:
    return TrialSamplePublic(
        seq=row.seq, time_s=row.time_s, phase=row.phase, stage_mm=row.stage_mm,
        commanded_kpa=row.commanded_kpa, measured_kpa=row.measured_kpa,
        predicted_pose=_pose(row, "predicted"), measured_pose=_pose(row, "measured"))


def _csv(header: tuple[str, ...], rows: list[list[Any]], filename: str) -> Response:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows([["" if v is None else v for v in r] for r in rows])
    return Response(buf.getvalue(), media_type="text/csv",
                    headers={"Content-Disposition": f'attachment; filename="{filename}"'})


def _pair(values: list[Any] | None) -> list[Any]:
    values = list(values or [])
    return (values + [None, None])[:2]


@router.get("", response_model=Page[TrialPublic])
def list_trials(console: ConsoleDep, where: FilterDep, sort: SortDep,
                offset: OffsetQuery = 0, limit: LimitQuery = 50) -> Response:
    """Newest first unless `sort` says otherwise."""
    with console.db.session() as s:
        rows, total = trial_store.list_trials(s, where, offset, limit, sort)
        items = [trial_public(r) for r in rows]
    return json_answer(Page[TrialPublic](items=items, total=total, offset=offset, limit=limit))


@router.get("/export.csv", response_class=Response,
            responses={200: {"content": {"text/csv": {}}}})
def export_trials(console: ConsoleDep, where: FilterDep, sort: SortDep) -> Response:
    """Every trial matching the filters, one row each, in the order `sort` names."""
    with console.db.session() as s:
        rows, _ = trial_store.list_trials(s, where, 0, 1_000_000, sort)
        table = [[_csv_value(getattr(r, c)) for c in TRIAL_CSV_COLUMNS] for r in rows]
    return _csv(TRIAL_CSV_COLUMNS, table, "trials.csv")


def _csv_value(value: Any) -> Any:
    return value.isoformat() if isinstance(value, datetime) else value


@router.get("/{trial_id}", response_model=TrialDetail, responses=errors(404))
def get_trial(trial_id: IdPath, console: ConsoleDep) -> Response:
    """One trial with its commanded and measured pressures, predicted and measured poses."""
    with console.db.session() as s:
        row = trial_store.get_trial(s, trial_id, with_samples=True)
        return json_answer(TrialDetail(**_trial_fields(row), provenance=row.provenance,
                                       samples=[sample_public(x) for x in row.samples]))


@router.get("/{trial_id}/samples.csv", response_class=Response,
            responses={200: {"content": {"text/csv": {}}}, **errors(404)})
def export_samples(trial_id: IdPath, console: ConsoleDep) -> Response:
    """One trial's time series as CSV (units in the column names)."""
    with console.db.session() as s:
        row = trial_store.get_trial(s, trial_id, with_samples=True)
        table = [[trial_id, x.seq, x.time_s, x.phase, x.stage_mm, *_pair(x.commanded_kpa),
                  *_pair(x.measured_kpa), x.predicted_x_mm, x.predicted_y_mm,
                  x.predicted_theta_deg, x.measured_x_mm, x.measured_y_mm,
                  x.measured_theta_deg] for x in row.samples]
    return _csv(SAMPLE_CSV_COLUMNS, table, f"trial-{trial_id}.csv")


@lru_cache(maxsize=1)
def _phantom() -> Phantom:
    return load_phantom()


@router.get("/{trial_id}/export.mcap", response_class=Response,
            responses={200: {"content": {"application/octet-stream": {}}}, **errors(404)})
def export_mcap(trial_id: IdPath, console: ConsoleDep) -> Response:
    """One trial as MCAP for Foxglove: tip pose, pressures commanded and measured, stage,
    plan, target and the phantom as typed channels (docs/console.md)."""
    from server.trial_mcap import write_trial_mcap

    buf = io.BytesIO()
    with console.db.session() as s:
        write_trial_mcap(trial_store.get_trial(s, trial_id, with_samples=True), _phantom(), buf)
    return Response(buf.getvalue(), media_type="application/octet-stream",
                    headers={"Content-Disposition":
                             f'attachment; filename="trial-{trial_id}.mcap"'})
