"""Shared schema pieces: strict request models, poses and targets with units in the names."""

from __future__ import annotations

from typing import Generic, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field

from hardware.pose import Pose

ControllerName = Literal["nnkm", "lnkm", "mbkm", "ssm", "pcc"]
ModelKind = Literal["nink", "link", "mbkm", "ssm", "pcc"]
JobState = Literal["queued", "running", "succeeded", "failed", "cancelled", "interrupted"]
JobKind = Literal["trial", "collect", "train", "experiment"]

ItemT = TypeVar("ItemT")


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
    """Every 4xx answer: what went wrong, in words, and the error's class name."""

    detail: str
    error: str
    nearest: list[float] | None = Field(
        None, description="nearest reachable point (x_mm, y_mm[, theta_deg]) when known"
    )


class Page(BaseModel, Generic[ItemT]):
    items: list[ItemT]
    total: int
    offset: int
    limit: int
