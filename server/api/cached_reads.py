"""Which reads the console answers from its read cache, and what each depends on.

The load mix polls these (docs/benchmarks.md, api_load): the health check, the trial and
job lists (any filter, page or sort), one job, one trial and its samples CSV. Lists and
jobs depend on their table; a trial and its CSV on the trials table and that trial's
samples (a running trial's next sample moves its token, no other trial's); all of them on
:data:`~server.db.generations.ANY` (deletes, bulk statements). The health check depends on
the rig snapshot, the latch, the running job and the queue: what its body is made of.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Hashable

from server.api.read_cache import CacheRule
from server.app import API_PREFIX, ConsoleState
from server.db.generations import ANY, samples_key


def read_cache_rules(console: Callable[[], ConsoleState | None]) -> tuple[CacheRule, ...]:
    """The rules for the console `console()` returns (None while it starts: no caching)."""

    def store(*keys: str) -> Callable[[re.Match[str]], Hashable | None]:
        def token(match: re.Match[str]) -> Hashable | None:
            state = console()
            if state is None:
                return None
            trial = match.groupdict().get("trial")
            names = keys if trial is None else (*keys, samples_key(int(trial)))
            return state.db.generations.token(names)
        return token

    def health(_match: re.Match[str]) -> Hashable | None:
        state = console()
        return None if state is None else state.health_token()

    def path(pattern: str) -> re.Pattern[str]:
        return re.compile(re.escape(API_PREFIX) + pattern)

    return (
        CacheRule(path("/health"), health),
        CacheRule(path("/trials"), store("trials", ANY)),
        CacheRule(path(r"/trials/(?P<trial>\d{1,18})(?:/samples\.csv)?"), store("trials", ANY)),
        CacheRule(path(r"/jobs(?:/\d{1,18})?"), store("jobs", ANY)),
    )
