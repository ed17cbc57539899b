"""Admission to the event loop: at most a few ordinary requests are worked on at once.

The event loop runs every callback that is ready in turn, so the e-stop's request, once it
has arrived, waits for everything queued before it. Fifty clients reading as fast as they
are answered keep fifty requests moving at once, and a turn of the loop grows with them.
Admitting a few at a time (the rest wait, costing nothing, on a semaphore) keeps each turn
short without losing throughput: the loop and the thread pool share one GIL, so more at
once is not more done. The paths in ``exempt`` (the e-stop, the health check: both read
memory only) are never held back, nor are event streams.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable
from typing import Any

ASGIApp = Callable[[dict[str, Any], Callable[[], Awaitable[Any]],
                    Callable[[dict[str, Any]], Awaitable[None]]], Awaitable[None]]
STREAM_PATHS_SUFFIX = "/stream"
"""Long-lived event streams are admitted without a slot: they would hold one for hours."""


class AdmissionMiddleware:
    """Pure ASGI: HTTP requests beyond `limit` at once wait their turn (FIFO)."""

    def __init__(self, app: ASGIApp, limit: int, exempt: frozenset[str]) -> None:
        self.app = app
        self.limit = limit
        self.exempt = exempt
        self._slots: asyncio.Semaphore | None = None  # made on the serving loop

    async def __call__(self, scope: dict[str, Any], receive: Callable[[], Awaitable[Any]],
                       send: Callable[[dict[str, Any]], Awaitable[None]]) -> None:
        path = scope.get("path", "")
        if scope["type"] != "http" or path in self.exempt \
                or path.endswith(STREAM_PATHS_SUFFIX):
            await self.app(scope, receive, send)
            return
        if self._slots is None:
            self._slots = asyncio.Semaphore(self.limit)
        async with self._slots:
            await self.app(scope, receive, send)
