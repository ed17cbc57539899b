"""Jobs: trial requests (JobCreate) and what a job looks like from outside (JobPublic)."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import Field

from server.api.schemas.common import (
    ControllerName,
    JobKind,
    JobState,
    PublicModel,
    StrictModel,
    TargetIn,
)


class JobCreate(StrictModel):
    """Drive the tip to `target` with `controller`, open loop (Algorithm 1 of the paper)."""

    target: TargetIn
    controller: ControllerName
    model_id: int | None = Field(None, description="default: the controller's active model")
    imaging_budget: int = Field(0, ge=0, le=50, description="extra camera images allowed")
    stage_offset_mm: float = Field(0.0, ge=-100.0, le=100.0, description="stage move, mm")
    steps: int | None = Field(None, ge=1, le=400, description="plan length; default setting")


class JobPublic(PublicModel):
    id: int
    rig_id: str = Field(..., description="the rig whose console made it")
    kind: JobKind
    state: JobState
    progress: float = Field(..., ge=0.0, le=1.0, description="fraction done")
    message: str
    params: dict[str, Any]
    result: dict[str, Any] | None
    error: str | None
    operator: str
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
