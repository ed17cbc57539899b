"""The e-stop: bypasses the queue, vents at once, cancels jobs and latches until reset.

Triggering it needs no token (anyone must be able to stop the rig); resetting it does.
"""

from __future__ import annotations

from fastapi import APIRouter

from server.api.deps import ConsoleDep, OperatorDep
from server.api.schemas import EStopPublic

router = APIRouter(prefix="/estop", tags=["e-stop"])


def _public(console: ConsoleDep, cancelled: list[int] | None = None) -> EStopPublic:
    worker = console.worker
    return EStopPublic(latched=worker.latched.is_set(), latched_at=worker.latched_at,
                       cancelled_job_ids=cancelled or [])


@router.get("", response_model=EStopPublic)
def estop_state(console: ConsoleDep) -> EStopPublic:
    return _public(console)


@router.post("", response_model=EStopPublic)
def trigger_estop(console: ConsoleDep) -> EStopPublic:
    return _public(console, console.worker.estop())


@router.post("/reset", response_model=EStopPublic)
def reset_estop(console: ConsoleDep, _operator: OperatorDep) -> EStopPublic:
    console.worker.reset_estop()
    return _public(console)
