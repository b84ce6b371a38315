"""Errors of the PSOM server (each maps to an HTTP status through its ``code``)."""

from __future__ import annotations

from sensorimotor.service.errors import ConflictError, InvalidMessageError, NotFoundError


class UnknownModelError(NotFoundError):
    """No model of that name is served."""

    code = "unknown_model"

    def __init__(self, name: str, known: list[str]) -> None:
        super().__init__(f"no model named {name!r}; served models: {', '.join(known) or 'none'}",
                         where="model")


class ModelRejectedError(InvalidMessageError):
    """An uploaded model is degenerate, too large, or not a valid PSOM document."""

    code = "invalid_model"


class InvalidQueryError(InvalidMessageError):
    """A completion query does not fit the model: length, names, weights, missing values."""

    code = "invalid_query"


class BuiltinModelError(ConflictError):
    """A built-in model was to be replaced or deleted: built-ins are read-only (409)."""

    def __init__(self, name: str, action: str) -> None:
        super().__init__(f"{name!r} is a built-in model and cannot be {action}; other services "
                         f"depend on it. Upload yours under another name (e.g. '{name}-mine')",
                         where="model")
