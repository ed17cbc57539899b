"""Which reads the console answers from its read cache, and what each depends on.

The load mix polls these (docs/benchmarks.md, api_load): the health check, the trial and
job lists (any filter, page or sort), one job, one trial and its samples CSV. Lists depend
on their table; one job on its row; a trial and its CSV on its row and its samples (a
running trial's next sample, or another job's progress, moves no other's token); all on
:data:`~server.db.generations.ANY` (deletes, bulk statements). The health check depends on
the rig snapshot, the latch, the running job and the queue: what its body is made of.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Hashable

from server.api.read_cache import CacheRule
from server.app import API_PREFIX, ConsoleState
from server.db.generations import ANY, row_key, samples_key


def read_cache_rules(console: Callable[[], ConsoleState | None]) -> tuple[CacheRule, ...]:
    """The rules for the console `console()` returns (None while it starts: no caching)."""

    def store(table: str) -> Callable[[re.Match[str]], Hashable | None]:
        """The token of `table`'s list, or of the row the path names (and its samples)."""
        def token(match: re.Match[str]) -> Hashable | None:
            state = console()
            if state is None:
                return None
            row = match.groupdict().get("id")
            if row is None:
                names: tuple[str, ...] = (table, ANY)
            else:
                names = (row_key(table, int(row)), ANY)
                if table == "trials":
                    names += (samples_key(int(row)),)
            return state.db.generations.token(names)
        return token

    def health(_match: re.Match[str]) -> Hashable | None:
        state = console()
        return None if state is None else state.health_token()

    def path(pattern: str) -> re.Pattern[str]:
        return re.compile(re.escape(API_PREFIX) + pattern)

    return (
        CacheRule(path("/health"), health),
        CacheRule(path(r"/trials(?:/(?P<id>\d{1,18})(?:/samples\.csv)?)?"), store("trials")),
        CacheRule(path(r"/jobs(?:/(?P<id>\d{1,18}))?"), store("jobs")),
    )
