"""Datasets, models, jobs and trials record the rig that made them (``rig_id``, indexed);
seeds are 64-bit on PostgreSQL too.

Several consoles may share one store; each then recovers, activates and bootstraps only what
its own rig made. Rows from before this migration become the upgrading console's rig's
(``config.attributes["rig_id"]``: server/db/migrate.py, or ``-x rig_id=`` / the settings on
the `alembic` command line): a single-rig store stays that rig's.

The column is added in place with a server default of '' (SQLite cannot add a NOT NULL
column without one, nor drop the default later without copying the table, which would
cascade to the trial samples, see 0002), then filled; the store always writes the rig
itself.

PostgreSQL's INTEGER holds 32 bits, SQLite's 64: the seed columns become BIGINT on
PostgreSQL, so that both stores take the same seeds. (Going down fails on PostgreSQL while a
stored seed needs more than 32 bits.)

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
SEEDED = ("datasets", "models", "trials")
RIG_ID_LENGTH = 64


def _seed_type(type_: sa.types.TypeEngine) -> None:
    if op.get_context().dialect.name != "postgresql":
        return
    for table in SEEDED:
        op.alter_column(table, "seed", type_=type_)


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
    _seed_type(sa.BigInteger())


def downgrade() -> None:
    _seed_type(sa.Integer())
    for table in TABLES:
        op.drop_index(op.f(f"ix_{table}_rig_id"), table_name=table)
        op.drop_column(table, "rig_id")
