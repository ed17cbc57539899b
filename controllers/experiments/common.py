"""What both experiments share: resting the catheter, trial records, CSV and plots.

Every attempt becomes one trial record, written as a JSON line (the server's trial schema
can import these lines; until then they are the record). A caller that stores trials as
they happen passes ``on_sample``: it gets every sample with the AttemptStart it belongs to.
"""

from __future__ import annotations

import csv
import json
import logging
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from controllers.control import (
    DEFAULT_APPROACH,
    DEFAULT_GUARD,
    Approach,
    Controller,
    ImageGuard,
    Plan,
    StableDetector,
    Target,
    TrialResult,
    TrialSample,
    run_open_loop_trial,
    trial_summary,
)
from hardware.errors import UnreachableTargetError
from hardware.pose import Pose

if TYPE_CHECKING:
    from hardware.session import RigSession

log = logging.getLogger(__name__)

MAX_REST_S = 60.0


@dataclass(frozen=True)
class AttemptKey:
    """Which attempt: of which method at which target, its index and imaging budget."""

    experiment: str
    method: str
    target_id: int
    attempt: int
    target: Target
    imaging_budget: int


@dataclass(frozen=True)
class AttemptStart(AttemptKey):
    """Which attempt the samples now arriving belong to (the Attempt comes when it ends)."""

    steps: int
    stage_offset_mm: float | None = None


SampleCallback = Callable[[AttemptStart, TrialSample], None]
"""``on_sample(start, sample)`` for every sample of every attempt, as it is taken."""


def sample_callback(on_sample: SampleCallback | None, start: AttemptStart
                    ) -> Callable[[TrialSample], None] | None:
    """The per-trial ``on_sample`` of run_open_loop_trial for one attempt."""
    return None if on_sample is None else partial(on_sample, start)


@dataclass(frozen=True)
class Attempt(AttemptKey):
    """One attempt of one method at one target: its record and, if it ran, its result."""

    status: str                       # "ok", or "retargeted" when aimed at the nearest point
    result: TrialResult
    aimed_at: Target
    extra: dict[str, Any] = field(default_factory=dict)

    def record(self) -> dict[str, Any]:
        plan = self.result.plan
        return {
            "experiment": self.experiment, "method": self.method,
            "target_id": self.target_id, "attempt": self.attempt, "status": self.status,
            "imaging_budget": self.imaging_budget, "aimed_at": self.aimed_at.as_dict(),
            **trial_summary(self.result),
            "initial_pose": asdict(self.result.samples[0].measured),
            "plan_pressures_kpa": np.round(plan.pressures_kpa, 3).tolist(),
            **self.extra,
        }


def settle(session: RigSession, pressures_kpa: Sequence[float],
           max_s: float = MAX_REST_S) -> Pose:
    """Command `pressures_kpa` and wait until the tip is stable; the pose it rests at."""
    session.set_pressures_kpa(np.asarray(pressures_kpa, dtype=float))
    detector = StableDetector()
    started = session.now_s()
    while True:
        session.wait_s(session.config.control_period_s)
        pose = session.measure_pose()
        if detector.add(session.now_s(), pose) or session.now_s() - started >= max_s:
            return pose


def attempt(session: RigSession, controller: Controller, target: Target, steps: int, *,
            experiment: str, target_id: int, index: int, imaging_budget: int,
            stage_offset_mm: float | None = None,
            on_sample: Callable | None = None,
            approach: Approach = DEFAULT_APPROACH,
            guard: ImageGuard = DEFAULT_GUARD) -> Attempt:
    """Run one trial; a target outside the model's workspace is aimed at its nearest point.

    The refusal is the planner's contract; an experiment still owes the method a number, so
    it aims where the model says it can get and scores against the real target (which
    images at rest correct toward).
    """
    aim, status = target, "ok"
    try:
        result = run_open_loop_trial(session, controller, aim, steps, imaging_budget,
                                     stage_offset_mm, on_sample=on_sample, approach=approach,
                                     guard=guard)
    except UnreachableTargetError as e:
        aim = Target(e.nearest[0], e.nearest[1], target.theta_deg)
        status = "retargeted"
        log.info("%s: target %d outside the workspace; aiming at %s", controller.method,
                 target_id, e.nearest)
        result = run_open_loop_trial(session, controller, aim, steps, imaging_budget,
                                     stage_offset_mm, on_sample=on_sample, approach=approach,
                                     guard=guard, goal=target)
    return Attempt(experiment, controller.method, target_id, index, target, imaging_budget,
                   status, scored_against(result, target), aim)


