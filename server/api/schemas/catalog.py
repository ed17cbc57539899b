"""Datasets, models and controllers: what the console has to control with."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import Field

from server.api.schemas.common import ControllerName, ModelKind, PublicModel, StrictModel


class DatasetPublic(PublicModel):
    id: int
    rig_id: str = Field(..., description="the rig whose console made it")
    name: str
    source: str
    content_hash: str
    n_samples: int
    n_trials: int
    input_columns: list[str]
    state_columns: list[str]
    seed: int | None
    plant_config_hash: str | None
    software_version: str
    operator: str
    created_at: datetime


class DatasetCollect(StrictModel):
    """Collect a dataset with the paper's random-walk protocol (section IV-B) as a job."""

    name: str | None = Field(None, min_length=1, max_length=120, pattern=r"^[\w.-]+$")
    trial_sizes: list[int] = Field(
        [500, 500, 500, 500, 586], min_length=1, max_length=50,
        description="samples per trial at 2 Hz (paper: 500, 500, 500, 500, 586)",
    )
    seed: int = Field(0, ge=0)


class ModelPublic(PublicModel):
    id: int
    rig_id: str = Field(..., description="the rig whose console made it")
    name: str
    kind: ModelKind
    dataset_id: int | None
    model_hash: str
    seed: int
    preset: str
    state_columns: list[str]
    is_active: bool
    software_version: str
    operator: str
    created_at: datetime


class ModelDetail(ModelPublic):
    metrics: dict[str, Any]
    manifest: dict[str, Any]


class ModelTrain(StrictModel):
    """Train a model of `kind` on a stored dataset as a job."""

    dataset_id: int
    kind: ModelKind
    name: str | None = Field(None, min_length=1, max_length=120, pattern=r"^[\w.-]+$")
    preset: str = Field("fast", min_length=1, max_length=40)
    seed: int = Field(0, ge=0)
    position_only: bool = Field(False, description="states x_mm, y_mm only (Exp 1)")
    activate: bool = Field(False, description="make it its kind's active model when done")


class ControllerPublic(PublicModel):
    name: ControllerName
    model_kind: ModelKind
    description: str
    active_model_id: int | None
