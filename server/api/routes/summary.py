"""Table I / Table II aggregates per controller, the numbers the experiment reports print,
and every interactive trial per controller and model."""

from __future__ import annotations

from collections import defaultdict

from fastapi import APIRouter

from controllers.metrics_tables import TrialCountRow, table1_row, table2_row, trial_count_row
from server.api.deps import ConsoleDep
from server.api.params import ExperimentQuery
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
def table1(console: ConsoleDep, experiment: ExperimentQuery = "exp1",
           rig: RigQuery = None) -> list[Table1Row]:
    """Position errors per controller (AVG, STD, MAX, Acc 1.5 / 3.5 mm) of the succeeded
    trials of `experiment` (omit it with ?experiment= for every trial), of one rig with
    ?rig= (rigs are different catheters)."""
    return [table1_row(c, [r.position_error_mm for r in rows])
            for c, rows in _by_controller(console, experiment or None, rig).items()]


@router.get("/table2", response_model=list[Table2Row])
def table2(console: ConsoleDep, experiment: ExperimentQuery = "exp2",
           rig: RigQuery = None) -> list[Table2Row]:
    """Position and orientation AVG/STD and mean time to stable per controller (of one rig
    with ?rig=)."""
    return [table2_row(c, [r.position_error_mm for r in rows],
                       [r.orientation_error_deg for r in rows],
                       [r.time_to_stable_s for r in rows])
            for c, rows in _by_controller(console, experiment or None, rig).items()]


@router.get("/interactive", response_model=list[TrialCountRow])
def interactive(console: ConsoleDep, rig: RigQuery = None) -> list[TrialCountRow]:
    """Every ended trial outside the experiments, per controller and model (of one rig with
    ?rig=): the count, how they ended, the success rate and AVG / STD / MAX position error
    of the succeeded."""
    with console.db.session() as s:
        rows = trial_store.ended_interactive_trials(s, rig)
    names = {m.id: m.name for m in console.registry.list_models()}
    groups: dict[tuple[str, int | None], list[TrialRow]] = defaultdict(list)
    for row in rows:
        groups[(row.controller, row.model_id)].append(row)
    return [trial_count_row(controller, model_id, names.get(model_id),
                            [r.status for r in group], [r.position_error_mm for r in group])
            for (controller, model_id), group in sorted(
                groups.items(), key=lambda item: (item[0][0], item[0][1] or 0))]
