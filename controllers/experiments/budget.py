"""The error budget of Exp 1: where each attempt's final error comes from, measured.

For one attempt at target T (from rest, as Exp 1 runs it), with p_f the last pressure the
attempt applied, the final error e = F_det - T (F_det: the tracked pose when the stable
detector fired) is split into measured parts (all vectors, position in mm):

* planning   = M_plan - T: the model's own settled prediction for the pressures it applied
  (the plan, then p_f held for ``hold_s``) against the target. Covers QP tolerance, the
  horizon, clipping and retargeting; with images, the deliberate aim off the model.
* steady_map = S_step - M_rest: p_f held from rest for ``hold_s`` on the rig, against the
  model's prediction of the same (from the rest pose, p_f held for the plan's length plus
  ``hold_s``).
* path       = F_hold - S_ramp: the attempt's own pressure path, held until ``hold_s``
  after the motion, against a monotone ramp from rest to p_f over the plan's length, held
  as long: the hysteresis branch the plan's path ends on.
* creep      = F_det* - F_hold: the true pose when the detector fired against the pose at
  the end of the hold (creep and settling after the detector).
* tracking   = F_det - F_det*: the tracked pose against the plant's true pose (simulator
  only: the true pose comes from the session's backbone; on the real rig this part is
  absent and the other parts use tracked poses).

Their sum telescopes to e up to a residual that is itself measured:
residual = e - sum = (M_rest - M_plan) + (S_ramp - S_step), the model's own path
dependence and the rig's step-against-ramp difference. Rig poses above are true poses
(starred where the text needs it) whenever the session has them.
"""

from __future__ import annotations

import csv
import json
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from controllers.control import (
    DEFAULT_APPROACH,
    DEFAULT_GUARD,
    Approach,
    Controller,
    ImageGuard,
    Target,
)
from controllers.experiments.common import Attempt, attempt, settle
from controllers.experiments.exp1 import Exp1Config, draw_targets
from controllers.metrics_tables import format_table1, table1_row
from hardware.errors import ConfigError
from hardware.pose import Pose

if TYPE_CHECKING:
    from hardware.session import RigSession

log = logging.getLogger(__name__)

PARTS = ("planning", "steady_map", "path", "creep", "tracking")
DEFAULT_HOLD_S = 60.0


def true_tip_pose(session: RigSession) -> Pose | None:
    """The plant's true tip pose from the session's backbone (simulator), else None.

    The backbone's last element is the rigid tip: its end is the tip position and its
    direction the heading, as the plant defines its tip pose.
    """
    nodes = session.backbone_mm()
    if nodes is None or len(nodes) < 2:
        return None
    tip, before = np.asarray(nodes[-1], dtype=float), np.asarray(nodes[-2], dtype=float)
    d = tip - before
    return Pose(float(tip[0]), float(tip[1]), math.degrees(math.atan2(d[1], d[0])))


def rig_pose(session: RigSession) -> Pose:
    """The true pose where the rig has one, else a tracked pose."""
    return true_tip_pose(session) or session.measure_pose()


@dataclass(frozen=True)
class BudgetEntry:
    """One attempt's error split into its parts (each (2,) mm; tracking None on a real rig)."""

    method: str
    target_id: int
    imaging_budget: int
    status: str
    total: np.ndarray
    parts: dict[str, np.ndarray | None]
    residual: np.ndarray
    final_pressure_kpa: np.ndarray
    attempt: Attempt
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def error_mm(self) -> float:
        return float(np.linalg.norm(self.total))

    def magnitude(self, part: str) -> float | None:
        v = self.parts[part]
        return None if v is None else float(np.linalg.norm(v))

    def along_error(self, part: str) -> float | None:
        """The part's component along the final error's direction (mm): these add up to
        the error less the residual's component."""
        v = self.parts[part]
        norm = self.error_mm
        if v is None or norm == 0.0:
            return None if v is None else 0.0
        return float(v @ self.total / norm)

    def record(self) -> dict[str, Any]:
        return {"method": self.method, "target_id": self.target_id,
                "imaging_budget": self.imaging_budget, "status": self.status,
                "total_mm": self.total.tolist(), "error_mm": self.error_mm,
                "parts_mm": {k: None if v is None else v.tolist() for k, v in self.parts.items()},
                "residual_mm": self.residual.tolist(),
                "final_pressure_kpa": self.final_pressure_kpa.tolist(), **self.extra}


