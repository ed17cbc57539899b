"""Request dependencies as ``Annotated`` aliases: the console state and the operator.

:data:`OperatorDep` guards every request that changes something: when the settings require a
token (bound beyond loopback, or ``require_token_always``), the request must carry
``Authorization: Bearer <token>``; the token is compared in constant time. The operator name
comes from the ``X-Operator`` header (UTF-8: HTTP hands header bytes over as Latin-1, so
they are decoded again; bytes that are not UTF-8 are a 422), else the settings' default.

Both are ``async def`` on purpose: they do no I/O, and a plain ``def`` dependency would
run in AnyIO's shared thread pool, where the e-stop and the health check could queue behind
busy requests.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Header, Request

from server.app import ConsoleState
from server.errors import AuthError, HeaderError, UnavailableError

OPERATOR_MAX_BYTES = 80


async def get_console(request: Request) -> ConsoleState:
    console = getattr(request.app.state, "console", None)
    if console is None:
        raise UnavailableError("the console is still starting")
    return console


ConsoleDep = Annotated[ConsoleState, Depends(get_console)]


async def require_operator(
    console: ConsoleDep,
    authorization: Annotated[str | None, Header()] = None,
    x_operator: Annotated[str | None, Header(
        max_length=OPERATOR_MAX_BYTES,
        description="who is asking, recorded with what it makes (UTF-8, at most "
                    f"{OPERATOR_MAX_BYTES} bytes)")] = None,
) -> str:
    settings = console.settings
    if settings.token_required:
        scheme, _, given = (authorization or "").partition(" ")
        if scheme.lower() != "bearer" or not given:
            raise AuthError("this request changes the console: send Authorization: Bearer "
                            "<token>")
        if not settings.token_matches(given):
            raise AuthError("the bearer token is wrong")
    return operator_text(x_operator or "").strip() or settings.operator


def operator_text(header: str) -> str:
    """X-Operator's text as the client wrote it (UTF-8): Starlette decodes header bytes as
    Latin-1."""
    try:
        return header.encode("latin-1").decode("utf-8")
    except UnicodeError:
        raise HeaderError("X-Operator is not UTF-8 text") from None


OperatorDep = Annotated[str, Depends(require_operator)]
