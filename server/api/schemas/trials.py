"""Trials and their time series, as stored by the worker."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import Field

from server.api.schemas.common import PosePublic, PublicModel


class TrialPublic(PublicModel):
    id: int
    rig_id: str = Field(..., description="the rig whose console made it")
    job_id: int | None
    experiment: str | None
    controller: str
    model_id: int | None
    model_hash: str | None
    status: str
    target: PosePublic
    imaging_budget: int
    stage_offset_mm: float
    steps: int
    initial_pose: PosePublic | None
    final_pose: PosePublic | None
    position_error_mm: float | None
    orientation_error_deg: float | None
    time_to_stable_s: float | None
    images_used: int | None
    clipped_steps: int | None
    fault_count: int = Field(0, ge=0, description="rig faults the driver recovered "
                             "during the trial (each in provenance.faults)")
    seed: int | None
    plant_config_hash: str | None
    software_version: str
    operator: str
    error: str | None
    started_at: datetime
    finished_at: datetime | None


class TrialSamplePublic(PublicModel):
    seq: int
    time_s: float
    phase: str
    stage_mm: float | None
    commanded_kpa: list[float]
    measured_kpa: list[float] | None
    predicted_pose: PosePublic | None
    measured_pose: PosePublic | None


class TrialDetail(TrialPublic):
    provenance: dict[str, Any]
    samples: list[TrialSamplePublic]
