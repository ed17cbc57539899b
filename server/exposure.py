"""No way in from a web page: the Host and Origin checks of the API and the 3D console.

A page the operator has open in the rig PC's browser can send requests to 127.0.0.1 (a
plain HTML form needs no CORS), and by DNS rebinding it can even read the answers. So:

- a request whose ``Host`` header names neither a bind address of the console, nor (bound
  to loopback or to every interface) a loopback name, nor (bound beyond loopback) one of
  ``lan_hostnames``, is refused, reads included (DNS rebinding);
- a request that changes something (any method but GET, HEAD, OPTIONS) whose ``Origin``,
  or without one its ``Referer``, is not the console's own (the request's own origin, the
  API's or the 3D console's at a name above, or one of ``cors_origins``) is refused;
  requests without either header (curl, scripts) pass: the token policy governs them;
- the 3D console's websocket handshake is refused on the same terms: a browser always
  sends ``Origin`` there, so a foreign one means a foreign page.

``POST /api/v1/estop`` is exempt from both: anyone must be able to stop the rig.
"""

from __future__ import annotations

import ipaddress
import json
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlsplit

from server.settings import Settings, is_loopback_host

LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")
ALL_INTERFACES = ("0.0.0.0", "::", "")
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
DEFAULT_PORTS = {"http": 80, "https": 443, "ws": 80, "wss": 443}


def _hostname(host_header: str) -> str:
    """The name of a Host header without its port, lower case ("[::1]:80" -> "::1")."""
    host = host_header.strip().lower()
    if host.startswith("["):
        return host[1:].partition("]")[0]
    if host.count(":") == 1:
        return host.partition(":")[0]
    return host


def origin_of(url: str) -> str | None:
    """``scheme://host[:port]`` of a URL, default ports left out; None when it has none."""
    try:
        parts = urlsplit(url.strip())
        port = parts.port
    except ValueError:
        return None
    if not parts.scheme or not parts.hostname:
        return None
    scheme = parts.scheme.lower()
    host = parts.hostname.lower()
    host = f"[{host}]" if ":" in host else host
    suffix = "" if port is None or port == DEFAULT_PORTS.get(scheme) else f":{port}"
    return f"{scheme}://{host}{suffix}"


def _url_host(name: str) -> str:
    try:
        return f"[{name}]" if ipaddress.ip_address(name).version == 6 else name
    except ValueError:
        return name


@dataclass(frozen=True)
class ExposurePolicy:
    """The host names the console answers to and the origins it takes changes from."""

    hostnames: frozenset[str]
    origins: frozenset[str]

    @classmethod
    def from_settings(cls, settings: Settings) -> ExposurePolicy:
        names: set[str] = set()
        for bind in (settings.host, settings.viser_host):
            bind = bind.strip("[]").lower()
            if bind not in ALL_INTERFACES:
                names.add(bind)
            if is_loopback_host(bind) or bind in ALL_INTERFACES:
                names.update(LOOPBACK_NAMES)
            if not is_loopback_host(bind):
                names.update(n.lower() for n in settings.lan_hostnames)
        ports = {settings.port, settings.viser_port}
        origins = {origin_of(f"http://{_url_host(n)}:{p}") for n in names for p in ports}
        origins.update(origin_of(o) for o in settings.cors_origins)
        return cls(frozenset(names), frozenset(o for o in origins if o))

    def host_refusal(self, host_header: str | None) -> str | None:
        """Why a request with this Host header is refused, or None."""
        name = _hostname(host_header or "")
        if name in self.hostnames:
            return None
        allowed = ", ".join(sorted(self.hostnames))
        return (f"unknown Host {host_header!r}: the console answers to {allowed} only (set "
                "lan_hostnames to reach it by another name)")

    def origin_refusal(self, origin: str | None, referer: str | None,
                       own_origin: str) -> str | None:
        """Why a change from this Origin (or, without one, Referer) is refused, or None.
        `own_origin` is the request's own (its scheme and validated Host)."""
        if origin is None and referer is None:
            return None
        claimed = origin_of(origin) if origin is not None else origin_of(referer or "")
        if claimed is not None and (claimed == origin_of(own_origin)
                                    or claimed in self.origins):
            return None
        header = "Origin" if origin is not None else "Referer"
        shown = origin if origin is not None else referer
        return (f"a change from the foreign {header} {shown!r} is refused: only the console's "
                "own pages and cors_origins may change it")

    def handshake_refusal(self, headers: Mapping[str, str], secure: bool = False) -> str | None:
        """Why the 3D console's websocket handshake (or page) with these headers is refused."""
        host = headers.get("Host")
        refusal = self.host_refusal(host)
        if refusal is not None or headers.get("Upgrade", "").lower() != "websocket":
            return refusal
        scheme = "https" if secure else "http"
        return self.origin_refusal(headers.get("Origin"), None, f"{scheme}://{host}")


ASGIApp = Callable[[dict[str, Any], Callable[[], Awaitable[Any]],
                    Callable[[dict[str, Any]], Awaitable[None]]], Awaitable[None]]


class ExposureMiddleware:
    """Pure ASGI (no thread, no body buffering): refuses before the app sees the request."""

    def __init__(self, app: ASGIApp, policy: ExposurePolicy, open_paths: frozenset[str]) -> None:
        self.app = app
        self.policy = policy
        self.open_paths = open_paths

    async def __call__(self, scope: dict[str, Any], receive: Callable[[], Awaitable[Any]],
                       send: Callable[[dict[str, Any]], Awaitable[None]]) -> None:
        if scope["type"] == "http" and not (scope["method"] == "POST"
                                            and scope["path"] in self.open_paths):
            refusal = self._refusal(scope)
            if refusal is not None:
                await _refuse(send, *refusal)
                return
        await self.app(scope, receive, send)

    def _refusal(self, scope: dict[str, Any]) -> tuple[int, str, str] | None:
        headers = {k.decode("latin-1").lower(): v.decode("latin-1")
                   for k, v in scope["headers"]}
        host = headers.get("host")
        refusal = self.policy.host_refusal(host)
        if refusal is not None:
            return 400, "HostRefused", refusal
        if scope["method"] in SAFE_METHODS:
            return None
        refusal = self.policy.origin_refusal(headers.get("origin"), headers.get("referer"),
                                             f"{scope['scheme']}://{host}")
        return None if refusal is None else (403, "OriginRefused", refusal)


async def _refuse(send: Callable[[dict[str, Any]], Awaitable[None]], status: int, error: str,
                  detail: str) -> None:
    body = json.dumps({"detail": detail, "error": error, "nearest": None,
                       "request_id": None}).encode()  # ErrorPublic
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})
