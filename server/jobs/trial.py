"""The trial job: one open-loop trial (Algorithm 1), its samples stored as they arrive.

The controller is the registry's, built once per model with its workspace sampled from the
rest state (what the API checked the target against). The trial starts with the stage at
home (server/jobs/stage.py) and plans in the model's frame: the measured start pose and the
aim (the world target less the stage offset) have the stage's shift from the training
position taken out, then the stage moves by the offset. The final pose is scored against
the world target. Samples, the final pose, the errors and a refusal's nearest reachable
point are stored in the world frame.
"""

from __future__ import annotations

from typing import Any

from controllers.control.frame import StageFrame
from hardware.errors import UnreachableTargetError
from server.jobs.context import JobContext
from server.jobs.model_frame import ModelFrameRig
from server.jobs.recorder import TrialRecorder

STAGE_POLICY = "returns home after the trial"


def run_trial_job(ctx: JobContext) -> dict[str, Any]:
    """One open-loop trial (Algorithm 1); every sample is committed as it arrives, and a
    trial that fails after it was queued is recorded with the reason."""
    p = ctx.params
    model_row = ctx.registry.resolve(p["controller"], p.get("model_id"))
    t = p["target"]
    steps = int(p.get("steps") or ctx.worker.control_steps)
    offset_mm = float(p.get("stage_offset_mm") or 0.0)
    recorder = TrialRecorder(ctx, model_row, p["controller"], t, steps, p["imaging_budget"],
                             offset_mm)
    try:
        controller = ctx.registry.controller(model_row)
        reach = ctx.registry.reach(model_row)
        frame = StageFrame() if reach is None else reach.frame
        start_mm = ctx.worker.stage_home.start_trial(ctx.rig)
        shift_mm = frame.shift_mm(start_mm) + offset_mm  # world x - model x while planning
        aim = ctx.toolkit.make_target(t["x_mm"] - shift_mm, t["y_mm"], t.get("theta_deg"))
        recorder.note(stage={
            "start_mm": start_mm, "offset_mm": offset_mm,
            "offset_auto": bool(p.get("stage_offset_auto", False)),
            "training_stage_mm": frame.training_stage_mm, "after_trial": STAGE_POLICY,
            "model_frame_aim": {"x_mm": aim.x_mm, "y_mm": aim.y_mm,
                                "theta_deg": aim.theta_deg}})
        rig = ModelFrameRig(ctx.rig, frame)

        # images at rest (the console's default) re-plan the whole horizon after each one
        expected = steps * (1 + int(p["imaging_budget"]))

        def on_sample(sample: Any) -> None:
            recorder.sample(rig.sample_to_world(sample))
            ctx.progress(min(recorder.seq / max(expected, 1), 0.99),
                         f"step {recorder.seq} of about {expected}")

        try:
            result = ctx.toolkit.run_trial(rig, controller, aim, steps,
                                           imaging_budget=p["imaging_budget"],
                                           stage_offset_mm=offset_mm or None,
                                           on_sample=on_sample, cancel=ctx.cancel)
        except UnreachableTargetError as e:
            raise _refusal_in_world(e, t, start_mm + offset_mm, shift_mm) from e
    except BaseException as e:
        recorder.fail(e)
        raise
    return recorder.finish(rig.scored_in_world(result, ctx.toolkit.make_target(
        t["x_mm"], t["y_mm"], t.get("theta_deg"))))


def _refusal_in_world(error: UnreachableTargetError, target: dict[str, Any], stage_mm: float,
                      shift_mm: float) -> UnreachableTargetError:
    """The controller's refusal (model frame) in the operator's terms: the world target and
    the nearest point it could reach, with the stage where the trial would have put it."""
    where = f"with the stage at {stage_mm:.1f} mm"
    if error.nearest is None:
        return UnreachableTargetError(
            f"the controller refused target ({target['x_mm']:.2f}, {target['y_mm']:.2f}) mm "
            f"{where}: {error}")
    nearest = (round(error.nearest[0] + shift_mm, 2), *error.nearest[1:])
    return UnreachableTargetError(
        f"the controller refused target ({target['x_mm']:.2f}, {target['y_mm']:.2f}) mm "
        f"{where}: it lies outside its model's reachable workspace; the nearest reachable "
        f"point is ({nearest[0]:.2f}, {nearest[1]:.2f}) mm", nearest=nearest)
