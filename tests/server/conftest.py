"""Fixtures for the server's tests; the fakes they use live in server_fakes.py.

The console fixtures run on the store `database_url` names: SQLite by default, and on both
SQLite and a throwaway PostgreSQL cluster where a test or module asks with
``server_fakes.BOTH_STORES`` (each PostgreSQL test gets a database of its own in one
cluster per session, benchmarks/pg_cluster.py).
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
from server_fakes import Console, FakeToolkit, running_console

from benchmarks.pg_cluster import PostgresCluster, find_bindir

NO_POSTGRES = ("PostgreSQL's initdb and pg_ctl are not installed (Debian: apt-get install "
               "postgresql; .ci/run does it): the PostgreSQL half of the store's tests skips")


@pytest.fixture(scope="session")
def postgres_cluster() -> Iterator[PostgresCluster]:
    """One throwaway cluster for the whole session, stopped and removed at its end."""
    bindir = find_bindir()
    if bindir is None:
        pytest.skip(NO_POSTGRES)
    with PostgresCluster.start(bindir) as cluster:
        yield cluster


@pytest.fixture
def database_url(request: pytest.FixtureRequest) -> Iterator[str | None]:
    """None (SQLite in the console's data_dir), or the URL of a fresh PostgreSQL database
    when parametrised with "postgresql"."""
    if getattr(request, "param", "sqlite") == "sqlite":
        yield None
        return
    cluster = request.getfixturevalue("postgres_cluster")
    url = cluster.create_database()
    yield url
    cluster.drop_database(url)


@pytest.fixture
def console_app(tmp_path: Path, database_url: str | None) -> Iterator[Console]:
    with running_console(tmp_path, database_url=database_url) as console:
        yield console


@pytest.fixture
def ready(console_app: Console) -> tuple[Console, int, int]:
    """A console with a collected dataset and an active SSM model: (console, ds, model)."""
    dataset_id = console_app.collect()
    return console_app, dataset_id, console_app.train(dataset_id)


@pytest.fixture
def held(tmp_path: Path, database_url: str | None) -> Iterator[Console]:
    """A console with an active model whose trials stop at step 2 until `fakes.hold` is
    set (``console.start_held()``)."""
    fakes = FakeToolkit(hold=threading.Event(), hold_at=2)
    with running_console(tmp_path, fakes=fakes, max_queued_jobs=2,
                         database_url=database_url) as console:
        console.train(console.collect())
        fakes.hold.set()  # collection and training are done; now hold the trials
        fakes.hold = threading.Event()
        yield console
        fakes.hold.set()
