"""Fixtures for the server's tests; the fakes they use live in server_fakes.py."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from server_fakes import Console, running_console


@pytest.fixture
def console_app(tmp_path: Path) -> Iterator[Console]:
    with running_console(tmp_path) as console:
        yield console


@pytest.fixture
def ready(console_app: Console) -> tuple[Console, int, int]:
    """A console with a collected dataset and an active SSM model: (console, ds, model)."""
    dataset_id = console_app.collect()
    return console_app, dataset_id, console_app.train(dataset_id)