def _applied_pressures(a: Attempt) -> np.ndarray:
    return np.array([s.p_cmd_kpa for s in a.result.samples
                     if s.phase in ("move", "restore", "approach")], dtype=float)


def _motion_end_s(a: Attempt) -> float:
    return max(s.time_s for s in a.result.samples if s.phase in ("move", "approach", "stage"))


def _hold_until(session: RigSession, until_s: float) -> None:
    remaining = until_s - session.now_s()
    if remaining > 0:
        session.wait_s(remaining)


def _held_from_rest(session: RigSession, pressures: np.ndarray, hold_s: float) -> Pose:
    """Rest, then the pressure sequence one per period, then its last held for hold_s."""
    settle(session, np.zeros(session.n_inputs))
    period = session.config.control_period_s
    for p in pressures:
        session.set_pressures_kpa(p)
        session.wait_s(period)
    session.wait_s(hold_s)
    return rig_pose(session)


def measure_budget(session: RigSession, controller: Controller, target: Target, steps: int,
                   *, target_id: int, imaging_budget: int = 0,
                   hold_s: float = DEFAULT_HOLD_S,
                   approach: Approach = DEFAULT_APPROACH,
                   guard: ImageGuard = DEFAULT_GUARD) -> BudgetEntry:
    """Run one Exp 1 attempt from rest and the runs that split its error (module docstring).

    The caller has claimed the session. Leaves the rig at rest.
    """
    if hold_s <= 0:
        raise ConfigError(f"the budget's hold must be positive, got {hold_s} s")
    n = controller.n_state
    period = session.config.control_period_s
    settle(session, np.zeros(session.n_inputs))
    a = attempt(session, controller, target, steps, experiment="exp1", target_id=target_id,
                index=1, imaging_budget=imaging_budget, approach=approach, guard=guard)
    tracked_final = a.result.final_pose
    true_final = true_tip_pose(session)
    _hold_until(session, _motion_end_s(a) + hold_s)
    held = rig_pose(session)
    applied = _applied_pressures(a)
    p_final = applied[-1]
    hold_steps = int(round(hold_s / period))
    x0 = a.result.samples[0].measured.as_array(n)
    u0 = np.asarray(a.result.samples[0].p_meas_kpa, dtype=float)
    tail = np.repeat(p_final[None], hold_steps, axis=0)
    model_plan = controller.simulate(x0, np.vstack([applied, tail]), u0)[-1][:2]
    model_rest = controller.simulate(
        x0, np.repeat(p_final[None], len(applied) + hold_steps, axis=0),
        np.zeros_like(p_final))[-1][:2]
    step = _held_from_rest(session, p_final[None], hold_s)
    ramp_path = p_final[None] * (np.arange(1, steps + 1) / steps)[:, None]
    ramp = _held_from_rest(session, ramp_path, hold_s)
    settle(session, np.zeros(session.n_inputs))

    T = target.position_mm
    F = tracked_final.as_array(2)
    F_true = F if true_final is None else true_final.as_array(2)
    parts: dict[str, np.ndarray | None] = {
        "planning": model_plan - T,
        "steady_map": step.as_array(2) - model_rest,
        "path": held.as_array(2) - ramp.as_array(2),
        "creep": F_true - held.as_array(2),
        "tracking": None if true_final is None else F - F_true,
    }
    total = F - T
    residual = total - sum(v for v in parts.values() if v is not None)
    extra = {"model_plan_mm": model_plan.tolist(), "model_rest_mm": model_rest.tolist(),
             "step_mm": step.as_array(2).tolist(), "ramp_mm": ramp.as_array(2).tolist(),
             "held_mm": held.as_array(2).tolist(), "final_true_mm": F_true.tolist(),
             "disturbances_mm": [np.round(d, 3).tolist() for d in a.result.disturbances],
             "guard_fired_at": a.result.guard_fired_at}
    return BudgetEntry(controller.method, target_id, imaging_budget, a.status, total, parts,
                       residual, p_final, a, extra)


