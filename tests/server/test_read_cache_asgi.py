"""ReadCacheMiddleware on its own (a fake app): hits while the token holds, one build for
readers that miss together, nothing kept but whole 200 answers."""

from __future__ import annotations

import asyncio
import re
from collections.abc import Coroutine
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from server.api.read_cache import CacheRule, ReadCacheMiddleware


class App:
    """Answers `status` with a body naming how many answers it built; waits for `gate`."""

    def __init__(self) -> None:
        self.built = 0
        self.status = 200
        self.gate = asyncio.Event()
        self.gate.set()

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        self.built += 1
        body = f"answer {self.built}".encode()
        await self.gate.wait()
        await send({"type": "http.response.start", "status": self.status,
                    "headers": [(b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})


def scope(path: str = "/things", query: bytes = b"", method: str = "GET") -> dict[str, Any]:
    return {"type": "http", "method": method, "path": path, "query_string": query}


async def get(cache: ReadCacheMiddleware, **kwargs: Any) -> tuple[int, bytes]:
    sent: list[dict[str, Any]] = []

    async def send(message: dict[str, Any]) -> None:
        sent.append(message)

    await cache(scope(**kwargs), None, send)
    return sent[0]["status"], b"".join(m.get("body", b"") for m in sent[1:])


def run(scenario: Coroutine[Any, Any, None]) -> None:
    """asyncio.run in a thread of its own: playwright's sync API (the browser tests, earlier in
    the same process) leaves this thread's event loop marked running."""
    with ThreadPoolExecutor(1) as pool:
        pool.submit(asyncio.run, scenario).result()


def cache_of(app: App, token: list[int]) -> ReadCacheMiddleware:
    return ReadCacheMiddleware(app, (CacheRule(re.compile("/things"), lambda _m: token[0]),))


def test_an_answer_is_kept_while_its_token_holds() -> None:
    async def scenario() -> None:
        app, token = App(), [1]
        cache = cache_of(app, token)
        assert await get(cache) == (200, b"answer 1")
        assert await get(cache) == (200, b"answer 1")
        assert await get(cache, query=b"limit=5") == (200, b"answer 2")  # its own entry
        token[0] = 2  # a write
        assert await get(cache) == (200, b"answer 3")
        assert await get(cache, path="/other") == (200, b"answer 4")  # no rule: no cache
        assert await get(cache, path="/other") == (200, b"answer 5")
        assert await get(cache, method="POST") == (200, b"answer 6")
    run(scenario())


def test_readers_that_miss_together_share_one_build() -> None:
    async def scenario() -> None:
        app, token = App(), [1]
        cache = cache_of(app, token)
        app.gate.clear()
        readers = [asyncio.create_task(get(cache)) for _ in range(5)]
        await asyncio.sleep(0.01)
        app.gate.set()
        assert await asyncio.gather(*readers) == [(200, b"answer 1")] * 5
        assert app.built == 1
    run(scenario())


def test_errors_are_not_kept() -> None:
    async def scenario() -> None:
        app, token = App(), [1]
        cache = cache_of(app, token)
        app.status = 404
        assert await get(cache) == (404, b"answer 1")
        app.status = 200
        assert await get(cache) == (200, b"answer 2")
    run(scenario())
