"""Health, e-stop and experiment schemas (Table I/II rows live in controllers.metrics_tables)."""

from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, Field, field_validator

from server.api.schemas.common import ControllerName, PosePublic, Seed, StrictModel


class HealthPublic(BaseModel):
    """The rig as last read: measured pressures beside the commanded targets, and why the
    console is latched (``latch_reason``: none, estop, watchdog or sensor)."""

    status: str = "ok"
    version: str
    backend: str
    rig_id: str = Field(..., description="the rig this console drives (setting rig_id)")
    connected: bool
    estop_latched: bool
    latch_reason: str = Field(..., description="none, estop, watchdog or sensor")
    latched_at: datetime | None
    pressures_kpa: list[float] = Field(..., description="measured")
    commanded_kpa: list[float] = Field(..., description="the firmware's accepted targets")
    vented: bool = Field(..., description="the vent valves are open")
    sensor_faults: int = Field(..., ge=0, description="bit i: chamber i+1's pressure "
                               "sensor failed its last read")
    stage_mm: float
    camera_available: bool = Field(..., description="the rig has a camera and its last read "
                                   "found it there; without one no pose is measured")
    last_pose: PosePublic | None
    rig_time_s: float
    active_job_id: int | None
    queued_jobs: int
    token_required: bool
    scene_url: str | None


class EStopPublic(BaseModel):
    latched: bool
    latch_reason: str = Field(..., description="none, estop, watchdog or sensor")
    latched_at: datetime | None
    cancelled_job_ids: list[int] = Field(default_factory=list)


class ExperimentCreate(StrictModel):
    """Run Exp 1 (position control) or Exp 2 (pose control in the atrium) as one job."""

    experiment: str = Field(..., pattern=r"^exp[12]$")
    controllers: list[ControllerName] | None = Field(
        None, min_length=1, json_schema_extra={"uniqueItems": True},
        description="each once; omitted (or null): all five")
    seed: Seed = 0

    @field_validator("controllers")
    @classmethod
    def _each_once(cls, value: list[str] | None) -> list[str] | None:
        if value is not None and len(set(value)) != len(value):
            raise ValueError(f"controllers {value} name one twice; name each once")
        return value
