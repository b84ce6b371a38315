"""Errors of the scene generators; each name says what went wrong."""

from __future__ import annotations

from sensorimotor.errors import InvalidInputError, SensorimotorError


class SceneError(SensorimotorError):
    """Root of the errors raised by :mod:`sensorimotor.scenes`."""


class UnknownClassError(SceneError, InvalidInputError):
    """A toy class name or id that the generator does not know."""


class SceneConfigError(SceneError, InvalidInputError):
    """A scene or camera parameter is outside its valid range."""


class PlacementFailedError(SceneError, RuntimeError):
    """No non-overlapping, fully visible arrangement was found in the allowed tries."""
