"""``/v1/models``: list, describe, upload (create or replace) and delete PSOM models."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Request
from fastapi.responses import Response

from sensorimotor.service import messages
from sensorimotor_services.gateway.deps import LinkDep, ModelName, NewModelName, SettingsDep
from sensorimotor_services.gateway.examples import UPLOAD
from sensorimotor_services.gateway.guards import JsonBodyRoute
from sensorimotor_services.gateway.models import ModelInfo, ModelList, ModelPutReply, ModelUpload
from sensorimotor_services.gateway.routes.common import errors, json_response

router = APIRouter(prefix="/v1/models", tags=["models"], route_class=JsonBodyRoute)


@router.get("", response_model=ModelList, responses=errors(401, 503, 504))
async def list_models(link: LinkDep, settings: SettingsDep) -> Response:
    """The served models: name, intrinsic dimension d, embedding dimension D, grid shape,
    dimension names."""
    return json_response(await link.ask(link.keys.psom_models(), None, settings.timeout_s))


@router.get("/{name}", response_model=ModelInfo, responses=errors(401, 404, 503, 504))
async def get_model(name: ModelName, link: LinkDep, settings: SettingsDep) -> Response:
    """One model's description."""
    return json_response(await link.ask(link.keys.psom_model_get(name), None,
                                        settings.timeout_s))


@router.put("/{name}", response_model=ModelPutReply, status_code=201,
            responses={200: {"model": ModelPutReply, "description": "replaced"},
                       201: {"model": ModelPutReply, "description": "created"},
                       **errors(401, 409, 413, 415, 422, 503, 504)})
async def put_model(name: NewModelName,
                    upload: Annotated[ModelUpload, Body(openapi_examples=UPLOAD)],
                    request: Request, link: LinkDep, settings: SettingsDep) -> Response:
    """Create (201) or replace (200) a model from node positions per axis and prototypes in
    C order of the grid (last axis fastest). It survives a restart of the PSOM server. A
    built-in model's name is 409: built-ins are read-only."""
    reply = await link.ask(link.keys.psom_model_put(name), await request.body(),
                           settings.admin_timeout_s)
    created = bool(messages.loads(reply).get("created"))
    return json_response(reply, 201 if created else 200)


@router.delete("/{name}", status_code=204, responses=errors(401, 404, 409, 503, 504))
async def delete_model(name: ModelName, link: LinkDep, settings: SettingsDep) -> Response:
    """Remove an uploaded model; a built-in one is 409 (built-ins are read-only)."""
    await link.ask(link.keys.psom_model_delete(name), None, settings.admin_timeout_s)
    return Response(status_code=204)
