"""Neural zooming: a cascade of LLM networks that zooms in on image landmarks (paper §4).

>>> from sensorimotor.zoom import ZoomCascade, ZoomConfig
>>> cascade = ZoomCascade(ZoomConfig()).fit(train_images, train_tips)   # doctest: +SKIP
>>> estimates = cascade.predict(test_images)                             # doctest: +SKIP
"""

from sensorimotor.zoom.cascade import RegressorFactory, ZoomCascade, llm_regressor
from sensorimotor.zoom.config import (
    AugmentConfig,
    FeatureConfig,
    HogConfig,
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
from sensorimotor.zoom.features import crop_windows, window_features, window_hog
from sensorimotor.zoom.hog import hog_features

__all__ = [
    "AugmentConfig", "CascadeNotFittedError", "FeatureConfig", "HogConfig", "ImageBatchError",
    "LandmarkShapeError", "RegressorFactory", "StageConfig", "ZoomCascade", "ZoomConfig",
    "ZoomConfigError", "ZoomError", "crop_windows", "hog_features", "llm_regressor",
    "paper_config", "window_features", "window_hog",
]
