"""The e-stop: bypasses the queue, vents at once, cancels jobs and latches until reset.

Triggering it needs no token (anyone must be able to stop the rig); resetting it does.
``POST /estop`` runs on the event loop itself and waits for nothing that long work holds:
no thread pool, no database, no session lock, no queue. The worker latches, writes the VENT
line from the event loop's own thread (nothing blocks: a write lock busy this instant hands
it to the vent thread) and sets the running job's cancel flag in memory; the handler then
awaits the vent thread's confirmation (a vent that failed is a 503 naming why, and the
console stays latched).
"""

from __future__ import annotations

import asyncio

from fastapi import APIRouter

from hardware.errors import ConsoleError, DeviceTimeoutError
from server.api.deps import ConsoleDep, OperatorDep
from server.api.responses import errors
from server.api.schemas import EStopPublic
from server.errors import UnavailableError

router = APIRouter(prefix="/estop", tags=["e-stop"])

VENT_WAIT_S = 5.0  # the vent's own bound is the driver's timeout and retries


def _public(console: ConsoleDep, cancelled: list[int] | None = None) -> EStopPublic:
    latch = console.worker.latch.state()
    return EStopPublic(latched=latch.latched, latch_reason=latch.reason,
                       latched_at=latch.latched_at, cancelled_job_ids=cancelled or [])


@router.get("", response_model=EStopPublic)
async def estop_state(console: ConsoleDep) -> EStopPublic:
    return _public(console)


@router.post("", response_model=EStopPublic)
async def trigger_estop(console: ConsoleDep) -> EStopPublic:
    stop = console.worker.estop()
    try:
        await asyncio.wait_for(asyncio.wrap_future(stop.vented), VENT_WAIT_S)
    except TimeoutError as e:
        raise DeviceTimeoutError(f"the e-stop is latched here, but the rig did not confirm "
                                 f"the vent within {VENT_WAIT_S:.0f} s") from e
    except ConsoleError as e:
        raise UnavailableError(f"the e-stop is latched here, but the vent failed: "
                               f"{type(e).__name__}: {e}") from e
    return _public(console, stop.cancelled_job_ids)


@router.post("/reset", response_model=EStopPublic, responses=errors(409))
def reset_estop(console: ConsoleDep, _operator: OperatorDep) -> EStopPublic:
    """Commands the rig (RESET), so it runs in the thread pool, not on the event loop."""
    console.worker.reset_estop()
    return _public(console)
