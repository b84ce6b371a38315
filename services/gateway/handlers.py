"""Every error the gateway answers is an ``error`` message (schema ``error``), never a bare 500."""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import Response
from starlette.exceptions import HTTPException

from sensorimotor.service import messages
from sensorimotor.service.errors import (
    InternalServiceError,
    InvalidMessageError,
    NotFoundError,
    RemoteError,
    ServiceError,
)
from sensorimotor.service.messages import format_path
from sensorimotor_services.gateway.models import FORM_ERROR

log = logging.getLogger("sensorimotor.service.gateway")
_NO_INPUT = ("missing", "extra_forbidden", FORM_ERROR)
"""Error types whose message is clear without the input (``got ...``)."""


def error_response(error: ServiceError, headers: dict[str, str] | None = None) -> Response:
    return Response(messages.dumps(error.to_body()), status_code=error.status,
                    media_type="application/json", headers=headers)


async def on_service_error(request: Request, exc: ServiceError) -> Response:
    headers = {"WWW-Authenticate": "Bearer"} if exc.status == 401 else None
    return error_response(exc, headers)


async def on_validation_error(request: Request, exc: RequestValidationError) -> Response:
    details = []
    for e in exc.errors():
        loc = list(e.get("loc", ()))
        if loc and loc[0] in ("body", "path", "query"):
            loc = loc[1:]
        # drop the union tag pydantic puts in the path ("positional" / "named")
        loc = [p for p in loc if p not in ("positional", "named")]
        where = None if e.get("type") == "json_invalid" else format_path(loc)
        details.append({"where": where, "message": _message(e)})
    first = details[0] if details else {"where": None, "message": "invalid request"}
    return error_response(InvalidMessageError(first["message"], where=first["where"],
                                              details=details[:10]))


def _message(error: dict) -> str:
    if error.get("type") == "json_invalid":
        return f"the body is not valid JSON ({error.get('ctx', {}).get('error', 'parse error')})"
    message = str(error.get("msg", "invalid value"))
    if error.get("type") not in _NO_INPUT and "input" in error:
        given = repr(error["input"])
        message += f", got {given if len(given) <= 60 else given[:57] + '...'}"
    return message


async def on_http_error(request: Request, exc: HTTPException) -> Response:
    if exc.status_code == 404:
        error: ServiceError = NotFoundError(f"no route {request.method} {request.url.path}; "
                                            "see /docs", where="path")
    elif exc.status_code == 400:  # FastAPI could not parse the body (e.g. nested too deeply)
        error = await _why_unparsable(request, str(exc.detail))
    else:
        code = "method_not_allowed" if exc.status_code == 405 else "http_error"
        error = RemoteError(code, exc.status_code, str(exc.detail), where="path")
    return error_response(error, dict(exc.headers) if exc.headers else None)


async def _why_unparsable(request: Request, detail: str) -> InvalidMessageError:
    """The strict parser's reason (nested too deeply, a number beyond float range, ...):
    FastAPI's own is only 'There was an error parsing the body'."""
    try:
        messages.loads(await request.body())
    except InvalidMessageError as exc:
        return InvalidMessageError(f"malformed body: {exc.message}")
    return InvalidMessageError(f"malformed body: {detail}")


async def on_recursion(request: Request, exc: RecursionError) -> Response:
    return error_response(InvalidMessageError("the body is nested too deeply"))


async def on_bug(request: Request, exc: Exception) -> Response:
    log.exception("unexpected error on %s %s", request.method, request.url.path)
    return error_response(InternalServiceError(f"{type(exc).__name__}: {exc}"))


def install(app: FastAPI) -> None:
    app.add_exception_handler(ServiceError, on_service_error)
    app.add_exception_handler(RequestValidationError, on_validation_error)
    app.add_exception_handler(HTTPException, on_http_error)
    app.add_exception_handler(RecursionError, on_recursion)
    app.add_exception_handler(Exception, on_bug)
