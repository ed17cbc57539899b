"""Path and query parameters several routes share, bounded to what the store can hold."""

from __future__ import annotations

from typing import Annotated

from fastapi import Path, Query

from server.api.schemas.common import DB_INT_MAX

IdPath = Annotated[int, Path(ge=1, le=DB_INT_MAX, description="the row's id (1 or more)")]
OffsetQuery = Annotated[int, Query(ge=0, le=DB_INT_MAX, description="rows to skip")]
LimitQuery = Annotated[int, Query(ge=1, le=500, description="rows per page, at most 500")]
ExperimentQuery = Annotated[str | None, Query(
    max_length=20, pattern=r"^[\w.-]*$",
    description="trials of this experiment (exp1, exp2); empty: every trial")]
