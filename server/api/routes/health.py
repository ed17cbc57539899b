"""Health and session state: connected, pressures, stage, last pose, active job."""

from __future__ import annotations

from fastapi import APIRouter

from server.api.deps import ConsoleDep
from server.api.schemas import HealthPublic

router = APIRouter(tags=["health"])


@router.get("/health", response_model=HealthPublic)
async def health(console: ConsoleDep) -> HealthPublic:
    """On the event loop: it reads memory only, so it never queues behind the thread pool,
    the worker or the database."""
    return console.health()
