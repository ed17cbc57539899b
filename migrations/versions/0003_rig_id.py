"""Datasets, models, jobs and trials record the rig that made them (``rig_id``, indexed).

Several consoles may share one store; each then recovers, activates and bootstraps only what
its own rig made. Rows from before this migration become the upgrading console's rig's
(``config.attributes["rig_id"]``: server/db/migrate.py, or ``-x rig_id=`` / the settings on
the `alembic` command line): a single-rig store stays that rig's.

The column is added in place with a server default of '' (SQLite cannot add a NOT NULL
column without one, nor drop the default later without copying the table, which would
cascade to the trial samples, see 0002), then filled; the store always writes the rig
itself.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-17
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import context, op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None

TABLES = ("datasets", "models", "jobs", "trials")
RIG_ID_LENGTH = 64


def upgrade() -> None:
    rig = context.config.attributes.get("rig_id")
    if not rig:
        raise RuntimeError("migration 0003 needs the upgrading console's rig id "
                           "(alembic -x rig_id=NAME upgrade head)")
    for table in TABLES:
        op.add_column(table, sa.Column("rig_id", sa.String(length=RIG_ID_LENGTH),
                                       nullable=False, server_default=""))
        op.execute(sa.table(table, sa.column("rig_id")).update().values(rig_id=rig))
        op.create_index(op.f(f"ix_{table}_rig_id"), table, ["rig_id"], unique=False)


def downgrade() -> None:
    for table in TABLES:
        op.drop_index(op.f(f"ix_{table}_rig_id"), table_name=table)
        op.drop_column(table, "rig_id")
