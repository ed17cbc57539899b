"""Table I and Table II aggregates: one implementation for the reports and the dashboard.

Table I (Exp 1, position control) summarises the Euclidean tip position errors of one
controller: AVG, STD, MAX and the share of errors within 1.5 mm and 3.5 mm. Table II
(Exp 2, pose control) gives the position and orientation AVG and STD and the mean time to
the stable state. STD is the population standard deviation (ddof=0) of the attempts, so a
single attempt has STD 0. The experiment reports and the console's summary endpoints both
call these functions, so they print the same numbers.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from hardware.errors import ConsoleError

ACC_THRESHOLDS_MM = (1.5, 3.5)


class MetricsInputError(ConsoleError, ValueError):
    """The errors handed to a table are empty, NaN or negative."""


class Table1Row(BaseModel):
    """Exp 1 statistics of the Euclidean position errors of one controller (Table I).

    Also the response schema of the console's summary endpoint, so both print one row.
    """

    model_config = ConfigDict(frozen=True)

    controller: str
    n_trials: int
    avg_mm: float
    std_mm: float
    max_mm: float
    acc_1_5_pct: float = Field(..., description="share of errors <= 1.5 mm, percent")
    acc_3_5_pct: float = Field(..., description="share of errors <= 3.5 mm, percent")


class Table2Row(BaseModel):
    """Exp 2 position / orientation errors and mean time of one controller (Table II).

    Orientation and time are None when not measured.
    """

    model_config = ConfigDict(frozen=True)

    controller: str
    n_trials: int
    position_avg_mm: float
    position_std_mm: float
    orientation_avg_deg: float | None
    orientation_std_deg: float | None
    mean_time_s: float | None


class TrialCountRow(BaseModel):
    """Every ended trial of one controller and model (interactive trials, the console's
    summary): how many, how they ended, and the position errors of those that succeeded.

    The success rate is succeeded / (succeeded + failed): a trial the operator cancelled
    says nothing about the controller, so it is counted but not rated.
    """

    model_config = ConfigDict(frozen=True)

    controller: str
    model_id: int | None
    model_name: str | None
    n_trials: int
    n_succeeded: int
    n_failed: int
    n_cancelled: int
    success_rate_pct: float | None
    avg_mm: float | None
    std_mm: float | None
    max_mm: float | None


def _errors(values: Iterable[float], name: str) -> np.ndarray:
    arr = np.asarray(list(values), dtype=float)
    if arr.size == 0:
        raise MetricsInputError(f"no {name} to aggregate")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise MetricsInputError(f"{name} must be finite and non-negative: {arr.tolist()}")
    return arr


def _optional(values: Sequence[float | None], name: str) -> np.ndarray | None:
    present = [v for v in values if v is not None]
    return _errors(present, name) if present else None


def table1_row(controller: str, position_errors_mm: Iterable[float]) -> Table1Row:
    """Table I statistics of one controller's final position errors."""
    e = _errors(position_errors_mm, "position errors")
    acc = [100.0 * float(np.mean(e <= t)) for t in ACC_THRESHOLDS_MM]
    return Table1Row(controller=controller, n_trials=int(e.size), avg_mm=float(e.mean()),
                     std_mm=float(e.std()), max_mm=float(e.max()), acc_1_5_pct=acc[0],
                     acc_3_5_pct=acc[1])


def table2_row(
    controller: str,
    position_errors_mm: Iterable[float],
    orientation_errors_deg: Sequence[float | None] = (),
    times_to_stable_s: Sequence[float | None] = (),
) -> Table2Row:
    """Table II statistics; attempts without an orientation or a stable time are left out
    of those columns only."""
    e = _errors(position_errors_mm, "position errors")
    o = _optional(orientation_errors_deg, "orientation errors")
    t = _optional(times_to_stable_s, "times to stable")
    return Table2Row(
        controller=controller, n_trials=int(e.size), position_avg_mm=float(e.mean()),
        position_std_mm=float(e.std()),
        orientation_avg_deg=None if o is None else float(o.mean()),
        orientation_std_deg=None if o is None else float(o.std()),
        mean_time_s=None if t is None else float(t.mean()),
    )


def trial_count_row(controller: str, model_id: int | None, model_name: str | None,
                    statuses: Sequence[str],
                    position_errors_mm: Sequence[float | None]) -> TrialCountRow:
    """One row of the interactive-trials table; errors count where the trial succeeded."""
    if len(statuses) != len(position_errors_mm):
        raise MetricsInputError("one position error (or None) per trial status is needed")
    counts = {s: sum(1 for x in statuses if x == s) for s in ("succeeded", "failed",
                                                             "cancelled")}
    rated = counts["succeeded"] + counts["failed"]
    e = _optional([err for s, err in zip(statuses, position_errors_mm, strict=True)
                   if s == "succeeded"], "position errors")
    return TrialCountRow(
        controller=controller, model_id=model_id, model_name=model_name,
        n_trials=len(statuses), n_succeeded=counts["succeeded"], n_failed=counts["failed"],
        n_cancelled=counts["cancelled"],
        success_rate_pct=None if rated == 0 else 100.0 * counts["succeeded"] / rated,
        avg_mm=None if e is None else float(e.mean()),
        std_mm=None if e is None else float(e.std()),
        max_mm=None if e is None else float(e.max()))


def format_table1(rows: Sequence[Table1Row]) -> str:
    """A markdown Table I, one line per controller."""
    lines = ["| method | n | AVG (mm) | STD (mm) | MAX (mm) | Acc(1.5 mm) | Acc(3.5 mm) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r.controller} | {r.n_trials} | {r.avg_mm:.2f} | {r.std_mm:.2f} | "
                     f"{r.max_mm:.2f} | {r.acc_1_5_pct:.0f} % | {r.acc_3_5_pct:.0f} % |")
    return "\n".join(lines)


def format_table2(rows: Sequence[Table2Row]) -> str:
    """A markdown Table II, one line per controller ('-' where nothing was measured)."""

    def f(value: float | None) -> str:
        return "-" if value is None else f"{value:.2f}"

    lines = ["| method | n | pos AVG (mm) | pos STD (mm) | ori AVG (deg) | ori STD (deg) "
             "| mean time (s) |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r.controller} | {r.n_trials} | {f(r.position_avg_mm)} | "
                     f"{f(r.position_std_mm)} | {f(r.orientation_avg_deg)} | "
                     f"{f(r.orientation_std_deg)} | {f(r.mean_time_s)} |")
    return "\n".join(lines)
