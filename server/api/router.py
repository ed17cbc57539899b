"""All ``/api/v1`` routes, one module per resource.

Where each route runs: ``async def`` routes run on the event loop and so do no blocking
work at all: health, the e-stop and its state, and the stream read memory only; the CSV
import streams its body into a child process (server.dataset_import). Plain ``def`` routes
(everything that reads or writes the store, or commands the rig, like the e-stop's reset)
run in the thread pool, capped at ``api_threads`` so that they delay the loop little; none
parses or writes large files in this process. The dependencies (console, operator) are
``async`` and do no I/O.
"""

from __future__ import annotations

from fastapi import APIRouter

from server.api.deps import require_operator
from server.api.responses import document_errors
from server.api.routes import (
    controllers,
    datasets,
    estop,
    experiments,
    health,
    jobs,
    models,
    rigs,
    stream,
    summary,
    trials,
)

api_router = APIRouter()
for module in (health, estop, jobs, models, datasets, controllers, trials, summary,
               experiments, stream, rigs):
    document_errors(module.router, require_operator)
    api_router.include_router(module.router)