@dataclass
class BudgetOutcome:
    targets: list[Target]
    entries: list[BudgetEntry] = field(default_factory=list)
    files: dict[str, Path] = field(default_factory=dict)


def run_error_budget(session: RigSession, controllers: Mapping[str, Controller],
                     out_dir: Path, config: Exp1Config | None = None,
                     hold_s: float = DEFAULT_HOLD_S,
                     progress: Callable[[BudgetEntry], None] | None = None) -> BudgetOutcome:
    """Exp 1's targets, every method, every imaging budget: one budget entry per attempt."""
    config = config or Exp1Config()
    out_dir.mkdir(parents=True, exist_ok=True)
    for method, c in controllers.items():
        if c.n_state != 2:
            raise ConfigError(f"the error budget uses 2-D position models; {method} has "
                              f"{c.n_state} states")
    settle(session, np.zeros(session.n_inputs))
    outcome = BudgetOutcome(draw_targets(session, config))
    records = out_dir / "budget.jsonl"
    records.write_text("", encoding="utf-8")
    for budget in config.imaging_budgets:
        for controller in controllers.values():
            for i, target in enumerate(outcome.targets, start=1):
                entry = measure_budget(session, controller, target, config.steps,
                                       target_id=i, imaging_budget=budget, hold_s=hold_s,
                                       approach=config.approach, guard=config.guard)
                with records.open("a", encoding="utf-8") as f:
                    f.write(json.dumps(entry.record()) + "\n")
                outcome.entries.append(entry)
                if progress is not None:
                    progress(entry)
    outcome.files = write_budget_report(outcome, out_dir, config, hold_s,
                                        session.provenance())
    return outcome


@dataclass(frozen=True)
class BudgetSummary:
    """Means over one method's attempts: error, each part's size and its share of the error."""

    method: str
    imaging_budget: int
    n: int
    error_mm: float
    magnitude_mm: dict[str, float | None]
    along_mm: dict[str, float | None]
    residual_mm: float
    residual_along_mm: float


def summarise(entries: Sequence[BudgetEntry]) -> list[BudgetSummary]:
    """One summary per (imaging budget, method), in the order the entries came."""
    groups: dict[tuple[int, str], list[BudgetEntry]] = {}
    for e in entries:
        groups.setdefault((e.imaging_budget, e.method), []).append(e)
    out = []
    for (budget, method), mine in groups.items():
        def mean(values: list[float | None]) -> float | None:
            kept = [v for v in values if v is not None]
            return float(np.mean(kept)) if kept else None

        residual_along = [float(e.residual @ e.total / e.error_mm) if e.error_mm else 0.0
                          for e in mine]
        out.append(BudgetSummary(
            method, budget, len(mine), float(np.mean([e.error_mm for e in mine])),
            {p: mean([e.magnitude(p) for e in mine]) for p in PARTS},
            {p: mean([e.along_error(p) for e in mine]) for p in PARTS},
            float(np.mean([np.linalg.norm(e.residual) for e in mine])),
            float(np.mean(residual_along))))
    return out


