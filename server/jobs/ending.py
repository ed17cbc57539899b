"""How a job ended, in words: the state and the reason the job row records.

A rig fault (the driver's retries exhausted, the port gone, the firmware's own latch, a
lost marker) fails the job with a reason that names the fault; an operator's cancel or
e-stop cancels it; anything else a job raises on purpose fails it with its message, and a
bug fails it as an internal error.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hardware.errors import (
    ConsoleError,
    DeviceConnectionError,
    DeviceError,
    DeviceTimeoutError,
    EStopLatchedError,
    MarkerNotFoundError,
    ProtocolError,
)
from server.errors import JobCancelledError

RIG_FAULTS = (DeviceError, DeviceTimeoutError, DeviceConnectionError, ProtocolError,
              MarkerNotFoundError)


@dataclass(frozen=True)
class JobOutcome:
    """What the job row records: succeeded, failed or cancelled, and why."""

    state: str
    message: str
    result: dict[str, Any] | None = None
    error: str | None = None

    def with_problem(self, problem: str) -> JobOutcome:
        """A safety problem after the job (e.g. zeroing failed) fails even a good job."""
        error = f"{self.error}; {problem}" if self.error else problem
        return JobOutcome("failed", f"{self.message}; {problem}", self.result, error)


def succeeded(result: dict[str, Any]) -> JobOutcome:
    return JobOutcome("succeeded", "done", result)


def ended_by(error: BaseException, *, cancelled: bool, operator_latched: bool,
             firmware_latch_reason: str) -> JobOutcome:
    """The outcome of a job that raised `error`.

    `cancelled`: the job's cancel flag was set; `operator_latched`: the console's e-stop is
    latched (an operator's stop, not a fault); `firmware_latch_reason`: the firmware's
    reason when it latched by itself (watchdog, sensor).
    """
    text = f"{type(error).__name__}: {error}"
    if isinstance(error, JobCancelledError) or (cancelled and isinstance(error, ConsoleError)):
        return JobOutcome("cancelled", str(error), error=text)
    if isinstance(error, EStopLatchedError):
        if operator_latched:
            return JobOutcome("cancelled", str(error), error=text)
        reason = f"the firmware latched by itself ({firmware_latch_reason}): {text}"
        return JobOutcome("failed", reason, error=reason)
    if isinstance(error, RIG_FAULTS):
        reason = f"a rig fault ended the job: {text}"
        return JobOutcome("failed", reason, error=reason)
    if isinstance(error, ConsoleError):
        return JobOutcome("failed", str(error), error=text)
    return JobOutcome("failed", f"internal error: {error}", error=text)
