"""Errors raised by the hand model, all under :class:`HandError`."""

from sensorimotor.errors import InvalidInputError, SensorimotorError


class HandError(SensorimotorError):
    """Root of the hand model's errors."""


class ParameterShapeError(HandError, InvalidInputError):
    """A parameter array does not end in 5 (posture) or 8 (posture + placement) values."""


class ParameterValueError(HandError, InvalidInputError):
    """A parameter is not finite, or a size/range argument is unusable (e.g. scale <= 0)."""


class RendererClosedError(HandError):
    """The renderer's pybullet connection was closed; make a new :class:`HandRenderer`."""


class CameraError(HandError, InvalidInputError):
    """A :class:`~sensorimotor.hand.Camera` field is unusable (size, field of view, clipping)."""
