"""What the arm, vision and attention routes share: names in paths, error docs, the ask."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Path
from fastapi.responses import Response

from sensorimotor.service.errors import NotFoundError
from sensorimotor.service.keys import is_valid_name
from sensorimotor_services.gateway.deps import LinkDep, SettingsDep
from sensorimotor_services.gateway.models import ErrorBody
from sensorimotor_services.gateway.routes.common import json_response

_TEXT = {
    401: "missing or wrong bearer token",
    404: "unknown arm or camera, or nothing seen on that camera yet",
    413: "body over the configured limit",
    415: "the body is not sent as JSON (Content-Type: application/json)",
    422: "malformed body: wrong length, NaN/inf, a boolean or string where a number belongs, "
         "joints outside their limits, an image whose data does not match its size",
    503: "the service is not running (answered at once), still training, or overloaded",
    504: "the service did not answer within the timeout",
}


def sensor_errors(*statuses: int) -> dict[int | str, dict]:
    """OpenAPI entries for the error statuses of an arm, vision or attention route."""
    return {s: {"model": ErrorBody, "description": _TEXT[s]} for s in statuses}


def _checked(kind: str, name: str) -> str:
    if not is_valid_name(name):
        raise NotFoundError(f"no {kind} can be named {name!r}: 1-64 letters, digits, '_', '.' "
                            "or '-'", where=kind)
    return name


async def arm_name(arm: Annotated[str, Path(description="arm name", examples=["puma"])]) -> str:
    """An arm named in the path; a name no arm can have is 404."""
    return _checked("arm", arm)


async def table_camera(camera: Annotated[str, Path(description="camera name (the table "
                                                   "camera: table)", examples=["table"])]) -> str:
    """A camera named in the path; a name no camera can have is 404."""
    return _checked("camera", camera)


async def hand_camera(camera: Annotated[str, Path(description="camera name (the hand "
                                                  "camera: hand)", examples=["hand"])]) -> str:
    """A camera named in the path; a name no camera can have is 404."""
    return _checked("camera", camera)


ArmName = Annotated[str, Depends(arm_name)]
TableCamera = Annotated[str, Depends(table_camera)]
"""A camera vision watches (the docs' example is the table camera)."""
HandCamera = Annotated[str, Depends(hand_camera)]
"""A camera attention watches (the docs' example is the hand camera)."""


async def ask(link: LinkDep, settings: SettingsDep, key: str, payload: bytes | None,
              service: str, timeout: float | None = None) -> Response:
    """Query ``key`` of ``service`` over Zenoh and pass its JSON reply through."""
    return json_response(await link.ask(key, payload, timeout or settings.timeout_s,
                                        service=service))
