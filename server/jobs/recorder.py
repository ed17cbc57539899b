"""Writes one trial and its samples to the store as they arrive, and publishes them.

Each sample is its own commit, so a crash or a fault mid-trial keeps everything measured;
used live by single trials and by every attempt of an experiment. The faults the driver
recovered while the trial ran (a retried timeout, a garbled reply, a reconnect, a retried
camera frame) are taken after every sample and recorded with the trial: their count in
``fault_count``, each one in ``provenance["faults"]``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hardware.pose import STATE_NAMES, Pose
from hardware.version import software_version
from server.db import trials as trial_store
from server.db.tables import ModelRow, utc_now
from server.jobs.context import JobContext


def _pose_fields(prefix: str, pose: Pose | None) -> dict[str, float | None]:
    values = (None, None, None) if pose is None else (pose.x_mm, pose.y_mm, pose.theta_deg)
    return {f"{prefix}_{n}": v for n, v in zip(STATE_NAMES, values, strict=True)}


def _floats(values: Any) -> list[float] | None:
    if values is None:
        return None
    return [float(v) for v in np.asarray(values, dtype=float).ravel()]


def _predicted_fields(predicted: Any) -> dict[str, float | None]:
    """(x, y[, theta]) with None where the model does not predict a component."""
    values = [] if predicted is None else list(predicted)
    names = ("predicted_x_mm", "predicted_y_mm", "predicted_theta_deg")
    return {n: (None if i >= len(values) or values[i] is None else float(values[i]))
            for i, n in enumerate(names)}


class TrialRecorder:
    """Writes one trial and its samples to the store, each sample in its own commit, and
    publishes them on the live stream; used live by trials and after each experiment
    attempt."""

    def __init__(self, ctx: JobContext, model_row: ModelRow, controller: str,
                 target: dict[str, Any], steps: int, imaging_budget: int,
                 stage_offset_mm: float | None, experiment: str | None = None) -> None:
        self.ctx = ctx
        self.seq = 0
        self.first_pose: Pose | None = None
        self.faults: list[dict[str, Any]] = []
        self._notes: dict[str, Any] = {}
        rig = ctx.rig.provenance()
        with ctx.db.session() as s:
            self.trial_id = trial_store.create_trial(
                s, job_id=ctx.job_id, experiment=experiment, controller=controller,
                model_id=model_row.id, model_hash=model_row.model_hash,
                target_x_mm=target["x_mm"], target_y_mm=target["y_mm"],
                target_theta_deg=target.get("theta_deg"),
                imaging_budget=int(imaging_budget),
                stage_offset_mm=float(stage_offset_mm or 0.0), steps=steps,
                seed=ctx.params.get("seed"),
                plant_config_hash=rig.get("plant_config_hash"),
                software_version=software_version(), operator=ctx.operator,
                provenance={"rig": rig, "model": model_row.name,
                            "model_kind": model_row.kind},
            ).id
        ctx.worker.clear_predicted(ctx.job_id)
        ctx.worker.bus.publish("trial", trial_id=self.trial_id, job_id=ctx.job_id,
                               status="running")

    def note(self, **provenance: Any) -> None:
        """More of what the trial runs with (e.g. the stage), recorded with its end."""
        self._notes.update(provenance)

    def sample(self, sample: Any) -> None:
        """Store one TrialSample (time_s, phase, p_cmd_kpa, p_meas_kpa, stage_mm,
        predicted, measured) and publish it."""
        measured: Pose | None = sample.measured
        if measured is not None and self.first_pose is None:
            self.first_pose = measured
        predicted = _predicted_fields(sample.predicted)
        with self.ctx.db.session() as s:
            trial_store.add_sample(
                s, self.trial_id, self.seq, time_s=float(sample.time_s),
                phase=str(sample.phase),
                stage_mm=None if sample.stage_mm is None else float(sample.stage_mm),
                commanded_kpa=_floats(sample.p_cmd_kpa) or [],
                measured_kpa=_floats(sample.p_meas_kpa), **predicted,
                **_pose_fields("measured", measured),
            )
        if predicted["predicted_x_mm"] is not None:
            self.ctx.worker.add_predicted(self.ctx.job_id, tuple(
                v for v in predicted.values() if v is not None))
        self.ctx.worker.bus.publish(
            "sample", job_id=self.ctx.job_id, trial_id=self.trial_id, seq=self.seq,
            time_s=sample.time_s, phase=sample.phase, commanded_kpa=_floats(sample.p_cmd_kpa),
            measured_pose=None if measured is None else [measured.x_mm, measured.y_mm,
                                                         measured.theta_deg])
        self.seq += 1
        self.faults += self.ctx.worker.take_faults(self.ctx.job_id)

    def _fault_fields(self, row_provenance: dict[str, Any],
                      extra: dict[str, Any]) -> dict[str, Any]:
        self.faults += self.ctx.worker.take_faults(self.ctx.job_id)
        return {"fault_count": len(self.faults),
                "provenance": {**row_provenance, **self._notes, **extra,
                               "faults": self.faults}}

    def finish(self, result: Any, **extra_provenance: Any) -> dict[str, Any]:
        """Record a TrialResult; returns the summary the job reports."""
        images = int(result.images_used)
        with self.ctx.db.session() as s:
            row = trial_store.get_trial(s, self.trial_id)
            trial_store.finish_trial(
                s, self.trial_id, status="succeeded", finished_at=utc_now(),
                position_error_mm=float(result.error_mm),
                orientation_error_deg=_optional_float(result.error_deg),
                time_to_stable_s=_optional_float(result.time_to_stable_s),
                images_used=images, clipped_steps=int(result.plan.clipped_steps),
                **_pose_fields("initial", self.first_pose),
                **_pose_fields("final", result.final_pose),
                **self._fault_fields(row.provenance, extra_provenance),
            )
        summary = {"trial_id": self.trial_id, "position_error_mm": float(result.error_mm),
                   "orientation_error_deg": _optional_float(result.error_deg),
                   "time_to_stable_s": _optional_float(result.time_to_stable_s),
                   "images_used": images, "fault_count": len(self.faults)}
        self.ctx.worker.bus.publish("trial", job_id=self.ctx.job_id, status="succeeded",
                                    **summary)
        return summary

    def fail(self, error: BaseException) -> None:
        """End the trial as its job ends (failed or cancelled, same reason, and the nearest
        reachable point when the error has one); the samples so far stay."""
        outcome = self.ctx.worker.outcome_of(error, self.ctx.cancel)
        nearest = getattr(error, "nearest", None)
        extra = {} if nearest is None else {"nearest": [float(v) for v in nearest]}
        with self.ctx.db.session() as s:
            row = trial_store.get_trial(s, self.trial_id)
            trial_store.finish_trial(s, self.trial_id, status=outcome.state,
                                     finished_at=utc_now(), error=(outcome.error or "")[:2000],
                                     **_pose_fields("initial", self.first_pose),
                                     **self._fault_fields(row.provenance, extra))
        self.ctx.worker.bus.publish("trial", trial_id=self.trial_id, job_id=self.ctx.job_id,
                                    status=outcome.state)


def _optional_float(value: Any) -> float | None:
    return None if value is None else float(value)

