"""Errors of the LLM networks; each name says what went wrong."""

from __future__ import annotations

from sensorimotor import errors
from sensorimotor.errors import InvalidInputError, SensorimotorError


class LLMError(SensorimotorError):
    """Root of the errors raised by :mod:`sensorimotor.llm`."""


class ShapeMismatchError(LLMError, InvalidInputError):
    """An array has the wrong number of dimensions, rows or columns."""


class EmptyDataError(LLMError, InvalidInputError):
    """Training or query data has no rows (or too few for the requested nodes)."""


class NonFiniteInputError(LLMError, InvalidInputError):
    """An input array holds NaN or infinite values."""


class InvalidParameterError(LLMError, InvalidInputError):
    """A hyperparameter is outside its valid range."""


class NotFittedError(LLMError, errors.NotFittedError):
    """The network was used before ``fit`` (or ``load``) gave it prototypes."""


class ModelFileError(LLMError, OSError):
    """A saved model file is missing, unreadable or not an LLM model."""


class NonNumericInputError(LLMError, InvalidInputError):
    """An input array holds strings, objects or complex numbers instead of real numbers."""


class InputScaleError(LLMError, InvalidInputError):
    """Input values are so large that distances or variances would overflow; rescale them."""


class InvalidLabelError(LLMError, InvalidInputError):
    """Class labels are of a kind that cannot be sorted and compared (None, mixed types)."""
