"""The experiment job: Exp 1 or Exp 2, each attempt stored as a labelled trial."""

from __future__ import annotations

import shutil
from typing import Any

from controllers.control import METHOD_KINDS
from server.errors import UnavailableError
from server.jobs.context import JobContext
from server.jobs.recorder import TrialRecorder
from server.registry import to_json


def run_experiment_job(ctx: JobContext) -> dict[str, Any]:
    """Exp 1 or Exp 2 as one job: the experiment script drives the rig with the registry's
    controllers (the same workspace the console checks and draws), and each attempt becomes
    a stored trial labelled with the experiment, its samples committed as they arrive (like
    a single trial's)."""
    p = ctx.params
    name = p["experiment"]
    spec = ctx.toolkit.experiments.get(name)
    if spec is None:
        raise UnavailableError(f"this build has no {name} runner in controllers.experiments")
    methods = p.get("controllers") or list(METHOD_KINDS)
    rows = {m: ctx.registry.resolve_for_states(m, spec.state_columns) for m in methods}
    controllers = {m: ctx.registry.controller(row) for m, row in rows.items()}
    expected = spec.attempts_per_method * len(methods)
    trial_ids: list[int] = []
    open_trial: dict[Any, TrialRecorder] = {}  # the attempt whose samples are arriving

    def on_sample(start: Any, sample: Any) -> None:
        if start not in open_trial:
            open_trial.clear()
            target = {"x_mm": start.target.x_mm, "y_mm": start.target.y_mm,
                      "theta_deg": start.target.theta_deg}
            open_trial[start] = TrialRecorder(
                ctx, rows[start.method], start.method, target, start.steps,
                start.imaging_budget, start.stage_offset_mm, experiment=name)
        open_trial[start].sample(sample)

    def on_attempt(attempt: Any) -> None:
        (recorder,) = open_trial.values()
        open_trial.clear()
        recorder.finish(attempt.result, attempt={
            "target_id": attempt.target_id, "attempt": attempt.attempt,
            "status": attempt.status, **to_json(getattr(attempt, "extra", {}))})
        trial_ids.append(recorder.trial_id)
        ctx.progress(min(len(trial_ids) / expected, 0.99),
                     f"{len(trial_ids)} of {expected} attempts")

    out_dir = ctx.registry.data_dir / "experiments" / f"{name}-job{ctx.job_id}"
    try:
        outcome = spec.run(ctx.rig, controllers, out_dir, int(p.get("seed") or 0), on_attempt,
                           on_sample)
    except BaseException as e:
        for recorder in open_trial.values():  # the attempt it stopped in
            recorder.fail(e)
        # Its trials and samples stay in the store; a report of half a run is no artifact
        shutil.rmtree(out_dir, ignore_errors=True)
        raise
    files = {k: str(v) for k, v in getattr(outcome, "files", {}).items()}
    return {"experiment": name, "trial_ids": trial_ids, "files": files}
