"""Exp 1 (paper IV-D): interactive position control, Table I.

Targets: seeded random pressures are applied to the rig itself and the settled tip positions
become the targets, so every target lies in the real workspace (a model may still think
otherwise; see :func:`controllers.experiments.common.attempt`). For each method, each target
is attempted from the rest state (vented, stable), and the catheter returns to rest between
targets. With several imaging budgets, every budget repeats the whole set (Table I per k).
Outputs: ``report.md``, ``attempts.csv``, ``trials.jsonl`` and PNG plots in ``out_dir``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from controllers.control import (
    DEFAULT_APPROACH,
    DEFAULT_GUARD,
    Approach,
    Controller,
    ImageGuard,
    Target,
)
from controllers.experiments.common import (
    Attempt,
    AttemptStart,
    RecordWriter,
    SampleCallback,
    attempt,
    plot_errors,
    plot_positions,
    replay_open_loop,
    sample_callback,
    settle,
    write_csv,
)
from controllers.metrics_tables import format_table1, table1_row
from hardware.errors import ConfigError

if TYPE_CHECKING:
    from hardware.session import RigSession

log = logging.getLogger(__name__)

PAPER_TABLE1 = {"nnkm": (0.7, 0.4, 1.2, 100.0, 100.0), "lnkm": (2.0, 0.9, 3.1, 50.0, 83.33),
                "mbkm": (4.1, 1.3, 6.6, 0.0, 16.67), "ssm": (8.0, 2.8, 11.9, 0.0, 0.0)}
"""Table I of the paper: AVG, STD, MAX (mm), Acc(1.5), Acc(3.5) (%)."""


@dataclass(frozen=True)
class Exp1Config:
    n_targets: int = 6
    seed: int = 0
    steps: int = 40
    imaging_budgets: tuple[int, ...] = (0,)
    target_pressure_kpa: tuple[float, float] = (5.0, 55.0)
    approach: Approach = DEFAULT_APPROACH
    guard: ImageGuard = DEFAULT_GUARD
    replay_twins: bool = False  # replay each imaged attempt's first plan open loop too

    def __post_init__(self) -> None:
        if self.n_targets < 1 or self.steps < 1 or not self.imaging_budgets:
            raise ConfigError("Exp 1 needs at least one target, one step and one budget")


@dataclass
class Exp1Outcome:
    targets: list[Target]
    rest_pose: tuple[float, float, float]
    attempts: list[Attempt] = field(default_factory=list)
    files: dict[str, Path] = field(default_factory=dict)


def draw_targets(session: RigSession, config: Exp1Config) -> list[Target]:
    """Seeded random pressures, settled on the rig: their tip positions are the targets."""
    rng = np.random.default_rng(np.random.SeedSequence(config.seed))
    low, high = config.target_pressure_kpa
    targets = []
    for p in rng.uniform(low, high, size=(config.n_targets, session.n_inputs)):
        pose = settle(session, p)
        targets.append(Target(round(pose.x_mm, 2), round(pose.y_mm, 2)))
        settle(session, np.zeros(session.n_inputs))
    return targets


def run_exp1(session: RigSession, controllers: Mapping[str, Controller], out_dir: Path,
             config: Exp1Config | None = None,
             progress: Callable[[Attempt], None] | None = None,
             on_sample: SampleCallback | None = None) -> Exp1Outcome:
    """Run Exp 1 through `session` (claimed by the caller) and write its report.

    `progress` gets each finished Attempt; `on_sample` each sample as it is taken.
    """
    config = config or Exp1Config()
    out_dir.mkdir(parents=True, exist_ok=True)
    for method, c in controllers.items():
        if c.n_state != 2:
            raise ConfigError(f"Exp 1 uses 2-D position models; {method} has {c.n_state} states")
    rest = settle(session, np.zeros(session.n_inputs))
    targets = draw_targets(session, config)
    outcome = Exp1Outcome(targets, (rest.x_mm, rest.y_mm, rest.theta_deg))
    writer = RecordWriter(out_dir / "trials.jsonl")
    for budget in config.imaging_budgets:
        for controller in controllers.values():
            for i, target in enumerate(targets, start=1):
                settle(session, np.zeros(session.n_inputs))
                begun = AttemptStart("exp1", controller.method, i, 1, target, budget,
                                     config.steps)
                item = attempt(session, controller, target, config.steps, experiment="exp1",
                               target_id=i, index=1, imaging_budget=budget,
                               on_sample=sample_callback(on_sample, begun),
                               approach=config.approach, guard=config.guard)
                if config.replay_twins and budget > 0:
                    twin = replay_open_loop(session, controller, item, config.approach)
                    item.extra["twin_error_mm"] = twin.error_mm
                writer.write(item)
                outcome.attempts.append(item)
                if progress is not None:
                    progress(item)
    settle(session, np.zeros(session.n_inputs))
    outcome.files = write_exp1_report(outcome, out_dir, config, session.provenance())
    return outcome


def write_exp1_report(outcome: Exp1Outcome, out_dir: Path, config: Exp1Config,
                      provenance: dict) -> dict[str, Path]:
    files = {"records": out_dir / "trials.jsonl",
             "csv": write_csv(out_dir / "attempts.csv", outcome.attempts)}
    lines = ["# Exp 1: interactive position control (Table I)", "",
             f"{config.n_targets} targets (seed {config.seed}), {config.steps} control steps "
             "per plan, open loop from one image; the tip is measured once stable.",
             f"Rig: {provenance.get('backend', 'unknown')}; rest pose "
             f"({outcome.rest_pose[0]:.2f}, {outcome.rest_pose[1]:.2f}) mm.", ""]
    for budget in config.imaging_budgets:
        mine = [a for a in outcome.attempts if a.imaging_budget == budget]
        rows = [table1_row(m, [a.result.error_mm for a in mine if a.method == m])
                for m in _methods(mine)]
        lines += [f"## Table I, imaging budget k = {budget}", "", format_table1(rows), ""]
    twins = [a for a in outcome.attempts if "twin_error_mm" in a.extra]
    if twins:
        lines += ["## Imaged attempts against their open-loop twins", "",
                  "The twin replays the attempt's first plan open loop from rest (no images).",
                  "", format_twin_table(twins), ""]
    lines += ["## Paper (Table I, real rig)", "",
              "| method | AVG (mm) | STD (mm) | MAX (mm) | Acc(1.5 mm) | Acc(3.5 mm) |",
              "| --- | --- | --- | --- | --- | --- |"]
    lines += [f"| {m} | {v[0]} | {v[1]} | {v[2]} | {v[3]:.0f} % | {v[4]:.0f} % |"
              for m, v in PAPER_TABLE1.items()]
    lines += ["", "## Attempts", "",
              "| k | method | target | status | target (mm) | final (mm) | error (mm) |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    for a in outcome.attempts:
        p = a.result.final_pose
        lines.append(f"| {a.imaging_budget} | {a.method} | {a.target_id} | {a.status} | "
                     f"({a.target.x_mm:.2f}, {a.target.y_mm:.2f}) | ({p.x_mm:.2f}, "
                     f"{p.y_mm:.2f}) | {a.result.error_mm:.2f} |")
    files["errors_png"] = plot_errors(out_dir / "errors.png", outcome.attempts, "error_mm",
                                      "position error (mm)", "Exp 1: error per target")
    files["positions_png"] = plot_positions(out_dir / "positions.png", outcome.attempts,
                                            "Exp 1: targets and final tips")
    lines += ["", "![errors](errors.png)", "", "![positions](positions.png)", ""]
    files["report"] = out_dir / "report.md"
    files["report"].write_text("\n".join(lines), encoding="utf-8")
    return files


def format_twin_table(attempts: Sequence[Attempt]) -> str:
    """Per k and method: mean error, the twins' mean, the worst excess over the twin, and how
    often the guard restored the open-loop plan."""
    lines = ["| k | method | n | AVG (mm) | twin AVG (mm) | worst excess over twin (mm) | "
             "restored |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for budget in dict.fromkeys(a.imaging_budget for a in attempts):
        for m in _methods([a for a in attempts if a.imaging_budget == budget]):
            mine = [a for a in attempts if a.imaging_budget == budget and a.method == m]
            err = np.array([a.result.error_mm for a in mine])
            twin = np.array([a.extra["twin_error_mm"] for a in mine])
            fired = sum(a.result.restored for a in mine)
            lines.append(f"| {budget} | {m} | {len(mine)} | {err.mean():.2f} | {twin.mean():.2f} "
                         f"| {float((err - twin).max()):+.2f} | {fired} |")
    return "\n".join(lines)


def _methods(attempts: Sequence[Attempt]) -> list[str]:
    return list(dict.fromkeys(a.method for a in attempts))
