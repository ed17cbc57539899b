"""Request dependencies as ``Annotated`` aliases: the console state and the operator.

:data:`OperatorDep` guards every request that changes something: when the settings require a
token (bound beyond loopback, or ``require_token_always``), the request must carry
``Authorization: Bearer <token>``; the token is compared in constant time. The operator name
comes from the ``X-Operator`` header, else the settings' default.

Both are ``async def`` on purpose: they do no I/O, and a plain ``def`` dependency would
run in AnyIO's shared thread pool, where the e-stop and the health check could queue behind
busy requests.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Header, Request

from server.app import ConsoleState
from server.errors import AuthError, UnavailableError


async def get_console(request: Request) -> ConsoleState:
    console = getattr(request.app.state, "console", None)
    if console is None:
        raise UnavailableError("the console is still starting")
    return console


ConsoleDep = Annotated[ConsoleState, Depends(get_console)]


async def require_operator(
    console: ConsoleDep,
    authorization: Annotated[str | None, Header()] = None,
    x_operator: Annotated[str | None, Header(max_length=80)] = None,
) -> str:
    settings = console.settings
    if settings.token_required:
        scheme, _, given = (authorization or "").partition(" ")
        if scheme.lower() != "bearer" or not given:
            raise AuthError("this request changes the console: send Authorization: Bearer "
                            "<token>")
        if not settings.token_matches(given):
            raise AuthError("the bearer token is wrong")
    return (x_operator or "").strip() or settings.operator


OperatorDep = Annotated[str, Depends(require_operator)]