class _Replay:
    """A controller that plans nothing: it hands out one recorded plan (open-loop replay)."""

    def __init__(self, controller: Controller, plan: Plan) -> None:
        self.method = controller.method
        self.n_state = controller.n_state
        self.control_period_s = controller.control_period_s
        self._controller, self._plan = controller, plan

    def simulate(self, x0: np.ndarray, pressures_kpa: np.ndarray,
                 u_start_kpa: np.ndarray) -> np.ndarray:
        return self._controller.simulate(x0, pressures_kpa, u_start_kpa)

    def plan(self, x0: np.ndarray, target: Target, steps: int, *,
             u_prev_kpa: np.ndarray | None = None) -> Plan:
        return self._plan


def replay_open_loop(session: RigSession, controller: Controller, done: Attempt,
                     approach: Approach = DEFAULT_APPROACH) -> TrialResult:
    """The open-loop twin of an attempt: its first plan applied again from rest, no images.

    An attempt with images starts from that plan and departs from it at its first image, so
    the twin shows what the images (and a guard's fallback) changed, free of the planner's
    own sensitivity to the starting image.
    """
    settle(session, np.zeros(session.n_inputs))
    result = run_open_loop_trial(session, _Replay(controller, done.result.plan), done.aimed_at,
                                 len(done.result.plan.pressures_kpa), approach=approach)
    return scored_against(result, done.target)


def scored_against(result: TrialResult, target: Target) -> TrialResult:
    """`result` with its errors measured from `target`: the real target, not the pose aimed at."""
    final = result.final_pose
    return replace(result, target=target, error_mm=target.position_error_mm(final),
                   error_deg=target.orientation_error_deg(final))


class RecordWriter:
    """Appends one JSON line per attempt to ``trials.jsonl``."""

    def __init__(self, path: Path) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("", encoding="utf-8")

    def write(self, item: Attempt) -> None:
        with self.path.open("a", encoding="utf-8") as f:
            f.write(json.dumps(item.record()) + "\n")


CSV_COLUMNS = ("experiment", "method", "imaging_budget", "target_id", "attempt", "status",
               "target_x_mm", "target_y_mm", "target_theta_deg", "final_x_mm", "final_y_mm",
               "final_theta_deg", "error_mm", "error_deg", "time_to_stable_s", "images_used",
               "clipped_steps")


def write_csv(path: Path, attempts: Sequence[Attempt]) -> Path:
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(CSV_COLUMNS)
        for a in attempts:
            r, p = a.result, a.result.final_pose
            writer.writerow([a.experiment, a.method, a.imaging_budget, a.target_id, a.attempt,
                             a.status, a.target.x_mm, a.target.y_mm, a.target.theta_deg,
                             p.x_mm, p.y_mm, p.theta_deg, r.error_mm, r.error_deg,
                             r.time_to_stable_s, r.images_used, r.plan.clipped_steps])
    return path


def plot_errors(path: Path, attempts: Sequence[Attempt], value: str, ylabel: str,
                title: str) -> Path:
    """Per-target distributions (Fig. 6 f, g): one box per target and method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = sorted({a.method for a in attempts})
    targets = sorted({a.target_id for a in attempts})
    fig, ax = plt.subplots(figsize=(1.2 + 1.1 * len(targets) * max(1, len(methods)) / 2, 3.6))
    width = 0.8 / max(1, len(methods))
    for j, method in enumerate(methods):
        data = [[getattr(a.result, value) for a in attempts
                 if a.method == method and a.target_id == t
                 and getattr(a.result, value) is not None] for t in targets]
        positions = [i + (j - (len(methods) - 1) / 2) * width for i in range(len(targets))]
        kept = [(p, d) for p, d in zip(positions, data, strict=True) if d]
        if kept:
            box = ax.boxplot([d for _, d in kept], positions=[p for p, _ in kept],
                             widths=width * 0.9, patch_artist=True, manage_ticks=False,
                             medianprops={"color": "k"})
            for patch in box["boxes"]:
                patch.set_facecolor(f"C{j}")
            ax.plot([], [], color=f"C{j}", lw=6, label=method)
    ax.set_xticks(range(len(targets)), [f"T{t}" for t in targets])
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_positions(path: Path, attempts: Sequence[Attempt], title: str) -> Path:
    """Targets and final tip positions in the table plane, one colour per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.0, 4.2))
    targets = {a.target_id: a.target for a in attempts}
    ax.scatter([t.y_mm for t in targets.values()], [t.x_mm for t in targets.values()],
               marker="x", color="k", s=60, label="target")
    for j, method in enumerate(sorted({a.method for a in attempts})):
        mine = [a for a in attempts if a.method == method]
        ax.scatter([a.result.final_pose.y_mm for a in mine],
                   [a.result.final_pose.x_mm for a in mine], s=18, color=f"C{j}", label=method)
    ax.set_xlabel("y (mm)")
    ax.set_ylabel("x (mm)")
    ax.set_title(title)
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
