"""Errors of the vision pipeline; each name says what went wrong."""

from __future__ import annotations

from sensorimotor.errors import InvalidInputError, NotFittedError, SensorimotorError


class VisionError(SensorimotorError):
    """Root of the errors raised by :mod:`sensorimotor.vision`."""


class ImageFormatError(VisionError, InvalidInputError):
    """An image has the wrong dimensions, dtype or channel count."""


class PointsShapeError(VisionError, InvalidInputError):
    """Jet points are not a finite (P, 2) array of (x, y) pixel coordinates."""


class GaborConfigError(VisionError, InvalidInputError):
    """A Gabor bank parameter (wavelength, orientation count, scale...) is invalid."""


class ClassifierNotTrainedError(VisionError, NotFittedError):
    """The recognition pipeline was asked for labels before it was trained or loaded."""


class ImageScaleError(ImageFormatError):
    """A float frame looks like a 0..1 image where the 0..255 scale of 8-bit frames is needed."""


class PipelineConfigError(VisionError, InvalidInputError):
    """A pipeline configuration (a dict or ``config.json``) lacks a field, has an unknown one
    or holds a value of the wrong kind."""


class PipelineFileError(VisionError, OSError):
    """A saved pipeline's ``config.json`` is missing, unreadable, not JSON or not a pipeline
    configuration; the message names the file."""
