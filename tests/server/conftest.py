"""Fixtures for the server's tests; the fakes they use live in server_fakes.py."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
from server_fakes import Console, FakeToolkit, running_console


@pytest.fixture
def console_app(tmp_path: Path) -> Iterator[Console]:
    with running_console(tmp_path) as console:
        yield console


@pytest.fixture
def ready(console_app: Console) -> tuple[Console, int, int]:
    """A console with a collected dataset and an active SSM model: (console, ds, model)."""
    dataset_id = console_app.collect()
    return console_app, dataset_id, console_app.train(dataset_id)


@pytest.fixture
def held(tmp_path: Path) -> Iterator[Console]:
    """A console with an active model whose trials stop at step 2 until `fakes.hold` is
    set (``console.start_held()``)."""
    fakes = FakeToolkit(hold=threading.Event(), hold_at=2)
    with running_console(tmp_path, fakes=fakes, max_queued_jobs=2) as console:
        console.train(console.collect())
        fakes.hold.set()  # collection and training are done; now hold the trials
        fakes.hold = threading.Event()
        yield console
        fakes.hold.set()