def format_budget_table(summaries: Sequence[BudgetSummary]) -> str:
    """Markdown: per method the mean error, each part's mean size and (in brackets) its mean
    component along the error; the bracketed parts plus the residual's add up to the error."""
    head = ("| k | method | error (mm) | " + " | ".join(PARTS)
            + " | residual | sum of parts along e |")
    lines = [head, "| " + " | ".join(["---"] * (len(PARTS) + 5)) + " |"]
    for s in summaries:
        cells = []
        for p in PARTS:
            mag, along = s.magnitude_mm[p], s.along_mm[p]
            cells.append("-" if mag is None else f"{mag:.2f} ({along:+.2f})")
        total_along = sum(v for v in s.along_mm.values() if v is not None)
        lines.append(f"| {s.imaging_budget} | {s.method} | {s.error_mm:.2f} | "
                     + " | ".join(cells)
                     + f" | {s.residual_mm:.2f} ({s.residual_along_mm:+.2f}) | "
                     f"{total_along:.2f} |")
    return "\n".join(lines)


BUDGET_CSV_COLUMNS = ("method", "imaging_budget", "target_id", "status", "error_mm",
                      *(f"{p}_{c}_mm" for p in PARTS for c in ("x", "y")),
                      "residual_x_mm", "residual_y_mm", "p1_final_kpa", "p2_final_kpa")


def write_budget_report(outcome: BudgetOutcome, out_dir: Path, config: Exp1Config,
                        hold_s: float, provenance: dict) -> dict[str, Path]:
    files = {"records": out_dir / "budget.jsonl", "csv": out_dir / "budget.csv"}
    with files["csv"].open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(BUDGET_CSV_COLUMNS)
        for e in outcome.entries:
            parts = [c for p in PARTS
                     for c in (e.parts[p].tolist() if e.parts[p] is not None else ["", ""])]
            writer.writerow([e.method, e.imaging_budget, e.target_id, e.status,
                             round(e.error_mm, 4), *parts, *e.residual.tolist(),
                             *e.final_pressure_kpa.tolist()])
    summaries = summarise(outcome.entries)
    lines = ["# Exp 1 error budget", "",
             f"{config.n_targets} targets (seed {config.seed}), {config.steps} control steps; "
             f"holds of {hold_s:.0f} s. Rig: {provenance.get('backend', 'unknown')}, bench "
             f"seed {provenance.get('seed', '-')}, plant config "
             f"{str(provenance.get('plant_config_hash', '-'))[:12]}.", "",
             "Each cell: the part's mean size over the attempts, and in brackets its mean "
             "component along the attempt's final error (mm). The bracketed parts and the "
             "residual's add up to the mean error (controllers/experiments/budget.py).", "",
             format_budget_table(summaries), ""]
    for budget in config.imaging_budgets:
        mine = [e for e in outcome.entries if e.imaging_budget == budget]
        methods = list(dict.fromkeys(e.method for e in mine))
        rows = [table1_row(m, [e.error_mm for e in mine if e.method == m]) for m in methods]
        lines += [f"## Table I of these attempts, k = {budget}", "", format_table1(rows), ""]
    files["budget_png"] = plot_budget(out_dir / "budget.png", summaries)
    lines += ["![budget](budget.png)", ""]
    files["report"] = out_dir / "budget.md"
    files["report"].write_text("\n".join(lines), encoding="utf-8")
    return files


def plot_budget(path: Path, summaries: Sequence[BudgetSummary]) -> Path:
    """Stacked bars of each part's mean component along the error, per method and k."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [f"{s.method}\nk={s.imaging_budget}" for s in summaries]
    fig, ax = plt.subplots(figsize=(1.4 + 1.0 * len(summaries), 3.8))
    x = np.arange(len(summaries))
    pos, neg = np.zeros(len(summaries)), np.zeros(len(summaries))
    for j, part in enumerate(PARTS):
        values = np.array([s.along_mm[part] or 0.0 for s in summaries])
        base = np.where(values >= 0, pos, neg)
        ax.bar(x, values, bottom=base, color=f"C{j}", label=part, width=0.6)
        pos += np.where(values >= 0, values, 0.0)
        neg += np.where(values < 0, values, 0.0)
    ax.plot(x, [s.error_mm for s in summaries], "k_", markersize=22, mew=2, label="error")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_ylabel("mean component along the error (mm)")
    ax.set_title("Exp 1 error budget")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
