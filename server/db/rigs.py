"""The rigs a store has seen: every rig id with its count of jobs and trials."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from server.db.rows import rig_of
from server.db.tables import JobRow, TrialRow


def rig_counts(session: Session) -> list[tuple[str, int, int]]:
    """(rig_id, jobs, trials) for each rig with a job or a trial, and this console's rig
    even before it has any; sorted by rig id."""
    counts: dict[str, list[int]] = {rig_of(session): [0, 0]}
    for column, table in enumerate((JobRow, TrialRow)):
        query = select(table.rig_id, func.count()).group_by(table.rig_id)
        for rig, n in session.execute(query):
            counts.setdefault(rig, [0, 0])[column] = n
    return [(rig, jobs, trials) for rig, (jobs, trials) in sorted(counts.items())]
