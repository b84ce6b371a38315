"""``/v1/vision``: what the vision service sees: the last objects of a camera, or of an image."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import Response

from sensorimotor.service.keys import VISION_SERVICE
from sensorimotor_services.gateway.deps import LinkDep, SettingsDep
from sensorimotor_services.gateway.guards import JsonBodyRoute
from sensorimotor_services.gateway.routes.sensors import TableCamera, ask, sensor_errors
from sensorimotor_services.gateway.sensor_models import CameraImage, VisionObjects

router = APIRouter(prefix="/v1/vision", tags=["vision"], route_class=JsonBodyRoute)


@router.get("/{camera}/objects", response_model=VisionObjects,
            responses=sensor_errors(401, 404, 503, 504))
async def latest_objects(camera: TableCamera, link: LinkDep, settings: SettingsDep) -> Response:
    """The objects of the camera's last processed frame: class, confidence, ROI, fixation
    point and position on the table (m), with the service's frame counters."""
    return await ask(link, settings, link.keys.vision_latest(camera), None, VISION_SERVICE)


@router.post("/detect", response_model=VisionObjects,
             responses=sensor_errors(401, 413, 415, 422, 503, 504))
async def detect(image: CameraImage, request: Request, link: LinkDep,
                 settings: SettingsDep) -> Response:
    """Recognise and locate the objects of one rgb8 camera image (with its intrinsics and
    pose, as the table camera publishes it)."""
    return await ask(link, settings, link.keys.vision_detect(), await request.body(),
                     VISION_SERVICE)
