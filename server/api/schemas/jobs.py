"""Jobs: trial requests (JobCreate) and what a job looks like from outside (JobPublic)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import Field

from server.api.schemas.common import (
    ControllerName,
    JobKind,
    JobState,
    PublicModel,
    RowId,
    StrictModel,
    TargetIn,
)


class JobCreate(StrictModel):
    """Drive the tip to `target` with `controller`, open loop (Algorithm 1 of the paper)."""

    target: TargetIn
    controller: ControllerName
    model_id: RowId | None = Field(None, description="default: the controller's active model")
    imaging_budget: int = Field(0, ge=0, le=50, description="extra camera images allowed")
    stage_offset_mm: Annotated[float, Field(ge=-100.0, le=100.0)] | Literal["auto"] = Field(
        0.0, description="stage move after the bending, mm; \"auto\": the smallest move that "
                    "brings the target into the model's workspace (Exp 2's rule for a pose)")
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
