"""Errors of the neural-zooming cascade, all under :class:`ZoomError`."""

from sensorimotor.errors import InvalidInputError, NotFittedError, SensorimotorError


class ZoomError(SensorimotorError):
    """Root of the errors raised by :mod:`sensorimotor.zoom`."""


class ZoomConfigError(ZoomError, InvalidInputError):
    """A stage, feature or augmentation setting is unusable (the message names it)."""


class ImageBatchError(ZoomError, InvalidInputError):
    """Images are not a (n, H, W) grey batch, or do not match the cascade's image size."""


class LandmarkShapeError(ZoomError, InvalidInputError):
    """Landmark targets are not (n, 2) or (n, K, 2), or a mask does not match them."""


class CascadeNotFittedError(ZoomError, NotFittedError):
    """The cascade was asked to predict before :meth:`ZoomCascade.fit`."""
