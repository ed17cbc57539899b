"""Engine and sessions: SQLite by default (WAL, foreign keys on), any SQLAlchemy URL works.

WAL lets the API read while the worker thread writes trial samples; ``busy_timeout`` makes a
writer wait for the lock instead of failing; SQLite enforces foreign keys only when asked.
A server database (PostgreSQL, shared by several consoles) checks each pooled connection
before use, so a database restart costs a reconnect, not a failed request. Every session
knows the rig it works for (server/db/rows.py: ``rig_of``).
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from sqlalchemy import Engine, create_engine, event, make_url
from sqlalchemy.orm import Session, sessionmaker
from sqlalchemy.pool import StaticPool

from server.db.generations import WriteGenerations
from server.db.rows import RIG_KEY

log = logging.getLogger(__name__)

SQLITE_BUSY_TIMEOUT_MS = 5000


def create_db_engine(url: str) -> Engine:
    """An engine for `url`; for a SQLite file the parent folder is created."""
    parsed = make_url(url)
    kwargs: dict = {}
    if parsed.get_backend_name() == "sqlite":
        kwargs["connect_args"] = {"check_same_thread": False}
        database = parsed.database or ""
        if database in ("", ":memory:"):
            kwargs["poolclass"] = StaticPool  # one shared connection, or each sees its own DB
        else:
            Path(database).parent.mkdir(parents=True, exist_ok=True)
    else:
        kwargs["pool_pre_ping"] = True
    engine = create_engine(url, **kwargs)
    if engine.dialect.name == "sqlite":
        event.listen(engine, "connect", _sqlite_pragmas)
    log.debug("database engine for %s", parsed.render_as_string(hide_password=True))
    return engine


def _sqlite_pragmas(dbapi_connection, _record) -> None:
    cursor = dbapi_connection.cursor()
    try:
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
    finally:
        cursor.close()


class Database:
    """An engine plus its session factory for the console of rig `rig_id`; `session()`
    commits on success, rolls back else. `generations` counts this process's committed
    writes (server/db/generations.py)."""

    def __init__(self, engine: Engine, *, rig_id: str) -> None:
        self.engine = engine
        self.rig_id = rig_id
        self._factory = sessionmaker(engine, expire_on_commit=False, info={RIG_KEY: rig_id})
        self.generations = WriteGenerations()
        self.generations.watch(self._factory)

    @classmethod
    def from_url(cls, url: str, *, rig_id: str) -> Database:
        return cls(create_db_engine(url), rig_id=rig_id)

    @contextmanager
    def session(self) -> Iterator[Session]:
        with self._factory() as session:
            try:
                yield session
                session.commit()
            except BaseException:
                session.rollback()
                raise

    def dispose(self) -> None:
        self.engine.dispose()
