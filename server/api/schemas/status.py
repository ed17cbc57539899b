"""Health, e-stop, live-stream and summary-table schemas."""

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


class Table1Row(BaseModel):
    """Exp 1 statistics of the Euclidean position errors of one controller (Table I)."""

    controller: str
    n_trials: int
    avg_mm: float
    std_mm: float
    max_mm: float
    acc_1_5_pct: float = Field(..., description="share of errors <= 1.5 mm, percent")
    acc_3_5_pct: float = Field(..., description="share of errors <= 3.5 mm, percent")


class Table2Row(BaseModel):
    """Exp 2 position / orientation errors and mean time of one controller (Table II)."""

    controller: str
    n_trials: int
    position_avg_mm: float
    position_std_mm: float
    orientation_avg_deg: float | None
    orientation_std_deg: float | None
    mean_time_s: float | None
