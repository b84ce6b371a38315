"""Hand posture from fingertip locations with a PSOM (paper section 7, Fig. 10).

>>> from sensorimotor.posture import PostureEstimator, observed_tips
>>> from sensorimotor.hand import sample_params
>>> truth = sample_params(3, rng=0, placement=False)          # open fist grip roll pitch
>>> est = PostureEstimator().fit().estimate(observed_tips(truth))
>>> est.params.shape, est.tips.shape
((3, 5), (3, 4, 2))
"""

from sensorimotor.posture.errors import (
    EstimatorConfigError,
    EstimatorNotFittedError,
    ObservationShapeError,
    PostureError,
)
from sensorimotor.posture.estimate import (
    ENSEMBLE_INSETS,
    REMEDIES,
    PostureEstimate,
    PostureEstimator,
)
from sensorimotor.posture.metrics import (
    WRONG_POSTURE_MM,
    param_errors,
    reprojection_error,
    tip_error_3d,
)
from sensorimotor.posture.model import (
    DIMS,
    INSET,
    N_STARTS,
    PARAM_DIMS,
    TIP_DIMS,
    TIP_FINGERS,
    TIP_NAMES,
    embed,
    grid_nodes,
    hand_posture_psom,
    observed_tips,
    posture_box,
)

__all__ = [
    "DIMS", "ENSEMBLE_INSETS", "INSET", "N_STARTS", "PARAM_DIMS", "REMEDIES", "TIP_DIMS",
    "TIP_FINGERS", "TIP_NAMES", "WRONG_POSTURE_MM", "EstimatorConfigError",
    "EstimatorNotFittedError",
    "ObservationShapeError", "PostureError", "PostureEstimate", "PostureEstimator", "embed",
    "grid_nodes", "hand_posture_psom", "observed_tips", "param_errors", "posture_box",
    "reprojection_error", "tip_error_3d",
]
