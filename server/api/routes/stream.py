"""The live stream over Server-Sent Events: rig state every interval, job and sample events.

Each event is ``event: <type>`` plus one JSON ``data:`` line. Types: ``state`` (the health
snapshot, every ``stream_interval_s``), ``job`` (queued/running/progress/finished), ``sample``
(one trial sample as it is stored), ``trial`` and ``estop``. ``max_events`` ends the stream
after that many events (for scripts and tests); otherwise it runs until the client leaves.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator

from fastapi import APIRouter, Query, Request
from fastapi.responses import StreamingResponse

from server.api.deps import ConsoleDep

router = APIRouter(tags=["stream"])

POLL_S = 0.05


def _frame(event_type: str, data_json: str) -> str:
    return f"event: {event_type}\ndata: {data_json}\n\n"


@router.get("/stream", response_class=StreamingResponse,
            responses={200: {"content": {"text/event-stream": {}}}})
async def stream(request: Request, console: ConsoleDep,
                 max_events: int | None = Query(None, ge=1)) -> StreamingResponse:
    interval_s = console.settings.stream_interval_s

    async def events() -> AsyncIterator[str]:
        sent = 0
        next_state = 0.0
        with console.bus.subscribe() as subscription:
            while max_events is None or sent < max_events:
                if await request.is_disconnected():
                    return
                now = time.monotonic()
                if now >= next_state:
                    next_state = now + interval_s
                    yield _frame("state", console.health_json())
                    sent += 1
                    continue
                pending = subscription.drain()
                if not pending:
                    await asyncio.sleep(POLL_S)
                for event in pending[: None if max_events is None else max_events - sent]:
                    yield _frame(event.type, event.json_text)
                    sent += 1

    return StreamingResponse(events(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
