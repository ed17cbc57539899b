"""Repository functions for datasets and models (the catalog the controllers draw on)."""

from __future__ import annotations

from typing import Any

from sqlalchemy import select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from server.db.rows import insert_row, row_by_id
from server.db.tables import DatasetRow, ModelRow
from server.errors import ConflictError


def add_dataset(session: Session, **fields: Any) -> DatasetRow:
    if session.scalar(select(DatasetRow.id).where(DatasetRow.name == fields["name"])):
        raise ConflictError(f"a dataset named {fields['name']!r} exists already")
    return insert_row(session, DatasetRow(**fields))


def get_dataset(session: Session, dataset_id: int) -> DatasetRow:
    return row_by_id(session, DatasetRow, dataset_id, "dataset")


def list_datasets(session: Session) -> list[DatasetRow]:
    return list(session.scalars(select(DatasetRow).order_by(DatasetRow.id)))


def dataset_name_taken(session: Session, name: str) -> bool:
    return session.scalar(select(DatasetRow.id).where(DatasetRow.name == name)) is not None


def add_model(session: Session, **fields: Any) -> ModelRow:
    if model_name_taken(session, fields["name"]):
        raise ConflictError(f"a model named {fields['name']!r} exists already")
    try:
        return insert_row(session, ModelRow(**fields))
    except IntegrityError as e:
        raise ConflictError(f"model {fields['name']!r} clashes with a stored one: {e.orig}") from e


def model_name_taken(session: Session, name: str) -> bool:
    return session.scalar(select(ModelRow.id).where(ModelRow.name == name)) is not None


def get_model(session: Session, model_id: int) -> ModelRow:
    return row_by_id(session, ModelRow, model_id, "model")


def list_models(session: Session, kind: str | None = None) -> list[ModelRow]:
    query = select(ModelRow).order_by(ModelRow.id)
    if kind is not None:
        query = query.where(ModelRow.kind == kind)
    return list(session.scalars(query))


def active_model(session: Session, kind: str) -> ModelRow | None:
    return session.scalar(
        select(ModelRow).where(ModelRow.kind == kind, ModelRow.is_active.is_(True))
    )


def activate_model(session: Session, model_id: int) -> ModelRow:
    """Make `model_id` the active model of its kind (one active model per kind)."""
    row = get_model(session, model_id)
    session.execute(
        update(ModelRow).where(ModelRow.kind == row.kind, ModelRow.id != row.id)
        .values(is_active=False)
    )
    row.is_active = True
    session.flush()
    return row


def delete_model(session: Session, model_id: int) -> ModelRow:
    row = get_model(session, model_id)
    session.delete(row)
    session.flush()
    return row
