"""The console's tables (SQLAlchemy 2, typed ``Mapped[]`` columns).

Every dataset, model and trial carries its provenance: content or model hash, seed, plant
config hash, software version and operator, so a result can be traced to what produced it.
Times are stored as UTC. Trial samples are rows of their own, written one by one as they
arrive, so a crash mid-trial keeps everything already measured. Datasets, models, jobs and
trials also carry the rig that made them (``rig_id``), so that several consoles can share
one store (docs/console.md, "Several rigs, one store").
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    DateTime,
    ForeignKey,
    Integer,
    MetaData,
    String,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship
from sqlalchemy.types import TypeDecorator

# Named constraints, so that Alembic's batch mode on SQLite can find and alter them.
NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

HASH_LENGTH = 64
RIG_ID_LENGTH = 64
# Seeds are 64-bit: SQLite's INTEGER is already, PostgreSQL's needs BIGINT (migration 0003).
SEED_TYPE = Integer().with_variant(BigInteger(), "postgresql")


class UTCDateTime(TypeDecorator[datetime]):
    """A timezone-aware UTC datetime on every backend (SQLite keeps no zone of its own)."""

    impl = DateTime
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetimes are ambiguous; pass an aware UTC time")
        return value.astimezone(UTC).replace(tzinfo=None)

    def process_result_value(self, value: datetime | None, dialect: Any) -> datetime | None:
        return None if value is None else value.replace(tzinfo=UTC)


def utc_now() -> datetime:
    return datetime.now(UTC)


def rig_column() -> Mapped[str]:
    """The rig that made the row; the store stamps it (server/db/rows.py). The server default
    only serves rows written by hand in SQL: they belong to no rig."""
    return mapped_column(String(RIG_ID_LENGTH), index=True, server_default="")


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)
    type_annotation_map = {
        datetime: UTCDateTime(),
        dict[str, Any]: JSON(),
        list[Any]: JSON(),
    }


class DatasetRow(Base):
    __tablename__ = "datasets"

    id: Mapped[int] = mapped_column(primary_key=True)
    rig_id: Mapped[str] = rig_column()
    name: Mapped[str] = mapped_column(String(120), unique=True)
    path: Mapped[str] = mapped_column(String(1000))
    source: Mapped[str] = mapped_column(String(40))
    content_hash: Mapped[str] = mapped_column(String(HASH_LENGTH))
    n_samples: Mapped[int]
    n_trials: Mapped[int]
    input_columns: Mapped[list[Any]]
    state_columns: Mapped[list[Any]]
    seed: Mapped[int | None] = mapped_column(SEED_TYPE)
    plant_config_hash: Mapped[str | None] = mapped_column(String(HASH_LENGTH))
    software_version: Mapped[str] = mapped_column(String(40))
    operator: Mapped[str] = mapped_column(String(80))
    created_at: Mapped[datetime] = mapped_column(default=utc_now)
    manifest: Mapped[dict[str, Any]]


class ModelRow(Base):
    __tablename__ = "models"

    id: Mapped[int] = mapped_column(primary_key=True)
    rig_id: Mapped[str] = rig_column()
    name: Mapped[str] = mapped_column(String(120), unique=True)
    kind: Mapped[str] = mapped_column(String(16), index=True)
    dataset_id: Mapped[int | None] = mapped_column(
        ForeignKey("datasets.id", ondelete="RESTRICT"), index=True
    )
    path: Mapped[str] = mapped_column(String(1000))
    model_hash: Mapped[str] = mapped_column(String(HASH_LENGTH))
    seed: Mapped[int] = mapped_column(SEED_TYPE)
    preset: Mapped[str] = mapped_column(String(40))
    state_columns: Mapped[list[Any]]
    metrics: Mapped[dict[str, Any]]
    manifest: Mapped[dict[str, Any]]
    is_active: Mapped[bool] = mapped_column(default=False)
    software_version: Mapped[str] = mapped_column(String(40))
    operator: Mapped[str] = mapped_column(String(80))
    created_at: Mapped[datetime] = mapped_column(default=utc_now)


class JobRow(Base):
    __tablename__ = "jobs"

    id: Mapped[int] = mapped_column(primary_key=True)
    rig_id: Mapped[str] = rig_column()
    kind: Mapped[str] = mapped_column(String(20))
    state: Mapped[str] = mapped_column(String(12), index=True)
    progress: Mapped[float] = mapped_column(default=0.0)
    message: Mapped[str] = mapped_column(String(500), default="")
    params: Mapped[dict[str, Any]]
    result: Mapped[dict[str, Any] | None]
    error: Mapped[str | None] = mapped_column(String(2000))
    operator: Mapped[str] = mapped_column(String(80))
    created_at: Mapped[datetime] = mapped_column(default=utc_now, index=True)
    started_at: Mapped[datetime | None]
    finished_at: Mapped[datetime | None]


class TrialRow(Base):
    __tablename__ = "trials"

    id: Mapped[int] = mapped_column(primary_key=True)
    rig_id: Mapped[str] = rig_column()
    job_id: Mapped[int | None] = mapped_column(
        ForeignKey("jobs.id", ondelete="SET NULL"), index=True
    )
    experiment: Mapped[str | None] = mapped_column(String(20), index=True)
    controller: Mapped[str] = mapped_column(String(16), index=True)
    model_id: Mapped[int | None] = mapped_column(
        ForeignKey("models.id", ondelete="SET NULL"), index=True
    )
    model_hash: Mapped[str | None] = mapped_column(String(HASH_LENGTH))
    status: Mapped[str] = mapped_column(String(16), index=True)
    target_x_mm: Mapped[float]
    target_y_mm: Mapped[float]
    target_theta_deg: Mapped[float | None]
    imaging_budget: Mapped[int]
    stage_offset_mm: Mapped[float]
    steps: Mapped[int]
    initial_x_mm: Mapped[float | None]
    initial_y_mm: Mapped[float | None]
    initial_theta_deg: Mapped[float | None]
    final_x_mm: Mapped[float | None]
    final_y_mm: Mapped[float | None]
    final_theta_deg: Mapped[float | None]
    position_error_mm: Mapped[float | None]
    orientation_error_deg: Mapped[float | None]
    time_to_stable_s: Mapped[float | None]
    images_used: Mapped[int | None]
    clipped_steps: Mapped[int | None]
    fault_count: Mapped[int] = mapped_column(default=0, server_default="0")
    seed: Mapped[int | None] = mapped_column(SEED_TYPE)
    plant_config_hash: Mapped[str | None] = mapped_column(String(HASH_LENGTH))
    software_version: Mapped[str] = mapped_column(String(40))
    operator: Mapped[str] = mapped_column(String(80))
    provenance: Mapped[dict[str, Any]]
    error: Mapped[str | None] = mapped_column(String(2000))
    started_at: Mapped[datetime] = mapped_column(default=utc_now, index=True)
    finished_at: Mapped[datetime | None]

    samples: Mapped[list[TrialSampleRow]] = relationship(
        back_populates="trial",
        order_by="TrialSampleRow.seq",
        cascade="all, delete-orphan",
        passive_deletes=True,
    )


class TrialSampleRow(Base):
    __tablename__ = "trial_samples"
    __table_args__ = (UniqueConstraint("trial_id", "seq"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id", ondelete="CASCADE"))
    seq: Mapped[int]
    time_s: Mapped[float]
    phase: Mapped[str] = mapped_column(String(20))
    stage_mm: Mapped[float | None]
    commanded_kpa: Mapped[list[Any]]
    measured_kpa: Mapped[list[Any] | None]
    predicted_x_mm: Mapped[float | None]
    predicted_y_mm: Mapped[float | None]
    predicted_theta_deg: Mapped[float | None]
    measured_x_mm: Mapped[float | None]
    measured_y_mm: Mapped[float | None]
    measured_theta_deg: Mapped[float | None]

    trial: Mapped[TrialRow] = relationship(back_populates="samples")
