"""Write generations: counters the store bumps after each commit that changed what they name,
so that a cached read can tell, in a few dictionary look-ups, that nothing it was built from
has changed since.

Keys: a table's name (``"trials"``, ``"jobs"``) for any row of it inserted or changed, and
the row's own (:func:`row_key`, ``"jobs/7"``) for that row; the samples of one trial
(:func:`samples_key`) for a sample written to it; and :data:`ANY` for
what may change rows out of the ORM's sight: any delete (the database's ``ON DELETE SET
NULL`` and ``CASCADE`` rewrite other tables) and any bulk ``UPDATE``/``INSERT``/``DELETE``
statement. A counter moves only after the commit (a read that starts after it sees the new
rows), never on a rollback.

Only this process's sessions are seen: a cache built on these counters holds for a store
that this console alone writes (the embedded SQLite file), not for a server database that
other consoles write too (settings ``read_cache``).
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Iterable
from typing import Any

from sqlalchemy import event
from sqlalchemy.orm import ORMExecuteState, Session, sessionmaker

from server.db.tables import TrialSampleRow

ANY = "*"
TOUCHED = "touched_generations"  # Session.info: the keys its uncommitted writes touch


def row_key(table: str, row_id: int) -> str:
    return f"{table}/{row_id}"


def samples_key(trial_id: int) -> str:
    return f"{row_key('trials', trial_id)}/samples"


class WriteGenerations:
    """Thread-safe counters, one per key; a key never bumped is at 0."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: Counter[str] = Counter()

    def token(self, keys: Iterable[str]) -> tuple[int, ...]:
        """The counters of `keys` now (read before the read they will validate)."""
        counts = self._counts
        return tuple(counts[k] for k in keys)

    def bump(self, keys: Iterable[str]) -> None:
        with self._lock:
            self._counts.update(keys)

    def watch(self, factory: sessionmaker) -> None:
        """Track the writes of every session `factory` makes."""
        event.listen(factory, "after_flush", _note_flush)
        event.listen(factory, "do_orm_execute", _note_bulk)
        event.listen(factory, "after_commit", self._after_commit)
        event.listen(factory, "after_soft_rollback", _forget)

    def _after_commit(self, session: Session) -> None:
        touched = session.info.pop(TOUCHED, None)
        if touched:
            self.bump(touched)


def _touched(session: Session) -> set[str]:
    return session.info.setdefault(TOUCHED, set())


def _note_flush(session: Session, _context: Any) -> None:
    touched = _touched(session)
    for row in (*session.new, *session.dirty):
        touched.add(row.__tablename__)
        if getattr(row, "id", None) is not None:  # a table keyed by `id` (all of them today)
            touched.add(row_key(row.__tablename__, row.id))
        if isinstance(row, TrialSampleRow):
            touched.add(samples_key(row.trial_id))
    if session.deleted:
        touched.add(ANY)


def _note_bulk(state: ORMExecuteState) -> None:
    if state.is_update or state.is_delete or state.is_insert:
        _touched(state.session).add(ANY)


def _forget(session: Session, _previous: Any) -> None:
    if not session.in_transaction():
        session.info.pop(TOUCHED, None)
