"""Errors raised by the hand-posture estimator, all under :class:`PostureError`."""

from sensorimotor.errors import InvalidInputError, NotFittedError, SensorimotorError


class PostureError(SensorimotorError):
    """Root of the hand-posture package's errors."""


class ObservationShapeError(PostureError, InvalidInputError):
    """Observed fingertips are not (B, 4, 2) or (B, 8) pixel positions, or not finite."""


class EstimatorConfigError(PostureError, InvalidInputError):
    """An estimator option is unusable (unknown remedy, n_starts < 1, an empty ensemble)."""


class EstimatorNotFittedError(PostureError, NotFittedError):
    """The estimator was asked for a posture before :meth:`fit` built its PSOMs."""
