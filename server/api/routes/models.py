"""Models: list, show (metrics and manifest), train as a job, activate, delete."""

from __future__ import annotations

from fastapi import APIRouter, Response, status

from server.api.deps import ConsoleDep, OperatorDep
from server.api.params import IdPath
from server.api.responses import errors
from server.api.routes.jobs import job_public
from server.api.schemas import JobPublic, ModelDetail, ModelKind, ModelPublic, ModelTrain

router = APIRouter(prefix="/models", tags=["models"])


@router.get("", response_model=list[ModelPublic])
def list_models(console: ConsoleDep, kind: ModelKind | None = None) -> list[ModelPublic]:
    return [ModelPublic.model_validate(r) for r in console.registry.list_models(kind)]


@router.get("/{model_id}", response_model=ModelDetail, responses=errors(404))
def get_model(model_id: IdPath, console: ConsoleDep) -> ModelDetail:
    return ModelDetail.model_validate(console.registry.get_model(model_id))


@router.post("/train", status_code=status.HTTP_202_ACCEPTED, response_model=JobPublic,
             responses=errors(404, 409))
def train_model(request: ModelTrain, console: ConsoleDep, operator: OperatorDep) -> JobPublic:
    """Train a model on a stored dataset as a job; the job's result names the new model."""
    return job_public(console, console.submit_train(request, operator))


@router.post("/{model_id}/activate", response_model=ModelDetail, responses=errors(404, 409))
def activate_model(model_id: IdPath, console: ConsoleDep, _operator: OperatorDep) -> ModelDetail:
    """Make it the active model of its kind (what a controller uses by default)."""
    return ModelDetail.model_validate(console.registry.activate(model_id))


@router.delete("/{model_id}", status_code=status.HTTP_204_NO_CONTENT,
               responses=errors(404, 409))
def delete_model(model_id: IdPath, console: ConsoleDep, _operator: OperatorDep) -> Response:
    """Delete the row and the artifact; refused while a queued or running job uses it."""
    console.delete_model(model_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)
