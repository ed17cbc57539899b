"""The error answers each operation documents in the OpenAPI document, all of them
:class:`~server.api.schemas.ErrorPublic` bodies; and :func:`json_answer`, the plain reads'
way to send their documented model.

Every operation documents 400 (a foreign Host, an unparsable body), 500 and 503 (the
console is starting); the router adds 422 where an operation takes parameters or a body,
and 401 and 403 where it changes something (see :func:`document_errors`); the routes name
their own 404 and 409.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

from fastapi import APIRouter, Response
from fastapi.dependencies.models import Dependant
from fastapi.routing import APIRoute
from fastapi.utils import create_model_field
from pydantic import BaseModel

from server.api.schemas import ErrorPublic

WHY: dict[int, str] = {
    400: "the Host header is not one the console answers to (HostRefused), or the body "
         "cannot be parsed (BadRequest)",
    401: "a change without the right bearer token, where one is required (AuthError)",
    403: "a change from a foreign page: its Origin or Referer (OriginRefused)",
    404: "no row with that id, or no model to use (NotFoundError)",
    409: "the request clashes with the console's state: the e-stop is latched, the queue "
         "is full, the name is taken, the job has ended, or the row is another rig's",
    422: "invalid input: detail names the field and why",
    500: "an internal error; request_id names the server's log line of it",
    503: "the console is starting, the rig or its camera is unavailable, or this build "
         "lacks the feature",
}
ALWAYS = (400, 500, 503)


def json_answer(body: BaseModel) -> Response:
    """`body` as the JSON that FastAPI would send for it as the route's response_model, made
    in one pass: returned as a model, it is dumped, validated again against the
    response_model (in a second trip through the thread pool, for a plain route) and
    dumped once more. The route keeps its response_model for the OpenAPI document."""
    return Response(body.model_dump_json(), media_type="application/json")


def errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    """``responses=`` entries for `codes`, each an ErrorPublic with its reason."""
    return {code: {"model": ErrorPublic, "description": WHY[code]} for code in codes}


def _calls(dependant: Dependant) -> Iterator[Callable[..., Any] | None]:
    yield dependant.call
    for sub in dependant.dependencies:
        yield from _calls(sub)


def _has_inputs(dependant: Dependant) -> bool:
    if dependant.path_params or dependant.query_params or dependant.header_params \
            or dependant.cookie_params or dependant.body_params:
        return True
    return any(_has_inputs(sub) for sub in dependant.dependencies)


def document_errors(router: APIRouter, guard: Callable[..., Any]) -> None:
    """Add to every route of `router` the errors it can answer with: :data:`ALWAYS`, 422
    where it takes input (FastAPI would document its own HTTPValidationError, a body the
    console never sends) and 401 and 403 where `guard` (the operator's token check) runs."""
    for route in router.routes:
        if not isinstance(route, APIRoute):
            continue
        codes = list(ALWAYS)
        if _has_inputs(route.dependant):
            codes.append(422)
        if guard in set(_calls(route.dependant)):
            codes += [401, 403]
        for code, entry in errors(*codes).items():
            if code in route.responses:
                continue
            route.responses[code] = entry
            # What APIRoute builds from responses= at its creation, for the schema
            route.response_fields[code] = create_model_field(
                name=f"Response_{code}_{route.unique_id}", type_=ErrorPublic,
                mode="serialization")
