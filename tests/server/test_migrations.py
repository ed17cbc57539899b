"""Alembic migrations up and down on an empty and on a populated database, on SQLite and on
PostgreSQL; two consoles migrating at once; SQLite pragmas."""

from __future__ import annotations

import logging
import subprocess
import sys
from pathlib import Path

import pytest
from alembic import command
from alembic.config import Config
from server_fakes import BOTH_STORES
from sqlalchemy import inspect, text

from server.db import migrate
from server.db.engine import Database
from server.db.tables import Base, utc_now

TABLES = {"datasets", "models", "jobs", "trials", "trial_samples"}
REPO = Path(__file__).resolve().parents[2]


def tables(db: Database) -> set[str]:
    return set(inspect(db.engine).get_table_names()) - {"alembic_version"}


def store_url(tmp_path: Path, database_url: str | None) -> str:
    return database_url or f"sqlite:///{tmp_path / 'store' / 'console.db'}"


@pytest.fixture
def db(tmp_path: Path, database_url: str | None):
    database = Database.from_url(store_url(tmp_path, database_url), rig_id="rig-a")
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


@BOTH_STORES
def test_upgrade_and_downgrade_an_empty_database(db):
    assert migrate.current_revision(db.engine) is None
    migrate.upgrade(db.engine, rig_id="rig-a")
    assert migrate.current_revision(db.engine) == migrate.head_revision()
    assert tables(db) == TABLES
    migrate.downgrade(db.engine, "base")
    assert tables(db) == set() and migrate.current_revision(db.engine) is None
    migrate.upgrade(db.engine, rig_id="rig-a")
    assert tables(db) == TABLES


@BOTH_STORES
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


@BOTH_STORES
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


@BOTH_STORES
def test_the_migrated_schema_matches_the_tables(db):
    migrate.upgrade(db.engine, rig_id="rig-a")
    from alembic.autogenerate import compare_metadata
    from alembic.runtime.migration import MigrationContext

    with db.engine.connect() as connection:
        context = MigrationContext.configure(connection, opts={"compare_type": True})
        assert compare_metadata(context, Base.metadata) == []


def test_sqlite_runs_wal_with_foreign_keys_and_a_busy_timeout(db):  # SQLite only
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


@BOTH_STORES
def test_the_alembic_command_line_config_works(tmp_path, database_url):
    config = Config(str(REPO / "alembic.ini"))
    url = database_url or f"sqlite:///{tmp_path / 'cli.db'}"
    config.set_main_option("sqlalchemy.url", url)
    config.cmd_opts = type("Options", (), {"x": ["rig_id=cli-rig"]})()
    command.upgrade(config, "0002")
    db = Database.from_url(url, rig_id="rig-a")
    try:
        populate(db)
        command.upgrade(config, "head")  # the rows so far become the -x rig's
        with db.session() as s:
            assert s.execute(text("SELECT rig_id FROM trials")).scalar() == "cli-rig"
        assert tables(db) == TABLES
        command.downgrade(config, "base")
        assert tables(db) == set()
    finally:
        db.dispose()
    assert not logging.getLogger("uvicorn.error").disabled


def rig_ids(db: Database) -> dict[str, set[str]]:
    with db.session() as s:
        return {table: set(s.scalars(text(f"SELECT rig_id FROM {table}")))
                for table in ("datasets", "jobs", "trials")}


@BOTH_STORES
def test_0003_gives_existing_rows_the_upgrading_rig_and_keeps_the_samples(db):
    migrate.upgrade(db.engine, "0002", rig_id="rig-a")
    populate(db)
    migrate.upgrade(db.engine, rig_id="rig-b")
    assert rig_ids(db) == dict.fromkeys(("datasets", "jobs", "trials"), {"rig-b"})
    with db.session() as s:  # a row written in plain SQL belongs to no rig
        s.execute(text("INSERT INTO jobs (id, kind, state, progress, message, params, operator,"
                       " created_at) VALUES (2, 'trial', 'queued', 0, '', '{}', 'op', :t)"),
                  {"t": utc_now().replace(tzinfo=None)})
        assert set(s.scalars(text("SELECT rig_id FROM jobs"))) == {"rig-b", ""}
        # 64-bit seeds on both stores (PostgreSQL's INTEGER has 32 bits)
        s.execute(text("UPDATE trials SET seed = :seed"), {"seed": 2**63 - 1})
        assert s.execute(text("SELECT seed FROM trials")).scalar() == 2**63 - 1
        s.execute(text("UPDATE trials SET seed = 1"))
    indexed = {i["name"] for i in inspect(db.engine).get_indexes("trials")}
    assert "ix_trials_rig_id" in indexed
    migrate.downgrade(db.engine, "0002")
    for table in ("datasets", "models", "jobs", "trials"):
        assert "rig_id" not in {c["name"] for c in inspect(db.engine).get_columns(table)}
    with db.session() as s:
        assert s.execute(text("SELECT count(*) FROM trial_samples")).scalar() == 1
        assert s.execute(text("SELECT count(*) FROM trials")).scalar() == 1


# One console's start-up migration, in a process of its own (Alembic's `op` and `context`
# are module globals: threads of one process cannot migrate at once). It connects, says
# "ready", waits for the go file, then migrates with Alembic's INFO lines on stdout.
CONSOLE_START = """
import logging, sys, time
from pathlib import Path
from server.db import migrate
from server.db.engine import Database
logging.basicConfig(level=logging.WARNING, stream=sys.stdout, format="%(message)s")
logging.getLogger("alembic.runtime.migration").setLevel(logging.INFO)
db = Database.from_url(sys.argv[1], rig_id=sys.argv[2])
db.engine.connect().close()
print("ready", flush=True)
go = Path(sys.argv[3])
while not go.exists():
    time.sleep(0.005)
migrate.upgrade(db.engine, rig_id=db.rig_id)
"""


@BOTH_STORES
def test_consoles_starting_at_once_migrate_the_store_once(tmp_path, database_url):
    """Three consoles' migrations start together on an empty store: one runs them, the
    others wait for its lock and find the schema at head (without the lock they fail on
    tables that exist already, or deadlock)."""
    url = store_url(tmp_path, database_url)
    go = tmp_path / "go"
    consoles = [subprocess.Popen([sys.executable, "-c", CONSOLE_START, url, f"rig-{n}", str(go)],
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                 cwd=REPO) for n in range(3)]
    try:
        for console in consoles:
            assert console.stdout.readline().strip() == "ready"
        go.touch()
        outputs = [console.communicate(timeout=120)[0] for console in consoles]
    finally:
        for console in consoles:
            console.kill()
    assert [c.returncode for c in consoles] == [0] * 3, outputs
    ran = [line for out in outputs for line in out.splitlines() if "Running upgrade" in line]
    assert len(ran) == 3, ran  # 0001, 0002, 0003: once each
    db = Database.from_url(url, rig_id="rig-a")
    try:
        assert migrate.current_revision(db.engine) == migrate.head_revision()
    finally:
        db.dispose()
