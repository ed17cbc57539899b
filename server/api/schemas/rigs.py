"""Rigs: the ``?rig=`` filter of the trial and job lists, and the rigs a store has seen."""

from __future__ import annotations

from typing import Annotated

from fastapi import Query
from pydantic import Field

from server.api.schemas.common import PublicModel
from server.db.tables import RIG_ID_LENGTH
from server.settings import RIG_ID_PATTERN

RigQuery = Annotated[str | None, Query(
    min_length=1, max_length=RIG_ID_LENGTH, pattern=RIG_ID_PATTERN,
    description="only the rows of this rig (its rig_id)")]


class RigPublic(PublicModel):
    rig_id: str
    this_console: bool = Field(..., description="the rig the answering console drives")
    jobs: int = Field(..., ge=0)
    trials: int = Field(..., ge=0)
