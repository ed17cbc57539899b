"""Repository functions for datasets and models (the catalog the controllers draw on).

Names are unique across the whole store (they name the artifact folders, and several rigs
may share one artifact folder). Each dataset and model belongs to the rig that made it; a
model is active for that rig only, so each rig chooses its own active model per kind.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from server.db.rows import insert_row, rig_of, row_by_id
from server.db.tables import DatasetRow, ModelRow
from server.errors import ConflictError


def add_dataset(session: Session, **fields: Any) -> DatasetRow:
    if session.scalar(select(DatasetRow.id).where(DatasetRow.name == fields["name"])):
        raise ConflictError(f"a dataset named {fields['name']!r} exists already")
    try:
        return insert_row(session, DatasetRow(rig_id=rig_of(session), **fields))
    except IntegrityError as e:  # another console took the name since the check above
        raise ConflictError(f"dataset {fields['name']!r} clashes with a stored one: "
                            f"{e.orig}") from e


def get_dataset(session: Session, dataset_id: int) -> DatasetRow:
    return row_by_id(session, DatasetRow, dataset_id, "dataset")


def list_datasets(session: Session, rig: str | None = None) -> list[DatasetRow]:
    """Every dataset, oldest first, or those of `rig`."""
    query = select(DatasetRow).order_by(DatasetRow.id)
    if rig is not None:
        query = query.where(DatasetRow.rig_id == rig)
    return list(session.scalars(query))


def dataset_name_taken(session: Session, name: str) -> bool:
    return session.scalar(select(DatasetRow.id).where(DatasetRow.name == name)) is not None


def add_model(session: Session, **fields: Any) -> ModelRow:
    if model_name_taken(session, fields["name"]):
        raise ConflictError(f"a model named {fields['name']!r} exists already")
    try:
        return insert_row(session, ModelRow(rig_id=rig_of(session), **fields))
    except IntegrityError as e:
        raise ConflictError(f"model {fields['name']!r} clashes with a stored one: {e.orig}") from e


def model_name_taken(session: Session, name: str) -> bool:
    return session.scalar(select(ModelRow.id).where(ModelRow.name == name)) is not None


def get_model(session: Session, model_id: int) -> ModelRow:
    return row_by_id(session, ModelRow, model_id, "model")


def list_models(session: Session, kind: str | None = None,
                rig: str | None = None) -> list[ModelRow]:
    """Every model (of `kind`), oldest first, or those of `rig`."""
    query = select(ModelRow).order_by(ModelRow.id)
    if kind is not None:
        query = query.where(ModelRow.kind == kind)
    if rig is not None:
        query = query.where(ModelRow.rig_id == rig)
    return list(session.scalars(query))


def active_model(session: Session, kind: str) -> ModelRow | None:
    """This rig's active model of `kind`."""
    return session.scalar(
        select(ModelRow).where(ModelRow.kind == kind, ModelRow.is_active.is_(True),
                               ModelRow.rig_id == rig_of(session))
    )


def activate_model(session: Session, model_id: int) -> ModelRow:
    """Make `model_id` the active model of its kind for this rig (one per kind and rig); a
    model another rig made is that rig's to activate (ConflictError naming it)."""
    row = get_model(session, model_id)
    rig = rig_of(session)
    if row.rig_id != rig:
        raise ConflictError(f"model {model_id} belongs to rig {row.rig_id!r}, not to this "
                            f"console's rig {rig!r}; activate it on that rig's console (a "
                            "trial here may still name it by model_id)")
    session.execute(
        update(ModelRow).where(ModelRow.kind == row.kind, ModelRow.id != row.id,
                               ModelRow.rig_id == rig)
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
