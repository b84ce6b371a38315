"""``/v1/models/{name}/complete`` and ``/complete-batch``: associative completion."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Request
from fastapi.responses import Response

from sensorimotor_services.gateway.deps import LinkDep, ModelName, SettingsDep
from sensorimotor_services.gateway.examples import BATCH, COMPLETE
from sensorimotor_services.gateway.guards import JsonBodyRoute
from sensorimotor_services.gateway.models import (
    BatchReply,
    BatchRequest,
    CompletionQuery,
    CompletionReply,
)
from sensorimotor_services.gateway.routes.common import errors, json_response

router = APIRouter(prefix="/v1/models", tags=["completion"], route_class=JsonBodyRoute)

_ERRORS = errors(401, 404, 413, 415, 422, 503, 504)


@router.post("/{name}/complete", response_model=CompletionReply, responses=_ERRORS)
async def complete(name: ModelName,
                   query: Annotated[CompletionQuery, Body(openapi_examples=COMPLETE)],
                   request: Request, link: LinkDep, settings: SettingsDep) -> Response:
    """Complete a partial vector: positional (``x`` with null for missing components, optional
    weights ``c``) or by name (``given`` values, optional ``weights``). The answer has every
    component (``x`` and ``values`` by name), the manifold location ``s`` and the residual."""
    return json_response(await link.ask(link.keys.psom_complete(name), await request.body(),
                                        settings.timeout_s))


@router.post("/{name}/complete-batch", response_model=BatchReply, responses=_ERRORS)
async def complete_batch(name: ModelName,
                         batch: Annotated[BatchRequest, Body(openapi_examples=BATCH)],
                         request: Request, link: LinkDep, settings: SettingsDep) -> Response:
    """Complete up to 10,000 queries (either form, mixed) in one vectorised call; the
    results come in the order of the queries."""
    return json_response(await link.ask(link.keys.psom_complete_batch(name),
                                        await request.body(), settings.batch_timeout_s))
