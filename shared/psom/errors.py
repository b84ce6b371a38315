"""Errors raised by the PSOM, all under :class:`PSOMError`."""

from sensorimotor import errors
from sensorimotor.errors import InvalidInputError, SensorimotorError


class PSOMError(SensorimotorError):
    """Root of the PSOM's errors."""


class GridError(PSOMError, InvalidInputError):
    """The node grid is unusable: an axis with fewer than 2 nodes, duplicate or non-finite nodes."""


class PrototypeError(PSOMError, InvalidInputError):
    """The prototypes do not match the grid, are not finite, or the dimension names are bad."""


class QueryError(PSOMError, InvalidInputError):
    """A completion query is malformed: wrong length, bad weights, a weighted missing value."""


class NotFittedError(PSOMError, errors.NotFittedError):
    """The PSOM was used before :meth:`PSOM.fit` gave it prototypes."""


class ModelFormatError(PSOMError, InvalidInputError):
    """A saved or uploaded model document is not a valid ``sensorimotor.psom`` document."""
