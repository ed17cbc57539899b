"""The row operations every repository module shares: insert, fetch by id, assign fields,
and the rig a session works for.

Each flushes, so a new row has its id and server defaults before the caller's commit.
"""

from __future__ import annotations

from typing import Any, TypeVar

from sqlalchemy.orm import Session

from server.db.tables import Base
from server.errors import NotFoundError

RowT = TypeVar("RowT", bound=Base)
RIG_KEY = "rig_id"


def rig_of(session: Session) -> str:
    """The rig of the console that opened `session` (``Database(rig_id=...)``): the
    repository functions stamp it on the rows they create and scope the per-rig choices by
    it (active models, start-up recovery, the first-start lookups)."""
    return session.info[RIG_KEY]


def insert_row(session: Session, row: RowT) -> RowT:
    """Add `row` and flush it; `row` back, with its id set."""
    session.add(row)
    session.flush()
    return row


def row_by_id(session: Session, table: type[RowT], row_id: int, what: str) -> RowT:
    """The row of `table` with `row_id`, or NotFoundError naming `what` ("job", "model")."""
    row = session.get(table, row_id)
    if row is None:
        raise NotFoundError(f"no {what} with id {row_id}")
    return row


def assign_fields(session: Session, row: RowT, fields: dict[str, Any]) -> RowT:
    """Set each of `fields` on `row` and flush; `row` back."""
    for name, value in fields.items():
        setattr(row, name, value)
    session.flush()
    return row
