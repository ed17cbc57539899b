"""The trial job: one open-loop trial (Algorithm 1), its samples stored as they arrive."""

from __future__ import annotations

from typing import Any

from server.db.tables import ModelRow
from server.jobs.context import JobContext
from server.jobs.recorder import TrialRecorder


def controller_for(ctx: JobContext, method: str, model_row: ModelRow) -> Any:
    """The controller `method` on the stored model `model_row`, at the console's period."""
    return ctx.toolkit.build_controller(method, ctx.registry.load(model_row), ctx.rig.limits,
                                        control_period_s=ctx.worker.control_period_s)


def run_trial_job(ctx: JobContext) -> dict[str, Any]:
    """One open-loop trial (Algorithm 1); every sample is committed as it arrives."""
    p = ctx.params
    model_row = ctx.registry.resolve(p["controller"], p.get("model_id"))
    controller = controller_for(ctx, p["controller"], model_row)
    t = p["target"]
    target = ctx.toolkit.make_target(t["x_mm"], t["y_mm"], t.get("theta_deg"))
    steps = int(p.get("steps") or ctx.worker.control_steps)
    recorder = TrialRecorder(ctx, model_row, p["controller"], t, steps, p["imaging_budget"],
                             p.get("stage_offset_mm"))

    def on_sample(sample: Any) -> None:
        recorder.sample(sample)
        ctx.progress(min(recorder.seq / max(steps, 1), 0.99),
                     f"step {recorder.seq} of about {steps}")

    try:
        result = ctx.toolkit.run_trial(ctx.rig, controller, target, steps,
                                       imaging_budget=p["imaging_budget"],
                                       stage_offset_mm=p.get("stage_offset_mm"),
                                       on_sample=on_sample, cancel=ctx.cancel)
    except BaseException as e:
        recorder.fail(e)
        raise
    return recorder.finish(result)

