"""Controllers: which methods exist, the model kind each needs and this rig's active model."""

from __future__ import annotations

from fastapi import APIRouter

from controllers.control import METHOD_KINDS
from server.api.deps import ConsoleDep
from server.api.schemas import ControllerPublic
from server.registry import CONTROLLER_DESCRIPTIONS

router = APIRouter(prefix="/controllers", tags=["controllers"])


@router.get("", response_model=list[ControllerPublic])
def list_controllers(console: ConsoleDep) -> list[ControllerPublic]:
    registry = console.registry
    active = {m.kind: m.id for m in registry.list_models(rig=registry.rig_id) if m.is_active}
    return [ControllerPublic(name=name, model_kind=kind,
                             description=CONTROLLER_DESCRIPTIONS[name],
                             active_model_id=active.get(kind))
            for name, kind in METHOD_KINDS.items()]
