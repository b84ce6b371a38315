"""What the routes share: the error responses of the OpenAPI docs and the JSON pass-through."""

from __future__ import annotations

from fastapi.responses import Response

from sensorimotor_services.gateway.models import ErrorBody

JSON = "application/json"


def json_response(payload: bytes, status: int = 200) -> Response:
    """The service's JSON reply as it came over Zenoh (already validated there)."""
    return Response(payload, status_code=status, media_type=JSON)


def errors(*statuses: int) -> dict[int | str, dict]:
    """OpenAPI entries for the error statuses a route can answer."""
    text = {
        401: "missing or wrong bearer token",
        404: "unknown model",
        409: "a built-in model: read-only (upload yours under another name)",
        413: "body over the configured limit",
        415: "the body is not sent as JSON (Content-Type: application/json)",
        422: "malformed body, wrong length, unknown dimension, NaN/inf, a boolean or string "
             "where a number belongs, a weighted value missing, negative or all-zero weights",
        503: "the PSOM server is not running (answered within 1 s) or overloaded",
        504: "the PSOM server did not answer within the configured timeout",
    }
    return {s: {"model": ErrorBody, "description": text[s]} for s in statuses}
