"""Repository functions for trials and their samples; each sample is its own commit.

A trial belongs to the rig whose console ran it (its samples with it); lists show every rig
unless filtered by ``rig``.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import ColumnElement, Select, func, select
from sqlalchemy.orm import Session, selectinload

from server.db.rows import assign_fields, insert_row, rig_of
from server.db.tables import TrialRow, TrialSampleRow
from server.errors import NotFoundError, QueryError

SORTABLE_FIELDS = (
    "id", "started_at", "experiment", "controller", "model_id", "status",
    "position_error_mm", "orientation_error_deg", "time_to_stable_s",
)


@dataclass(frozen=True)
class TrialFilter:
    """Which trials to list; every field that is None matches everything."""

    since: datetime | None = None
    until: datetime | None = None
    controller: str | None = None
    model_id: int | None = None
    status: str | None = None
    experiment: str | None = None
    rig: str | None = None

    def apply(self, query: Select) -> Select:
        if self.since is not None:
            query = query.where(TrialRow.started_at >= self.since)
        if self.until is not None:
            query = query.where(TrialRow.started_at < self.until)
        for name in ("controller", "model_id", "status", "experiment"):
            value = getattr(self, name)
            if value is not None:
                query = query.where(getattr(TrialRow, name) == value)
        if self.rig is not None:
            query = query.where(TrialRow.rig_id == self.rig)
        return query


@dataclass(frozen=True)
class TrialSort:
    """The order of a trial list: one field, NULLs last either way, ties broken by id."""

    field: str = "id"
    descending: bool = True

    @classmethod
    def parse(cls, text: str) -> TrialSort:
        """``"position_error_mm"`` ascending, ``"-started_at"`` descending."""
        name = text[1:] if text.startswith("-") else text
        if name not in SORTABLE_FIELDS:
            raise QueryError(f"cannot sort trials by {name!r}; sortable fields: "
                             + ", ".join(SORTABLE_FIELDS))
        return cls(name, text.startswith("-"))

    def order_by(self) -> list[ColumnElement]:
        column, tie = getattr(TrialRow, self.field), TrialRow.id
        keys = [column.is_(None)]  # False before True: NULLs last
        for key in (column, tie):
            keys.append(key.desc() if self.descending else key.asc())
        return keys


def create_trial(session: Session, **fields: Any) -> TrialRow:
    return insert_row(session, TrialRow(status="running", rig_id=rig_of(session), **fields))


def add_sample(session: Session, trial_id: int, seq: int, **fields: Any) -> TrialSampleRow:
    return insert_row(session, TrialSampleRow(trial_id=trial_id, seq=seq, **fields))


def finish_trial(session: Session, trial_id: int, **fields: Any) -> TrialRow:
    return assign_fields(session, get_trial(session, trial_id), fields)


def get_trial(session: Session, trial_id: int, with_samples: bool = False) -> TrialRow:
    query = select(TrialRow).where(TrialRow.id == trial_id)
    if with_samples:
        query = query.options(selectinload(TrialRow.samples))
    row = session.scalar(query)
    if row is None:
        raise NotFoundError(f"no trial with id {trial_id}")
    return row


def list_trials(
    session: Session, where: TrialFilter, offset: int = 0, limit: int = 50,
    sort: TrialSort = TrialSort(),
) -> tuple[list[TrialRow], int]:
    query = where.apply(select(TrialRow))
    total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    rows = session.scalars(query.order_by(*sort.order_by()).offset(offset).limit(limit))
    return list(rows), total


def finished_trials(session: Session, where: TrialFilter) -> list[TrialRow]:
    """Trials that reached a final pose (what the summary tables aggregate), oldest first."""
    query = where.apply(select(TrialRow)).where(TrialRow.position_error_mm.is_not(None))
    return list(session.scalars(query.order_by(TrialRow.id)))


def ended_interactive_trials(session: Session, rig: str | None = None) -> list[TrialRow]:
    """Trials outside any experiment that are no longer running (of one rig when `rig` is
    given), oldest first."""
    query = select(TrialRow).where(TrialRow.experiment.is_(None),
                                   TrialRow.status != "running")
    if rig is not None:
        query = query.where(TrialRow.rig_id == rig)
    return list(session.scalars(query.order_by(TrialRow.id)))


def latest_finished(session: Session) -> TrialRow | None:
    """The newest trial of this rig that is no longer running (what its 3D console shows)."""
    query = (select(TrialRow).where(TrialRow.status != "running",
                                    TrialRow.rig_id == rig_of(session))
             .order_by(TrialRow.id.desc()))
    return session.scalar(query.limit(1))
