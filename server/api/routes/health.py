"""Health and session state: connected, pressures, stage, last pose, active job."""

from __future__ import annotations

from fastapi import APIRouter

from server.api.deps import ConsoleDep
from server.api.schemas import HealthPublic

router = APIRouter(tags=["health"])


@router.get("/health", response_model=HealthPublic)
def health(console: ConsoleDep) -> HealthPublic:
    return console.health()
