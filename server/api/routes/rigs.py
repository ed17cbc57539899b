"""Rigs: which rigs wrote to this store (the dashboard's rig filter offers them)."""

from __future__ import annotations

from fastapi import APIRouter

from server.api.deps import ConsoleDep
from server.api.schemas.rigs import RigPublic
from server.db.rigs import rig_counts

router = APIRouter(prefix="/rigs", tags=["rigs"])


@router.get("", response_model=list[RigPublic])
def list_rigs(console: ConsoleDep) -> list[RigPublic]:
    """Every rig with jobs or trials in the store, and the rig of the console answering."""
    with console.db.session() as s:
        counts = rig_counts(s)
    return [RigPublic(rig_id=rig, this_console=rig == console.db.rig_id, jobs=jobs,
                      trials=trials) for rig, jobs, trials in counts]
