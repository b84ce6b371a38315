"""Neural zooming: a cascade of LLM networks that zooms in on image landmarks (paper §4).

>>> from sensorimotor.zoom import ZoomCascade, ZoomConfig
>>> cascade = ZoomCascade(ZoomConfig()).fit(train_images, train_tips)   # doctest: +SKIP
>>> estimates = cascade.predict(test_images)                             # doctest: +SKIP
"""

from sensorimotor.zoom.cascade import RegressorFactory, ZoomCascade, llm_regressor
from sensorimotor.zoom.config import (
    AugmentConfig,
    FeatureConfig,
    StageConfig,
    ZoomConfig,
    paper_config,
)
from sensorimotor.zoom.errors import (
    CascadeNotFittedError,
    ImageBatchError,
    LandmarkShapeError,
    ZoomConfigError,
    ZoomError,
)
from sensorimotor.zoom.features import crop_windows, window_features

__all__ = [
    "AugmentConfig", "CascadeNotFittedError", "FeatureConfig", "ImageBatchError",
    "LandmarkShapeError", "RegressorFactory", "StageConfig", "ZoomCascade", "ZoomConfig",
    "ZoomConfigError", "ZoomError", "crop_windows", "llm_regressor", "paper_config",
    "window_features",
]
