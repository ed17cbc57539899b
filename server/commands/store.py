"""The console's store and registry for a command that runs beside (or without) the server.

The commands that add something the console should list (`catheter import`) open the same
database and artifact folder the server uses (settings ``data_dir``, ``artifact_dir``,
``database_url`` and ``rig_id``, from ``CATHETER_*`` variables, ``--env-file`` or
``--data-dir``), migrated to head; what they add belongs to the console's rig.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from server.db import migrate
from server.db.engine import Database
from server.registry import ModelRegistry
from server.settings import Settings, load_settings


def add_store_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env-file", type=Path, default=None,
                        help="the console's settings file (dotenv format)")
    parser.add_argument("--data-dir", type=Path, default=None,
                        help="the console's data folder (default: its setting, data)")


def settings_from_args(args: argparse.Namespace) -> Settings:
    overrides = {} if args.data_dir is None else {"data_dir": args.data_dir}
    return load_settings(args.env_file, **overrides)


@contextmanager
def open_registry(settings: Settings) -> Iterator[ModelRegistry]:
    """The console's registry on its migrated database; disposed on the way out."""
    from server.jobs import Toolkit

    db = Database.from_url(settings.resolved_database_url, rig_id=settings.resolved_rig_id)
    try:
        migrate.upgrade(db.engine, rig_id=db.rig_id)
        toolkit = Toolkit()
        yield ModelRegistry(db, settings.resolved_artifact_dir, toolkit.load_model,
                            toolkit.save_model)
    finally:
        db.dispose()
