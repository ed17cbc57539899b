"""Datasets, models and controllers: what the console has to control with."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from pydantic import Field, model_validator

from hardware.collect import DEFAULT_TRIAL_SET, TRIAL_SETS
from server.api.schemas.common import (
    ControllerName,
    ModelKind,
    Name,
    PublicModel,
    RowId,
    Seed,
    StrictModel,
    TrainingPreset,
)

MAX_TRIAL_SAMPLES = 5_000
"""Samples per collected trial, at most (2,500 s of rig time at 2 Hz; the paper's are 586)."""
MAX_COLLECT_SAMPLES = 20_000
"""Samples per collection, at most (about 2.8 hours of rig time at 2 Hz)."""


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

    name: Name | None = None
    trial_sizes: list[Annotated[int, Field(ge=2, le=MAX_TRIAL_SAMPLES)]] = Field(
        list(TRIAL_SETS[DEFAULT_TRIAL_SET]), min_length=1, max_length=50,
        description=f"samples per trial at 2 Hz; by default {DEFAULT_TRIAL_SET}, fourteen "
                    f"trials of 500 and one of 586, which measured best (the paper's: 500, "
                    f"500, 500, 500, 586); each 2 to {MAX_TRIAL_SAMPLES}, at most "
                    f"{MAX_COLLECT_SAMPLES} in all",
    )
    seed: Seed = 0

    @model_validator(mode="after")
    def _bounded(self) -> DatasetCollect:
        total = sum(self.trial_sizes)
        if total > MAX_COLLECT_SAMPLES:
            raise ValueError(f"trial_sizes add up to {total} samples; a collection takes at "
                             f"most {MAX_COLLECT_SAMPLES}")
        return self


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

    dataset_id: RowId
    kind: ModelKind
    name: Name | None = None
    preset: TrainingPreset = "fast"
    seed: Seed = 0
    position_only: bool = Field(False, description="states x_mm, y_mm only (Exp 1)")
    activate: bool = Field(False, description="make it its kind's active model when done")


class ControllerPublic(PublicModel):
    name: ControllerName
    model_kind: ModelKind
    description: str
    active_model_id: int | None
