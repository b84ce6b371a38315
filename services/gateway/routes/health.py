"""``GET /healthz``: which services are alive."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from sensorimotor.service import messages
from sensorimotor_services.gateway.deps import LinkDep
from sensorimotor_services.gateway.link import PSOM
from sensorimotor_services.gateway.models import Health
from sensorimotor_services.gateway.routes.common import json_response

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health,
            responses={503: {"model": Health, "description": "the PSOM server is not alive"}})
async def healthz(link: LinkDep) -> Response:
    """Which services hold their liveliness token; 200 when the PSOM server does, else 503."""
    services = link.services()
    ok = services.get(PSOM, False)
    body = {"status": "ok" if ok else "unavailable", "namespace": link.keys.namespace,
            "services": services}
    return json_response(messages.dumps(body), 200 if ok else 503)
