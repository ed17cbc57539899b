"""What a job function gets (:class:`JobContext`) and what the worker says it is doing
(:class:`ActiveJobState`)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from server.db.engine import Database
from server.errors import JobCancelledError
from server.guard import GuardedRig
from server.jobs.toolkit import Toolkit
from server.registry import ModelRegistry

if TYPE_CHECKING:
    from server.jobs.worker import Worker


@dataclass(frozen=True)
class ActiveJobState:
    """What the worker is doing now, for the health check, the stream and the scene."""

    job_id: int
    kind: str
    params: dict[str, Any]
    progress: float = 0.0
    message: str = "running"
    predicted_states: tuple[tuple[float, ...], ...] = ()
    cancel: threading.Event = field(default_factory=threading.Event, repr=False,
                                    compare=False)


@dataclass
class JobContext:
    """What a job function gets: its parameters, the guarded rig and the console's parts."""

    job_id: int
    params: dict[str, Any]
    operator: str
    rig: GuardedRig
    cancel: threading.Event
    worker: Worker

    @property
    def registry(self) -> ModelRegistry:
        return self.worker.registry

    @property
    def toolkit(self) -> Toolkit:
        return self.worker.toolkit

    @property
    def db(self) -> Database:
        return self.worker.db

    def progress(self, fraction: float, message: str | None = None) -> None:
        """Record progress (0..1) and publish it; raises JobCancelledError once cancelled."""
        fraction = float(min(max(fraction, 0.0), 1.0))
        self.worker.set_progress(self.job_id, fraction, message)
        if self.cancel.is_set():
            raise JobCancelledError("the job was cancelled")


JobFunction = Callable[[JobContext], dict[str, Any]]
