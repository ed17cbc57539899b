"""All ``/api/v1`` routes, one module per resource."""

from __future__ import annotations

from fastapi import APIRouter

from server.api.routes import (
    controllers,
    datasets,
    estop,
    experiments,
    health,
    jobs,
    models,
    stream,
    summary,
    trials,
)

api_router = APIRouter()
for module in (health, estop, jobs, models, datasets, controllers, trials, summary,
               experiments, stream):
    api_router.include_router(module.router)
