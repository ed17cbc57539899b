"""The console's store: SQLAlchemy 2 tables, the engine, migrations and repository functions."""

from server.db.engine import Database, create_db_engine

__all__ = ["Database", "create_db_engine"]
