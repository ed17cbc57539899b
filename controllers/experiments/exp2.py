"""Exp 2 (paper IV-E): pose control in the atrium phantom, Table II and Fig. 6(f, g).

The phantom's targets (controllers/data/atrium_phantom.json) lie beyond the bending
workspace along x. As in the paper, each is reached in two moves: the catheter is first
planned to the intermediate pose with the target's y and heading that the model can reach,
at some x_w (``Workspace.locate`` in the (y, theta) plane), and the linear stage then moves
by x_d - x_w. When the model cannot reach the target's (y, theta) at all, the nearest
(y, theta) it can is used and the attempt is marked "retargeted". Each target is attempted
``attempts`` times: the first from the vented rest state, the others from seeded random
pressures held until the tip is stable. Errors are scored against the phantom's target.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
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
    run_open_loop_trial,
)
from controllers.control.stage_offset import intermediate_pose
from controllers.experiments.common import (
    Attempt,
    AttemptStart,
    RecordWriter,
    SampleCallback,
    plot_errors,
    plot_positions,
    sample_callback,
    scored_against,
    settle,
    write_csv,
)
from controllers.metrics_tables import format_table2, table2_row
from controllers.phantom import Phantom, load_phantom
from hardware.errors import ConfigError, SafetyLimitError

if TYPE_CHECKING:
    from hardware.session import RigSession

log = logging.getLogger(__name__)

PAPER_TABLE2 = {"nnkm": (2.1, 0.4, 4.9, 0.6, 54.2), "lnkm": (4.0, 0.7, 8.0, 1.4, 58.9),
                "mbkm": (4.9, 1.2, 15.1, 2.9, 71.3), "ssm": (6.8, 2.1, 17.9, 3.6, 76.3),
                "pcc": (5.0, 0.7, 11.8, 1.0, 57.1)}
"""Table II of the paper: position AVG, STD (mm), orientation AVG, STD (deg), time (s)."""


@dataclass(frozen=True)
class Exp2Config:
    attempts: int = 8
    seed: int = 0
    steps: int = 40
    imaging_budget: int = 0
    start_pressure_kpa: tuple[float, float] = (0.0, 30.0)
    target_ids: tuple[int, ...] | None = None
    approach: Approach = DEFAULT_APPROACH
    guard: ImageGuard = DEFAULT_GUARD

    def __post_init__(self) -> None:
        if self.attempts < 1 or self.steps < 1:
            raise ConfigError("Exp 2 needs at least one attempt and one step")


@dataclass
class Exp2Outcome:
    attempts: list[Attempt] = field(default_factory=list)
    files: dict[str, Path] = field(default_factory=dict)


def run_exp2(session: RigSession, controllers: Mapping[str, Controller], out_dir: Path,
             config: Exp2Config | None = None, phantom: Phantom | None = None,
             progress: Callable[[Attempt], None] | None = None,
             on_sample: SampleCallback | None = None) -> Exp2Outcome:
    """Run Exp 2 through `session` (claimed by the caller) and write its report.

    `progress` gets each finished Attempt; `on_sample` each sample as it is taken.

    The stage is homed first: the attempts move it, and the models' frame is the one the
    training data were recorded in, with the stage at home.
    """
    config = config or Exp2Config()
    phantom = phantom or load_phantom()
    for method, c in controllers.items():
        if c.n_state != 3:
            raise ConfigError(f"Exp 2 needs pose models (x, y, theta); {method} has "
                              f"{c.n_state} states")
    out_dir.mkdir(parents=True, exist_ok=True)
    chosen = [t for t in phantom.targets
              if config.target_ids is None or t.id in config.target_ids]
    rng = np.random.default_rng(np.random.SeedSequence(config.seed))
    low, high = config.start_pressure_kpa
    starts = [np.zeros(session.n_inputs)] + list(
        rng.uniform(low, high, size=(config.attempts - 1, session.n_inputs)))
    session.home_stage()
    while session.stage_moving():
        session.wait_s(session.config.control_period_s)
    home_mm = session.stage_mm()
    outcome = Exp2Outcome()
    writer = RecordWriter(out_dir / "trials.jsonl")
    for method, controller in controllers.items():
        for spec in chosen:
            target = Target(spec.x_mm, spec.y_mm, spec.theta_deg)
            for j, start in enumerate(starts, start=1):
                settle(session, start)
                x0 = session.measure_pose().as_array(3)
                aim, moved = intermediate_pose(controller.workspace(x0), target)
                offset_mm = target.x_mm - aim.x_mm
                if not (session.limits.stage_min_mm <= home_mm + offset_mm
                        <= session.limits.stage_max_mm):
                    raise SafetyLimitError(
                        f"{method}, target {spec.id}: the stage would need {offset_mm:.1f} mm, "
                        f"beyond its limits")
                begun = AttemptStart("exp2", method, spec.id, j, target,
                                     config.imaging_budget, config.steps, offset_mm)
                result = run_open_loop_trial(session, controller, aim, config.steps,
                                             config.imaging_budget, offset_mm,
                                             on_sample=sample_callback(on_sample, begun),
                                             approach=config.approach, guard=config.guard)
                item = Attempt("exp2", method, spec.id, j, target, config.imaging_budget,
                               "retargeted" if moved else "ok", scored_against(result, target),
                               aim, {"stage_offset_mm": offset_mm,
                                     "start_pressure_kpa": [float(p) for p in start]})
                writer.write(item)
                outcome.attempts.append(item)
                if progress is not None:
                    progress(item)
                session.move_stage_mm(home_mm)
                while session.stage_moving():
                    session.wait_s(session.config.control_period_s)
    settle(session, np.zeros(session.n_inputs))
    outcome.files = write_exp2_report(outcome, out_dir, config, session.provenance())
    return outcome


def write_exp2_report(outcome: Exp2Outcome, out_dir: Path, config: Exp2Config,
                      provenance: dict) -> dict[str, Path]:
    files = {"records": out_dir / "trials.jsonl",
             "csv": write_csv(out_dir / "attempts.csv", outcome.attempts)}
    methods = list(dict.fromkeys(a.method for a in outcome.attempts))
    rows = []
    for m in methods:
        mine = [a.result for a in outcome.attempts if a.method == m]
        rows.append(table2_row(m, [r.error_mm for r in mine], [r.error_deg for r in mine],
                               [r.time_to_stable_s for r in mine]))
    retargeted = sum(a.status == "retargeted" for a in outcome.attempts)
    lines = ["# Exp 2: pose control in the atrium phantom (Table II)", "",
             f"{config.attempts} attempts per target (seed {config.seed}), {config.steps} "
             f"control steps, imaging budget {config.imaging_budget}; intermediate pose, then "
             "the stage moves by x_d - x_w. Time: from the first command to the stable "
             f"state. Rig: {provenance.get('backend', 'unknown')}.",
             f"Attempts whose (y, theta) the model could not reach (aimed at the nearest): "
             f"{retargeted} of {len(outcome.attempts)}.", "",
             "## Table II", "", format_table2(rows), "", "## Paper (Table II, real rig)", "",
             "| method | pos AVG (mm) | pos STD (mm) | ori AVG (deg) | ori STD (deg) | time (s) |",
             "| --- | --- | --- | --- | --- | --- |"]
    lines += [f"| {m} | {v[0]} | {v[1]} | {v[2]} | {v[3]} | {v[4]} |"
              for m, v in PAPER_TABLE2.items()]
    files["position_png"] = plot_errors(out_dir / "position_errors.png", outcome.attempts,
                                        "error_mm", "position error (mm)",
                                        "Exp 2: position error per target (Fig. 6f)")
    files["orientation_png"] = plot_errors(out_dir / "orientation_errors.png",
                                           outcome.attempts, "error_deg",
                                           "orientation error (deg)",
                                           "Exp 2: orientation error per target (Fig. 6g)")
    files["positions_png"] = plot_positions(out_dir / "positions.png", outcome.attempts,
                                            "Exp 2: targets and final tips")
    lines += ["", "![position](position_errors.png)", "",
              "![orientation](orientation_errors.png)", "", "![positions](positions.png)", ""]
    files["report"] = out_dir / "report.md"
    files["report"].write_text("\n".join(lines), encoding="utf-8")
    return files
