"""``/v1/attention``: fingertips and hand posture: the last of a hand camera, or of an image."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import Response

from sensorimotor.service.keys import ATTENTION_SERVICE
from sensorimotor_services.gateway.deps import LinkDep, SettingsDep
from sensorimotor_services.gateway.guards import JsonBodyRoute
from sensorimotor_services.gateway.routes.sensors import HandCamera, ask, sensor_errors
from sensorimotor_services.gateway.sensor_models import CameraImage, LocateReply

router = APIRouter(prefix="/v1/attention", tags=["attention"], route_class=JsonBodyRoute)


@router.get("/{camera}/latest", response_model=LocateReply,
            responses=sensor_errors(401, 404, 503, 504))
async def latest(camera: HandCamera, link: LinkDep, settings: SettingsDep) -> Response:
    """The fingertips (zoom cascade) and posture (PSOM) of the camera's last hand image."""
    return await ask(link, settings, link.keys.attention_latest(camera), None,
                     ATTENTION_SERVICE)


@router.post("/locate", response_model=LocateReply,
             responses=sensor_errors(401, 413, 415, 422, 503, 504))
async def locate(image: CameraImage, request: Request, link: LinkDep,
                 settings: SettingsDep) -> Response:
    """Fingertips and posture of one mono8 hand image (80 x 80, as the hand camera sends)."""
    return await ask(link, settings, link.keys.attention_locate(), await request.body(),
                     ATTENTION_SERVICE)
