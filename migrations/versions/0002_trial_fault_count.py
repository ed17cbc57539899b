"""Trials count the rig faults the driver recovered while they ran (``fault_count``).

The new job and trial status ``interrupted`` needs no change: statuses are free text
(jobs.state holds 12 characters, trials.status 16).

Both directions alter the table in place (SQLite 3.35+ and PostgreSQL can add and drop a
column), never by batch mode's copy-and-rename: with foreign keys on, dropping the old
trials table would cascade to every trial sample.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-14
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("trials", sa.Column("fault_count", sa.Integer(), nullable=False,
                                      server_default="0"))


def downgrade() -> None:
    op.drop_column("trials", "fault_count")
