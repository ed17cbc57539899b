"""Alembic migrations up and down on an empty and on a populated database; SQLite pragmas."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
from alembic import command
from alembic.config import Config
from sqlalchemy import inspect, text

from server.db import migrate
from server.db.engine import Database
from server.db.tables import Base, utc_now

TABLES = {"datasets", "models", "jobs", "trials", "trial_samples"}
REPO = Path(__file__).resolve().parents[2]


def tables(db: Database) -> set[str]:
    return set(inspect(db.engine).get_table_names()) - {"alembic_version"}


@pytest.fixture
def db(tmp_path: Path):
    database = Database.from_url(f"sqlite:///{tmp_path / 'store' / 'console.db'}", rig_id="rig-a")
    yield database
    database.dispose()


def populate(db: Database) -> None:
    with db.session() as s:
        s.execute(text(
            "INSERT INTO datasets (id, name, path, source, content_hash, n_samples, n_trials,"
            " input_columns, state_columns, software_version, operator, created_at, manifest)"
            " VALUES (1, 'd', '/tmp/d', 'collected', :h, 10, 1, '[]', '[]', '0', 'op', :t,"
            " '{}')"), {"h": "a" * 64, "t": utc_now().replace(tzinfo=None)})
        s.execute(text(
            "INSERT INTO jobs (id, kind, state, progress, message, params, operator, created_at)"
            " VALUES (1, 'trial', 'succeeded', 1.0, 'done', '{}', 'op', :t)"),
            {"t": utc_now().replace(tzinfo=None)})
        s.execute(text(
            "INSERT INTO trials (id, job_id, controller, status, target_x_mm, target_y_mm,"
            " imaging_budget, stage_offset_mm, steps, software_version, operator, provenance,"
            " started_at) VALUES (1, 1, 'ssm', 'succeeded', 60, 0, 0, 0, 5, '0', 'op', '{}',"
            " :t)"), {"t": utc_now().replace(tzinfo=None)})
        s.execute(text(
            "INSERT INTO trial_samples (trial_id, seq, time_s, phase, commanded_kpa)"
            " VALUES (1, 0, 0.0, 'execute', '[1, 2]')"))


def test_upgrade_and_downgrade_an_empty_database(db):
    assert migrate.current_revision(db.engine) is None
    migrate.upgrade(db.engine, rig_id="rig-a")
    assert migrate.current_revision(db.engine) == migrate.head_revision()
    assert tables(db) == TABLES
    migrate.downgrade(db.engine, "base")
    assert tables(db) == set() and migrate.current_revision(db.engine) is None
    migrate.upgrade(db.engine, rig_id="rig-a")
    assert tables(db) == TABLES


def test_upgrade_and_downgrade_a_populated_database(db):
    migrate.upgrade(db.engine, rig_id="rig-a")
    populate(db)
    migrate.upgrade(db.engine, rig_id="rig-a")  # at head already: a no-op that keeps the rows
    with db.session() as s:
        assert s.execute(text("SELECT count(*) FROM trial_samples")).scalar() == 1
    migrate.downgrade(db.engine, "base")
    assert tables(db) == set()
    migrate.upgrade(db.engine, rig_id="rig-a")
    populate(db)
    with db.session() as s:
        assert s.execute(text("SELECT count(*) FROM trials")).scalar() == 1


def test_0002_gives_existing_trials_a_zero_fault_count_and_keeps_their_samples(db):
    migrate.upgrade(db.engine, "0001", rig_id="rig-a")
    populate(db)
    migrate.upgrade(db.engine, "0002", rig_id="rig-a")
    with db.session() as s:
        assert s.execute(text("SELECT fault_count FROM trials")).scalar() == 0
        assert s.execute(text("SELECT count(*) FROM trial_samples")).scalar() == 1
    migrate.downgrade(db.engine, "0001")
    columns = {c["name"] for c in inspect(db.engine).get_columns("trials")}
    assert "fault_count" not in columns
    with db.session() as s:
        assert s.execute(text("SELECT count(*) FROM trial_samples")).scalar() == 1


def test_the_migrated_schema_matches_the_tables(db):
    migrate.upgrade(db.engine, rig_id="rig-a")
    from alembic.autogenerate import compare_metadata
    from alembic.runtime.migration import MigrationContext

    with db.engine.connect() as connection:
        context = MigrationContext.configure(connection, opts={"compare_type": True})
        assert compare_metadata(context, Base.metadata) == []


def test_sqlite_runs_wal_with_foreign_keys_and_a_busy_timeout(db):
    migrate.upgrade(db.engine, rig_id="rig-a")
    with db.engine.connect() as connection:
        assert connection.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert connection.execute(text("PRAGMA foreign_keys")).scalar() == 1
        assert connection.execute(text("PRAGMA busy_timeout")).scalar() == 5000
    populate(db)
    with pytest.raises(Exception, match="FOREIGN KEY"), db.session() as s:
        s.execute(text("INSERT INTO trial_samples (trial_id, seq, time_s, phase, commanded_kpa)"
                       " VALUES (99, 0, 0.0, 'execute', '[]')"))
    with db.session() as s:  # deleting a trial takes its samples with it
        s.execute(text("DELETE FROM trials WHERE id = 1"))
        assert s.execute(text("SELECT count(*) FROM trial_samples")).scalar() == 0


def test_in_app_migrations_leave_the_loggers_alone(db):
    uvicorn_log = logging.getLogger("uvicorn.error")
    uvicorn_log.disabled = False
    migrate.upgrade(db.engine, rig_id="rig-a")
    assert not uvicorn_log.disabled


def test_the_alembic_command_line_config_works(tmp_path):
    config = Config(str(REPO / "alembic.ini"))
    url = f"sqlite:///{tmp_path / 'cli.db'}"
    config.set_main_option("sqlalchemy.url", url)
    command.upgrade(config, "head")
    db = Database.from_url(url, rig_id="rig-a")
    try:
        assert tables(db) == TABLES
        command.downgrade(config, "base")
        assert tables(db) == set()
    finally:
        db.dispose()
    assert not logging.getLogger("uvicorn.error").disabled
