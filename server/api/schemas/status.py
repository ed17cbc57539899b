"""Health, e-stop and experiment schemas (Table I/II rows live in controllers.metrics_tables)."""

from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, Field

from server.api.schemas.common import ControllerName, PosePublic, StrictModel


class HealthPublic(BaseModel):
    status: str = "ok"
    version: str
    backend: str
    connected: bool
    estop_latched: bool
    pressures_kpa: list[float]
    stage_mm: float
    last_pose: PosePublic | None
    rig_time_s: float
    active_job_id: int | None
    queued_jobs: int
    token_required: bool
    scene_url: str | None


class EStopPublic(BaseModel):
    latched: bool
    latched_at: datetime | None
    cancelled_job_ids: list[int] = Field(default_factory=list)


class ExperimentCreate(StrictModel):
    """Run Exp 1 (position control) or Exp 2 (pose control in the atrium) as one job."""

    experiment: str = Field(..., pattern=r"^exp[12]$")
    controllers: list[ControllerName] | None = Field(None, description="default: all")
    seed: int = Field(0, ge=0)
