"""The rig as a model sees it: measured poses in the model's frame.

A model learned tip poses with the stage where its training data were recorded
(controllers.control.frame.StageFrame). The planner takes the session's poses as they are,
so the trial job hands it :class:`ModelFrameRig`: every pose it measures has the stage's
shift from the training position taken out, using the stage's position at that moment
(before and after the trial's stage move alike). Everything else is the rig's own, the
stage position included, so the planner's relative stage move and the samples' stage
column are the real ones. The samples and the result come back to the world frame through
:meth:`ModelFrameRig.sample_to_world` and :meth:`ModelFrameRig.scored_in_world`.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from controllers.control.frame import StageFrame
from hardware.pose import Pose


class ModelFrameRig:
    """A thin view of a (guarded) rig whose measured poses are in `frame`'s model frame."""

    def __init__(self, rig: Any, frame: StageFrame) -> None:
        self._rig = rig
        self._frame = frame

    def __getattr__(self, name: str) -> Any:
        return getattr(self._rig, name)

    def measure_pose(self) -> Pose:
        return self._frame.pose_to_model(self._rig.measure_pose(), self._rig.stage_mm())

    def _to_world(self, pose: Pose, stage_mm: float) -> Pose:
        return Pose(pose.x_mm + self._frame.shift_mm(stage_mm), pose.y_mm, pose.theta_deg)

    def sample_to_world(self, sample: Any) -> Any:
        """A TrialSample (measured, predicted) in the world frame, at its own stage."""
        shift = self._frame.shift_mm(sample.stage_mm)
        measured = None if sample.measured is None else self._to_world(sample.measured,
                                                                       sample.stage_mm)
        predicted = sample.predicted
        if predicted is not None and predicted[0] is not None:
            predicted = (predicted[0] + shift, *predicted[1:])
        return replace(sample, measured=measured, predicted=predicted)

    def scored_in_world(self, result: Any, target: Any) -> Any:
        """A TrialResult with its final pose in the world frame (the stage where it stands
        now) and its errors measured from the world `target`, not the model-frame aim."""
        final = self._to_world(result.final_pose, self._rig.stage_mm())
        wanted = Pose(target.x_mm, target.y_mm, target.theta_deg or 0.0)
        return replace(result, target=target, final_pose=final,
                       error_mm=final.position_error_mm(wanted),
                       error_deg=None if target.theta_deg is None
                       else final.orientation_error_deg(wanted))
