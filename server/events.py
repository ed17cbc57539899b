"""A small thread-safe publish/subscribe bus for the live stream (SSE, WebSocket, scene).

The worker thread publishes; each subscriber has its own bounded queue, so a slow client
loses its oldest events instead of holding up the worker.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

log = logging.getLogger(__name__)

DEFAULT_QUEUE_SIZE = 1000


@dataclass(frozen=True)
class Event:
    """One message: `type` (job, sample, estop, trial) and a JSON-ready `data` dict."""

    type: str
    data: dict[str, Any]
    time_unix_s: float = field(default_factory=time.time)

    def as_dict(self) -> dict[str, Any]:
        return {"type": self.type, "time_unix_s": self.time_unix_s, **self.data}

    @cached_property
    def json_text(self) -> str:
        """`as_dict()` as JSON, made once however many streams send it."""
        return json.dumps(self.as_dict(), default=str)


class Subscription:
    """A subscriber's bounded queue; `drain()` never blocks. A deque: its append and popleft
    are atomic, and a full one drops its oldest event itself (a ``queue.Queue``, with its
    condition variables, cost the worker's thread more per event than the sample's write)."""

    def __init__(self, maxsize: int) -> None:
        self._queue: deque[Event] = deque(maxlen=maxsize)
        self.dropped = 0

    def put(self, event: Event) -> None:
        if len(self._queue) == self._queue.maxlen:
            self.dropped += 1  # for the log line; two publishers at once may miss one
        self._queue.append(event)

    def drain(self) -> list[Event]:
        events = []
        while True:
            try:
                events.append(self._queue.popleft())
            except IndexError:
                return events


class EventBus:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._subscribers: list[Subscription] = []

    def publish(self, type_: str, **data: Any) -> None:
        event = Event(type_, data)
        with self._lock:
            subscribers = list(self._subscribers)
        for subscription in subscribers:
            subscription.put(event)

    @contextmanager
    def subscribe(self, maxsize: int = DEFAULT_QUEUE_SIZE) -> Iterator[Subscription]:
        subscription = Subscription(maxsize)
        with self._lock:
            self._subscribers.append(subscription)
        try:
            yield subscription
        finally:
            with self._lock:
                self._subscribers.remove(subscription)
            if subscription.dropped:
                log.info("a stream subscriber lost %d events", subscription.dropped)
