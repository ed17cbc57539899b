"""Run the Alembic migrations from code: the app upgrades its database to head at start.

The migration scripts live in ``migrations/`` at the repository root; ``alembic.ini`` next to
it serves the `alembic` command line. From the app the connection is handed to env.py through
``config.attributes``, and env.py then leaves logging alone (``fileConfig`` would silence
uvicorn's loggers). So does the rig that rows written before rigs were recorded are given
(migration 0003): the rig of the console that upgrades.

Two consoles that start at once on one database must not both migrate it. Each runs the
migrations in one transaction that first takes the database's migration lock: on PostgreSQL
a transaction-level advisory lock (``pg_advisory_xact_lock``), on SQLite the write lock
(``BEGIN IMMEDIATE``; the second console waits for it up to the busy timeout). The second
then finds the schema at head and does nothing.
"""

from __future__ import annotations

import logging
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Connection, Engine, text

log = logging.getLogger(__name__)

MIGRATIONS_DIR = Path(__file__).resolve().parents[2] / "migrations"
# pg_advisory_xact_lock's key: one lock per database, shared by every console ("catheter").
MIGRATION_LOCK_KEY = int.from_bytes(b"catheter", "big") >> 1


def alembic_config() -> Config:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    return config


def upgrade(engine: Engine, revision: str = "head", *, rig_id: str) -> None:
    """Bring the schema up to `revision` (head by default); rows from before rigs were
    recorded become `rig_id`'s."""
    _run(engine, command.upgrade, revision, rig_id)


def downgrade(engine: Engine, revision: str) -> None:
    """Take the schema down to `revision` ("base" removes every table)."""
    _run(engine, command.downgrade, revision, None)


def current_revision(engine: Engine) -> str | None:
    with engine.connect() as connection:
        return MigrationContext.configure(connection).get_current_revision()


def head_revision() -> str | None:
    return ScriptDirectory.from_config(alembic_config()).get_current_head()


def lock_for_migrations(connection: Connection) -> None:
    """Take the database's migration lock for the rest of `connection`'s transaction."""
    if connection.dialect.name == "postgresql":
        connection.execute(text("SELECT pg_advisory_xact_lock(:key)"),
                           {"key": MIGRATION_LOCK_KEY})
    elif connection.dialect.name == "sqlite":
        # pysqlite opens transactions lazily, before DML only: begin one that holds the
        # write lock now, so the version check and the DDL happen under it.
        connection.exec_driver_sql("BEGIN IMMEDIATE")


def _run(engine: Engine, action, revision: str, rig_id: str | None) -> None:
    config = alembic_config()
    config.attributes["rig_id"] = rig_id
    with engine.begin() as connection:
        lock_for_migrations(connection)
        config.attributes["connection"] = connection
        action(config, revision)
    log.info("database at revision %s", current_revision(engine))
