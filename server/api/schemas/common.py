"""Shared schema pieces: strict request models, poses and targets with units in the names."""

from __future__ import annotations

from typing import Annotated, Generic, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field

from hardware.pose import Pose

ControllerName = Literal["nnkm", "lnkm", "mbkm", "ssm", "pcc"]
ModelKind = Literal["nink", "link", "mbkm", "ssm", "pcc"]
JobState = Literal["queued", "running", "succeeded", "failed", "cancelled", "interrupted"]
JobKind = Literal["trial", "collect", "train", "experiment"]

TrainingPreset = Literal["fast", "paper"]  # controllers.training.PRESETS (a test checks)

ItemT = TypeVar("ItemT")

DB_INT_MAX = 2**63 - 1
"""The largest integer the store holds (a signed 64-bit INTEGER / BIGINT): ids, offsets and
seeds above it are refused with a 422 instead of failing in the database."""

RowId = Annotated[int, Field(ge=1, le=DB_INT_MAX)]
Seed = Annotated[int, Field(ge=0, le=DB_INT_MAX,
                            description=f"random seed, 0 to {DB_INT_MAX} (stored)")]
NAME_PATTERN = r"^[\w-][\w.-]*$"
"""Dataset and model names (folder names in the artifact folder): letters, digits, '_', '-'
and '.', not starting with '.' (no '.', '..' or hidden folder)."""
Name = Annotated[str, Field(min_length=1, max_length=120, pattern=NAME_PATTERN)]


class StrictModel(BaseModel):
    """Request bodies: unknown fields and NaN/inf are refused with a 422 naming the field."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class PublicModel(BaseModel):
    """Response bodies, built from table rows or dataclasses."""

    model_config = ConfigDict(from_attributes=True)


class PosePublic(PublicModel):
    x_mm: float
    y_mm: float
    theta_deg: float | None = None

    @classmethod
    def from_pose(cls, pose: Pose | None) -> PosePublic | None:
        if pose is None:
            return None
        return cls(x_mm=pose.x_mm, y_mm=pose.y_mm, theta_deg=pose.theta_deg)


class TargetIn(StrictModel):
    """A tip target in the world frame; theta_deg omitted means position-only control."""

    x_mm: float = Field(..., ge=-500.0, le=500.0)
    y_mm: float = Field(..., ge=-500.0, le=500.0)
    theta_deg: float | None = Field(None, gt=-90.0, lt=90.0)


class ErrorPublic(BaseModel):
    """Every error answer (4xx, 5xx): what went wrong, in words, and the error's class name."""

    detail: str
    error: str
    nearest: list[float] | None = Field(
        None, description="nearest reachable point (x_mm, y_mm[, theta_deg]) when known"
    )
    request_id: str | None = Field(
        None, description="on a 500: the id the server's log line of the failure carries")


class Page(BaseModel, Generic[ItemT]):
    items: list[ItemT]
    total: int
    offset: int
    limit: int
