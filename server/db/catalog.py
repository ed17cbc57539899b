"""Repository functions for datasets and models (the catalog the controllers draw on)."""

from __future__ import annotations

from typing import Any

from sqlalchemy import select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from server.db.tables import DatasetRow, ModelRow
from server.errors import ConflictError, NotFoundError


def add_dataset(session: Session, **fields: Any) -> DatasetRow:
    if session.scalar(select(DatasetRow.id).where(DatasetRow.name == fields["name"])):
        raise ConflictError(f"a dataset named {fields['name']!r} exists already")
    row = DatasetRow(**fields)
    session.add(row)
    session.flush()
    return row


def get_dataset(session: Session, dataset_id: int) -> DatasetRow:
    row = session.get(DatasetRow, dataset_id)
    if row is None:
        raise NotFoundError(f"no dataset with id {dataset_id}")
    return row


def list_datasets(session: Session) -> list[DatasetRow]:
    return list(session.scalars(select(DatasetRow).order_by(DatasetRow.id)))


def dataset_name_taken(session: Session, name: str) -> bool:
    return session.scalar(select(DatasetRow.id).where(DatasetRow.name == name)) is not None


def add_model(session: Session, **fields: Any) -> ModelRow:
    if model_name_taken(session, fields["name"]):
        raise ConflictError(f"a model named {fields['name']!r} exists already")
    row = ModelRow(**fields)
    session.add(row)
    try:
        session.flush()
    except IntegrityError as e:
        raise ConflictError(f"model {fields['name']!r} clashes with a stored one: {e.orig}") from e
    return row


def model_name_taken(session: Session, name: str) -> bool:
    return session.scalar(select(ModelRow.id).where(ModelRow.name == name)) is not None


def get_model(session: Session, model_id: int) -> ModelRow:
    row = session.get(ModelRow, model_id)
    if row is None:
        raise NotFoundError(f"no model with id {model_id}")
    return row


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
