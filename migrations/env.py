"""Alembic environment: the console's tables, batch mode for SQLite.

Called two ways: from the app (server/db/migrate.py hands over an open connection in
``config.attributes["connection"]``, and the rig in ``config.attributes["rig_id"]``; logging
is left alone so uvicorn's loggers keep working) and from the `alembic` command line with
alembic.ini (which may configure logging). There the rig comes from ``-x rig_id=NAME``, else
from the console's settings (``CATHETER_RIG_ID``, default ``<host name>-<backend>``), and
the migrations take the same lock as the app's (server/db/migrate.py).
"""

from __future__ import annotations

from logging.config import fileConfig

from alembic import context

from server.db.engine import create_db_engine
from server.db.migrate import lock_for_migrations
from server.db.tables import Base

config = context.config
target_metadata = Base.metadata


def _configure(**kwargs) -> None:
    context.configure(
        target_metadata=target_metadata,
        render_as_batch=True,
        compare_type=True,
        **kwargs,
    )


def _command_line_rig() -> str:
    given = context.get_x_argument(as_dictionary=True).get("rig_id")
    if given:
        return given
    from server.settings import get_settings

    return get_settings().resolved_rig_id


def run_offline() -> None:
    _configure(url=config.get_main_option("sqlalchemy.url"), literal_binds=True)
    with context.begin_transaction():
        context.run_migrations()


def run_online() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:
        _configure(connection=connection)
        with context.begin_transaction():
            context.run_migrations()
        return
    if config.config_file_name is not None:
        fileConfig(config.config_file_name, disable_existing_loggers=False)
    engine = create_db_engine(config.get_main_option("sqlalchemy.url"))
    try:
        with engine.begin() as connection:
            lock_for_migrations(connection)
            _configure(connection=connection)
            with context.begin_transaction():
                context.run_migrations()
    finally:
        engine.dispose()


if config.attributes.get("rig_id") is None and config.attributes.get("connection") is None:
    config.attributes["rig_id"] = _command_line_rig()
if context.is_offline_mode():
    run_offline()
else:
    run_online()
