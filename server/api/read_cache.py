"""Answers to repeated reads from memory, as long as nothing they were built from changed.

Forty clients polling the same few lists, a recent trial and its CSV ask the same questions
many times between two writes; building each answer again (queries, ORM rows, validation,
JSON) cost a few milliseconds of the one core the console's Python gets. Each rule names
the GET paths it serves and a token: what the answer depends on, read before the answer is
built (the store's write generations, server/db/generations.py; the rig snapshot's
version). A stored 200 answer (status, headers, body, byte for byte) is sent again while
its path and query are asked and the token is unchanged; any write that could change it
moves the token first, so a cached answer is never staler than a fresh read started at the
same moment. Readers that miss while the same answer (same path, query and token) is being
built wait for it instead of building it again: after a running trial's next sample, the
forty readers of its CSV make one answer, not several. Pure ASGI, outside the admission
limit: a hit costs a dictionary look-up and no thread. Everything else (other methods and
paths, errors, a miss) goes to the app.
"""

from __future__ import annotations

import asyncio
import re
from collections import OrderedDict
from collections.abc import Awaitable, Callable, Hashable
from dataclasses import dataclass
from typing import Any

ASGIApp = Callable[[dict[str, Any], Callable[[], Awaitable[Any]],
                    Callable[[dict[str, Any]], Awaitable[None]]], Awaitable[None]]
Token = Callable[[re.Match[str]], Hashable | None]
"""What an answer for this path depends on now; None: the console cannot say (no caching)."""

MAX_ENTRIES = 256  # distinct path + query answers kept (least recently used go first)
MAX_BODY_BYTES = 1 << 20  # larger answers are not kept


@dataclass(frozen=True)
class CacheRule:
    """GET paths matching `pattern` (the whole path) are cached under `token`."""

    pattern: re.Pattern[str]
    token: Token


@dataclass(frozen=True)
class _Entry:
    token: Hashable
    start: dict[str, Any]
    body: dict[str, Any]


class ReadCacheMiddleware:
    """Serves repeated GETs that `rules` name from memory while their token holds."""

    def __init__(self, app: ASGIApp, rules: tuple[CacheRule, ...],
                 max_entries: int = MAX_ENTRIES) -> None:
        self.app = app
        self.rules = rules
        self.max_entries = max_entries
        self._entries: OrderedDict[tuple[str, bytes], _Entry] = OrderedDict()
        self._building: dict[tuple[str, bytes], tuple[Hashable, asyncio.Future[_Entry | None]]] \
            = {}

    async def __call__(self, scope: dict[str, Any], receive: Callable[[], Awaitable[Any]],
                       send: Callable[[dict[str, Any]], Awaitable[None]]) -> None:
        token = self._token(scope) if scope["type"] == "http" and scope["method"] == "GET" \
            else None
        if token is None:
            await self.app(scope, receive, send)
            return
        key = (scope["path"], scope.get("query_string", b""))
        entry = self._entries.get(key)
        if entry is not None and entry.token == token:
            self._entries.move_to_end(key)
        else:
            entry = await self._built_by_another(key, token)
        if entry is None:
            await self._answer_and_keep(scope, receive, send, key, token)
            return
        # Copies: a middleware outside (CORS) adds its headers to the message it is sent
        await send({**entry.start, "headers": list(entry.start["headers"])})
        await send(dict(entry.body))

    async def _built_by_another(self, key: tuple[str, bytes], token: Hashable
                                ) -> _Entry | None:
        """The answer another request is building for `key` under `token`, once built; None
        when none is (or it was no 200): this request builds its own."""
        building = self._building.get(key)
        if building is None or building[0] != token:
            return None
        return await asyncio.shield(building[1])

    def _token(self, scope: dict[str, Any]) -> Hashable | None:
        for rule in self.rules:
            match = rule.pattern.fullmatch(scope["path"])
            if match is not None:
                return rule.token(match)
        return None

    async def _answer_and_keep(self, scope: dict[str, Any],
                               receive: Callable[[], Awaitable[Any]],
                               send: Callable[[dict[str, Any]], Awaitable[None]],
                               key: tuple[str, bytes], token: Hashable) -> None:
        start: dict[str, Any] | None = None
        chunks: list[bytes] = []
        size = 0
        built: asyncio.Future[_Entry | None] = asyncio.get_running_loop().create_future()
        self._building[key] = (token, built)

        async def keep(message: dict[str, Any]) -> None:
            nonlocal start, size
            if message["type"] == "http.response.start":
                start = None if message["status"] != 200 else {
                    **message, "headers": list(message["headers"])}  # as the app sent it
            elif message["type"] == "http.response.body" and start is not None:
                chunks.append(message.get("body", b""))
                size += len(chunks[-1])
                if not message.get("more_body", False) and size <= MAX_BODY_BYTES:
                    entry = _Entry(token, start, {"type": "http.response.body",
                                                  "body": b"".join(chunks)})
                    self._keep(key, entry)
                    built.set_result(entry)
            await send(message)

        try:
            await self.app(scope, receive, keep)
        finally:
            if not built.done():
                built.set_result(None)
            if self._building.get(key, (None, None))[1] is built:
                del self._building[key]

    def _keep(self, key: tuple[str, bytes], entry: _Entry) -> None:
        self._entries[key] = entry
        self._entries.move_to_end(key)
        while len(self._entries) > self.max_entries:
            self._entries.popitem(last=False)
