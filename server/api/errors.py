"""Every error the console raises on purpose becomes a clear 4xx (or 503), never a 500.

Answers share one body, :class:`~server.api.schemas.ErrorPublic`: the reason in words, the
error's class name and, for an unreachable target, the nearest reachable point. So do
Starlette's own (404 for an unknown path, 405 with the path's true ``Allow``, 400 for a
body it cannot parse) and, through :class:`InternalErrorMiddleware`, a bug's 500, which
carries a request id that the log line with the traceback names too.
"""

from __future__ import annotations

import json
import logging
import uuid
from collections.abc import Awaitable, Callable
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException
from starlette.routing import compile_path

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


def _body(detail: str, error: str, nearest: list[float] | None = None,
          request_id: str | None = None) -> dict:
    return ErrorPublic(detail=detail, error=error, nearest=nearest,
                       request_id=request_id).model_dump()


async def _console_error(_request: Request, exc: ConsoleError) -> JSONResponse:
    code = status_for(exc)
    nearest = getattr(exc, "nearest", None)
    headers = {"WWW-Authenticate": "Bearer"} if code == 401 else None
    log.info("%d %s: %s", code, type(exc).__name__, exc)
    return JSONResponse(
        _body(str(exc), type(exc).__name__, None if nearest is None else list(nearest)),
        status_code=code, headers=headers)


SHOWN_INPUT_CHARS = 60  # a refused value is quoted in the reason up to this length


def _shown(item: dict[str, Any]) -> str:
    value = item.get("input")
    if item.get("type") == "missing" or not isinstance(value, str | int | float):
        return ""
    text = repr(value)
    return f" (got {text})" if len(text) <= SHOWN_INPUT_CHARS else ""


async def _validation_error(_request: Request, exc: RequestValidationError) -> JSONResponse:
    parts = []
    for item in exc.errors():
        where = ".".join(str(p) for p in item.get("loc", ()) if p != "body")
        parts.append(f"{where}: {item.get('msg', 'invalid')}{_shown(item)}")
    return JSONResponse(_body("; ".join(parts) or "invalid request", "ValidationError"),
                        status_code=422)


def _allowed_methods(request: Request, fallback: str) -> str:
    """Every method the OpenAPI document gives this path (HEAD with GET): Starlette's own
    Allow names only the first route that matched the path (GET /estop, not its POST).
    `fallback` (Starlette's) for a path the document does not list (the docs page)."""
    methods: set[str] = set()
    for template, operations in request.app.openapi()["paths"].items():
        if compile_path(template)[0].match(request.url.path):
            methods |= {m.upper() for m in operations}
    if "GET" in methods:
        methods.add("HEAD")
    return ", ".join(sorted(methods)) or fallback


async def _http_error(request: Request, exc: HTTPException) -> JSONResponse:
    """Starlette's and FastAPI's own errors (404, 405, 400) in the console's body."""
    code = exc.status_code
    name = HTTPStatus(code).phrase.title().replace(" ", "").replace("-", "")
    detail = exc.detail if isinstance(exc.detail, str) else json.dumps(exc.detail)
    headers = dict(exc.headers or {})
    if code == 405:
        headers["Allow"] = _allowed_methods(request, headers.get("Allow", ""))
        detail = f"{request.method} is not allowed on {request.url.path}; allowed: " \
                 f"{headers['Allow']}"
    elif code == 404 and detail == "Not Found":
        detail = f"no such path: {request.url.path} (the API is under /api/v1; see /api/docs)"
    elif code == 400 and detail == "There was an error parsing the body":
        detail = ("the request body could not be parsed (nested too deeply, or a number "
                  "too long to read)")
    return JSONResponse(_body(detail, name), status_code=code, headers=headers or None)


def install_error_handlers(app: FastAPI) -> None:
    app.add_exception_handler(ConsoleError, _console_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(HTTPException, _http_error)


ASGIApp = Callable[[dict[str, Any], Callable[[], Awaitable[Any]],
                    Callable[[dict[str, Any]], Awaitable[None]]], Awaitable[None]]


class InternalErrorMiddleware:
    """Pure ASGI, outermost: an exception no handler took becomes a 500 with the
    ErrorPublic body and a request id, logged with its traceback under that id.

    It is not re-raised: behind Starlette's own 500, uvicorn would close the connection, and
    a keep-alive client's next request would fail. After the answer has started (a stream)
    only the log line is left to give.
    """

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: dict[str, Any], receive: Callable[[], Awaitable[Any]],
                       send: Callable[[dict[str, Any]], Awaitable[None]]) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def tracked(message: dict[str, Any]) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, receive, tracked)
        except Exception as exc:
            request_id = uuid.uuid4().hex[:16]
            log.error("500 (request %s) %s %s: %s: %s", request_id, scope.get("method"),
                      scope.get("path"), type(exc).__name__, exc, exc_info=exc)
            if started:
                return
            body = json.dumps(_body(
                f"internal error ({type(exc).__name__}); the console's log names it by "
                f"request id {request_id}", "InternalError", request_id=request_id)).encode()
            await send({"type": "http.response.start", "status": 500,
                        "headers": [(b"content-type", b"application/json"),
                                    (b"content-length", str(len(body)).encode()),
                                    (b"x-request-id", request_id.encode())]})
            await send({"type": "http.response.body", "body": body})
