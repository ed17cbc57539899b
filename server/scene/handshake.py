"""Host and Origin checks on the 3D console's HTTP and websocket handshakes.

viser 1.1.1 starts websockets' server in a thread of its own and passes it no ``origins=``
and no hook: its ``process_request`` is a private closure that serves the client's files.
websockets' ``serve(..., process_request=...)`` is the one place a handshake can be refused
before any message is read, so :func:`start_guarded_viser` hands viser a ``serve`` that
runs our check first and then viser's own ``process_request``. It is swapped in only while
``viser.ViserServer(...)`` starts (viser binds before its constructor returns, and binding
is the only call of ``serve``), under a lock, and put back at once; a refused handshake gets
403 with the reason. tests/server/test_exposure.py checks it still holds with each viser.
"""

from __future__ import annotations

import http
import logging
import threading
from collections.abc import Callable, Mapping
from typing import Any

import viser
import websockets.asyncio.server as ws_server

log = logging.getLogger(__name__)

HandshakeCheck = Callable[[Mapping[str, str]], str | None]

_SWAP_LOCK = threading.Lock()


def start_guarded_viser(check: HandshakeCheck, **viser_args: Any) -> viser.ViserServer:
    """``viser.ViserServer(**viser_args)`` whose every handshake passes `check` first."""
    original = ws_server.serve

    def guarded_serve(handler: Any, *args: Any, process_request: Any = None,
                      **kwargs: Any) -> Any:
        def process(connection: ws_server.ServerConnection, request: Any) -> Any:
            refusal = check(request.headers)
            if refusal is not None:
                log.warning("3D console: handshake refused: %s", refusal)
                return connection.respond(http.HTTPStatus.FORBIDDEN, f"{refusal}\n")
            return None if process_request is None else process_request(connection, request)

        return original(handler, *args, process_request=process, **kwargs)

    with _SWAP_LOCK:
        ws_server.serve = guarded_serve
        try:
            return viser.ViserServer(**viser_args)
        finally:
            ws_server.serve = original
