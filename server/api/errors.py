"""Every error the console raises on purpose becomes a clear 4xx (or 503), never a 500.

Answers share one body, :class:`~server.api.schemas.ErrorPublic`: the reason in words, the
error's class name and, for an unreachable target, the nearest reachable point.
"""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from hardware.errors import (
    ConsoleError,
    DatasetError,
    DeviceConnectionError,
    DeviceError,
    DeviceTimeoutError,
    EStopLatchedError,
    ModelArtifactError,
    RigBusyError,
    SafetyLimitError,
    UnreachableTargetError,
)
from server.api.schemas import ErrorPublic
from server.errors import AuthError, ConflictError, NotFoundError, UnavailableError

log = logging.getLogger(__name__)

# First match wins: subclasses before the classes they derive from.
STATUS_BY_ERROR: tuple[tuple[type[Exception], int], ...] = (
    (NotFoundError, 404),
    (AuthError, 401),
    (ConflictError, 409),
    (RigBusyError, 409),
    (EStopLatchedError, 409),
    (UnreachableTargetError, 422),
    (SafetyLimitError, 422),
    (DatasetError, 422),
    (ModelArtifactError, 422),
    (UnavailableError, 503),
    (DeviceConnectionError, 503),
    (DeviceTimeoutError, 503),
    (DeviceError, 503),
    (ValueError, 422),
)


def status_for(error: ConsoleError) -> int:
    return next((code for cls, code in STATUS_BY_ERROR if isinstance(error, cls)), 400)


def _body(detail: str, error: str, nearest: list[float] | None = None) -> dict:
    return ErrorPublic(detail=detail, error=error, nearest=nearest).model_dump()


async def _console_error(_request: Request, exc: ConsoleError) -> JSONResponse:
    code = status_for(exc)
    nearest = getattr(exc, "nearest", None)
    headers = {"WWW-Authenticate": "Bearer"} if code == 401 else None
    log.info("%d %s: %s", code, type(exc).__name__, exc)
    return JSONResponse(
        _body(str(exc), type(exc).__name__, None if nearest is None else list(nearest)),
        status_code=code, headers=headers)


async def _validation_error(_request: Request, exc: RequestValidationError) -> JSONResponse:
    parts = []
    for item in exc.errors():
        where = ".".join(str(p) for p in item.get("loc", ()) if p != "body")
        parts.append(f"{where}: {item.get('msg', 'invalid')}")
    return JSONResponse(_body("; ".join(parts) or "invalid request", "ValidationError"),
                        status_code=422)


def install_error_handlers(app: FastAPI) -> None:
    app.add_exception_handler(ConsoleError, _console_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
