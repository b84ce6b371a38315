"""Errors of the service layer; each maps to one HTTP status and one error ``code``.

A :class:`ServiceError` turns itself into the body of the ``error`` schema
(:meth:`ServiceError.to_body`), which is what a service sends with ``reply_err``
and what the gateway answers over HTTP. :func:`error_from_body` turns such a body,
received from another service, back into the matching exception.
"""

from __future__ import annotations

from typing import Any

from sensorimotor.errors import InvalidInputError, SensorimotorError


class ServiceError(SensorimotorError):
    """Root of the service layer's errors: a message, a location and an HTTP status."""

    code = "service_error"
    status = 500

    def __init__(self, message: str, *, where: str | None = None,
                 details: list[dict[str, Any]] | None = None) -> None:
        super().__init__(message if where is None else f"{where}: {message}")
        self.message = message
        self.where = where
        self.details = details or []

    def to_body(self) -> dict[str, Any]:
        """The ``error`` message (schema ``error``) that describes this error."""
        error: dict[str, Any] = {"code": self.code, "status": self.status,
                                 "message": self.message, "where": self.where}
        if self.details:
            error["details"] = self.details
        return {"error": error}


class InvalidMessageError(ServiceError, InvalidInputError):
    """A message breaks its schema, is not JSON, or holds NaN/inf where a number belongs."""

    code = "invalid_request"
    status = 422


class NotFoundError(ServiceError):
    """The thing named in the request (a model, a service) does not exist."""

    code = "not_found"
    status = 404


class ConflictError(ServiceError):
    """The request is well formed but cannot be applied to the current state."""

    code = "conflict"
    status = 409


class PayloadTooLargeError(ServiceError):
    """A request body is larger than the configured limit."""

    code = "payload_too_large"
    status = 413


class ServiceUnavailableError(ServiceError):
    """No service answers on the key: it is not running or not reachable."""

    code = "service_unavailable"
    status = 503


class OverloadedError(ServiceUnavailableError):
    """The service has too many requests waiting; retry later."""

    code = "overloaded"


class NotReadyError(ServiceUnavailableError):
    """The service runs but its model is still being made (loaded or trained); retry
    shortly. Unlike a service that is not running, this one will answer soon."""

    code = "not_ready"


class ServiceTimeoutError(ServiceError):
    """The service did not answer within the timeout."""

    code = "timeout"
    status = 504


class InternalServiceError(ServiceError):
    """A bug: the service failed on a request it should have handled (the log has the traceback)."""

    code = "internal_error"
    status = 500


class ConfigError(ServiceError, InvalidInputError):
    """A service or Zenoh setting is invalid (endpoint, namespace, port...)."""

    code = "invalid_config"
    status = 500


class RemoteError(ServiceError):
    """An error reply from another service whose code this process does not know."""

    def __init__(self, code: str, status: int, message: str, *, where: str | None = None,
                 details: list[dict[str, Any]] | None = None) -> None:
        super().__init__(message, where=where, details=details)
        self.code = code
        self.status = status


_BY_CODE: dict[str, type[ServiceError]] = {
    cls.code: cls for cls in (
        InvalidMessageError, NotFoundError, ConflictError, PayloadTooLargeError,
        ServiceUnavailableError, OverloadedError, NotReadyError, ServiceTimeoutError,
        InternalServiceError,
    )
}


_BY_STATUS: dict[int, type[ServiceError]] = {
    cls.status: cls for cls in (
        InvalidMessageError, NotFoundError, ConflictError, PayloadTooLargeError,
        ServiceUnavailableError, ServiceTimeoutError, InternalServiceError,
    )
}


def error_from_body(body: Any) -> ServiceError:
    """Rebuild the exception described by an ``error`` message received from a service.

    A code this process does not know becomes the class of its status (a 404 is a
    :class:`NotFoundError` whatever its code), keeping the code and status it came with.
    """
    error = body.get("error") if isinstance(body, dict) else None
    if not isinstance(error, dict):
        return InternalServiceError(f"malformed error reply: {body!r:.200}")
    code = str(error.get("code", "service_error"))
    status = error.get("status")
    message = str(error.get("message", "unknown error"))
    where = error.get("where")
    details = error.get("details") if isinstance(error.get("details"), list) else None
    cls = _BY_CODE.get(code)
    if cls is not None and status == cls.status:
        return cls(message, where=where, details=details)
    if not isinstance(status, int) or not 400 <= status <= 599:
        status = 502
    cls = _BY_STATUS.get(status)
    if cls is None:
        return RemoteError(code, status, message, where=where, details=details)
    exc = cls(message, where=where, details=details)
    exc.code = code
    return exc
