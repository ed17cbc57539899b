"""Initial schema: datasets, models, jobs, trials, trial_samples.

Revision ID: 0001
Revises:
Create Date: 2026-12-12
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None

HASH = sa.String(length=64)


def _provenance_columns() -> list[sa.Column]:
    return [
        sa.Column("software_version", sa.String(length=40), nullable=False),
        sa.Column("operator", sa.String(length=80), nullable=False),
    ]


def _indexes(table: str, columns: list[str]) -> None:
    with op.batch_alter_table(table) as batch:
        for column in columns:
            batch.create_index(batch.f(f"ix_{table}_{column}"), [column], unique=False)


def upgrade() -> None:
    op.create_table(
        "datasets",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=120), nullable=False),
        sa.Column("path", sa.String(length=1000), nullable=False),
        sa.Column("source", sa.String(length=40), nullable=False),
        sa.Column("content_hash", HASH, nullable=False),
        sa.Column("n_samples", sa.Integer(), nullable=False),
        sa.Column("n_trials", sa.Integer(), nullable=False),
        sa.Column("input_columns", sa.JSON(), nullable=False),
        sa.Column("state_columns", sa.JSON(), nullable=False),
        sa.Column("seed", sa.Integer(), nullable=True),
        sa.Column("plant_config_hash", HASH, nullable=True),
        *_provenance_columns(),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("manifest", sa.JSON(), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_datasets")),
        sa.UniqueConstraint("name", name=op.f("uq_datasets_name")),
    )
    op.create_table(
        "jobs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("kind", sa.String(length=20), nullable=False),
        sa.Column("state", sa.String(length=12), nullable=False),
        sa.Column("progress", sa.Double(), nullable=False),
        sa.Column("message", sa.String(length=500), nullable=False),
        sa.Column("params", sa.JSON(), nullable=False),
        sa.Column("result", sa.JSON(), nullable=True),
        sa.Column("error", sa.String(length=2000), nullable=True),
        sa.Column("operator", sa.String(length=80), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("started_at", sa.DateTime(), nullable=True),
        sa.Column("finished_at", sa.DateTime(), nullable=True),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_jobs")),
    )
    _indexes("jobs", ["created_at", "state"])
    op.create_table(
        "models",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=120), nullable=False),
        sa.Column("kind", sa.String(length=16), nullable=False),
        sa.Column("dataset_id", sa.Integer(), nullable=True),
        sa.Column("path", sa.String(length=1000), nullable=False),
        sa.Column("model_hash", HASH, nullable=False),
        sa.Column("seed", sa.Integer(), nullable=False),
        sa.Column("preset", sa.String(length=40), nullable=False),
        sa.Column("state_columns", sa.JSON(), nullable=False),
        sa.Column("metrics", sa.JSON(), nullable=False),
        sa.Column("manifest", sa.JSON(), nullable=False),
        sa.Column("is_active", sa.Boolean(), nullable=False),
        *_provenance_columns(),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["dataset_id"], ["datasets.id"],
            name=op.f("fk_models_dataset_id_datasets"), ondelete="RESTRICT",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_models")),
        sa.UniqueConstraint("name", name=op.f("uq_models_name")),
    )
    _indexes("models", ["dataset_id", "kind"])
    op.create_table(
        "trials",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("job_id", sa.Integer(), nullable=True),
        sa.Column("experiment", sa.String(length=20), nullable=True),
        sa.Column("controller", sa.String(length=16), nullable=False),
        sa.Column("model_id", sa.Integer(), nullable=True),
        sa.Column("model_hash", HASH, nullable=True),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("target_x_mm", sa.Double(), nullable=False),
        sa.Column("target_y_mm", sa.Double(), nullable=False),
        sa.Column("target_theta_deg", sa.Double(), nullable=True),
        sa.Column("imaging_budget", sa.Integer(), nullable=False),
        sa.Column("stage_offset_mm", sa.Double(), nullable=False),
        sa.Column("steps", sa.Integer(), nullable=False),
        *[
            sa.Column(f"{when}_{name}", sa.Double(), nullable=True)
            for when in ("initial", "final")
            for name in ("x_mm", "y_mm", "theta_deg")
        ],
        sa.Column("position_error_mm", sa.Double(), nullable=True),
        sa.Column("orientation_error_deg", sa.Double(), nullable=True),
        sa.Column("time_to_stable_s", sa.Double(), nullable=True),
        sa.Column("images_used", sa.Integer(), nullable=True),
        sa.Column("clipped_steps", sa.Integer(), nullable=True),
        sa.Column("seed", sa.Integer(), nullable=True),
        sa.Column("plant_config_hash", HASH, nullable=True),
        *_provenance_columns(),
        sa.Column("provenance", sa.JSON(), nullable=False),
        sa.Column("error", sa.String(length=2000), nullable=True),
        sa.Column("started_at", sa.DateTime(), nullable=False),
        sa.Column("finished_at", sa.DateTime(), nullable=True),
        sa.ForeignKeyConstraint(
            ["job_id"], ["jobs.id"], name=op.f("fk_trials_job_id_jobs"), ondelete="SET NULL"
        ),
        sa.ForeignKeyConstraint(
            ["model_id"], ["models.id"],
            name=op.f("fk_trials_model_id_models"), ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_trials")),
    )
    _indexes("trials", ["controller", "experiment", "job_id", "model_id", "started_at",
                        "status"])
    op.create_table(
        "trial_samples",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("seq", sa.Integer(), nullable=False),
        sa.Column("time_s", sa.Double(), nullable=False),
        sa.Column("phase", sa.String(length=20), nullable=False),
        sa.Column("stage_mm", sa.Double(), nullable=True),
        sa.Column("commanded_kpa", sa.JSON(), nullable=False),
        sa.Column("measured_kpa", sa.JSON(), nullable=True),
        *[
            sa.Column(f"{kind}_{name}", sa.Double(), nullable=True)
            for kind in ("predicted", "measured")
            for name in ("x_mm", "y_mm", "theta_deg")
        ],
        sa.ForeignKeyConstraint(
            ["trial_id"], ["trials.id"],
            name=op.f("fk_trial_samples_trial_id_trials"), ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_trial_samples")),
        sa.UniqueConstraint("trial_id", "seq", name=op.f("uq_trial_samples_trial_id")),
    )


def downgrade() -> None:
    for table in ("trial_samples", "trials", "models", "jobs", "datasets"):
        op.drop_table(table)
