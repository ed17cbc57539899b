"""The trial job: one open-loop trial (Algorithm 1), its samples stored as they arrive.

The controller is the registry's, built once per model with its workspace sampled from the
rest state (what the API checked the target against). The trial starts with the stage at
home (server/jobs/stage.py) and plans in the model's frame: the measured start pose and the
aim (the world target less the stage offset) have the stage's shift from the training
position taken out, then the stage moves by the offset. The final pose is scored against
the world target. Samples, the final pose and the errors are stored in the world frame.
"""

from __future__ import annotations

from typing import Any

from controllers.control.frame import StageFrame
from server.jobs.context import JobContext
from server.jobs.model_frame import ModelFrameRig
from server.jobs.recorder import TrialRecorder

STAGE_POLICY = "returns home after the trial"


def run_trial_job(ctx: JobContext) -> dict[str, Any]:
    """One open-loop trial (Algorithm 1); every sample is committed as it arrives."""
    p = ctx.params
    model_row = ctx.registry.resolve(p["controller"], p.get("model_id"))
    controller = ctx.registry.controller(model_row)
    reach = ctx.registry.reach(model_row)
    frame = StageFrame() if reach is None else reach.frame
    t = p["target"]
    target = ctx.toolkit.make_target(t["x_mm"], t["y_mm"], t.get("theta_deg"))
    steps = int(p.get("steps") or ctx.worker.control_steps)
    offset_mm = float(p.get("stage_offset_mm") or 0.0)
    start_mm = ctx.worker.stage_home.start_trial(ctx.rig)
    aim = ctx.toolkit.make_target(t["x_mm"] - offset_mm - frame.shift_mm(start_mm), t["y_mm"],
                                  t.get("theta_deg"))
    stage = {"start_mm": start_mm, "offset_mm": offset_mm,
             "offset_auto": bool(p.get("stage_offset_auto", False)),
             "training_stage_mm": frame.training_stage_mm, "after_trial": STAGE_POLICY,
             "model_frame_aim": {"x_mm": aim.x_mm, "y_mm": aim.y_mm,
                                 "theta_deg": aim.theta_deg}}
    recorder = TrialRecorder(ctx, model_row, p["controller"], t, steps, p["imaging_budget"],
                             offset_mm, provenance={"stage": stage})
    rig = ModelFrameRig(ctx.rig, frame)

    def on_sample(sample: Any) -> None:
        recorder.sample(rig.sample_to_world(sample))
        ctx.progress(min(recorder.seq / max(steps, 1), 0.99),
                     f"step {recorder.seq} of about {steps}")

    try:
        result = ctx.toolkit.run_trial(rig, controller, aim, steps,
                                       imaging_budget=p["imaging_budget"],
                                       stage_offset_mm=offset_mm or None,
                                       on_sample=on_sample, cancel=ctx.cancel)
    except BaseException as e:
        recorder.fail(e)
        raise
    return recorder.finish(rig.scored_in_world(result, target))
