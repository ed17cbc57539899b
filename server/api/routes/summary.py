"""Table I / Table II aggregates per controller, the numbers the experiment reports print."""

from __future__ import annotations

from collections import defaultdict

from fastapi import APIRouter

from controllers.metrics_tables import table1_row, table2_row
from server.api.deps import ConsoleDep
from server.api.schemas import Table1Row, Table2Row
from server.api.schemas.rigs import RigQuery
from server.db import trials as trial_store
from server.db.tables import TrialRow

router = APIRouter(prefix="/summary", tags=["summary"])


def _by_controller(console: ConsoleDep, experiment: str | None,
                   rig: str | None) -> dict[str, list[TrialRow]]:
    where = trial_store.TrialFilter(status="succeeded", experiment=experiment, rig=rig)
    with console.db.session() as s:
        rows = trial_store.finished_trials(s, where)
    groups: dict[str, list[TrialRow]] = defaultdict(list)
    for row in rows:
        groups[row.controller].append(row)
    return dict(sorted(groups.items()))


@router.get("/table1", response_model=list[Table1Row])
def table1(console: ConsoleDep, experiment: str | None = "exp1",
           rig: RigQuery = None) -> list[Table1Row]:
    """Position errors per controller (AVG, STD, MAX, Acc 1.5 / 3.5 mm) of the succeeded
    trials of `experiment` (omit it with ?experiment= for every trial), of one rig with
    ?rig= (rigs are different catheters)."""
    return [table1_row(c, [r.position_error_mm for r in rows])
            for c, rows in _by_controller(console, experiment or None, rig).items()]


@router.get("/table2", response_model=list[Table2Row])
def table2(console: ConsoleDep, experiment: str | None = "exp2",
           rig: RigQuery = None) -> list[Table2Row]:
    """Position and orientation AVG/STD and mean time to stable per controller (of one rig
    with ?rig=)."""
    return [table2_row(c, [r.position_error_mm for r in rows],
                       [r.orientation_error_deg for r in rows],
                       [r.time_to_stable_s for r in rows])
            for c, rows in _by_controller(console, experiment or None, rig).items()]
