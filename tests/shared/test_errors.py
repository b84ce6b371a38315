"""The library's exception roots: one per package, and shared kinds across them."""

from __future__ import annotations

import numpy as np
import pytest

from sensorimotor.errors import NotFittedError, SensorimotorError
from sensorimotor.llm import LLMClassifier, LLMRegressor
from sensorimotor.posture import PostureEstimator
from sensorimotor.psom import PSOM
from sensorimotor.som import SOM
from sensorimotor.vision.pipeline import RecognitionPipeline
from sensorimotor.zoom import ZoomCascade

UNFITTED = {
    "psom": lambda: PSOM([[0.0, 1.0]]).complete([0.5]),
    "llm regressor": lambda: LLMRegressor().predict(np.zeros((1, 2))),
    "llm classifier": lambda: LLMClassifier().predict(np.zeros((1, 2))),
    "som": lambda: SOM((2, 2)).predict(np.zeros((1, 2))),
    "posture": lambda: PostureEstimator().estimate(np.zeros((4, 2))),
    "vision": lambda: RecognitionPipeline().detect(np.zeros((8, 8), np.uint8)),
    "zoom": lambda: ZoomCascade().predict(np.zeros((1, 80, 80), np.float32)),
}


@pytest.mark.parametrize("use", UNFITTED.values(), ids=UNFITTED.keys())
def test_every_model_used_before_fit_raises_the_one_not_fitted_kind(use):
    """PSOM's was neither RuntimeError nor ValueError, SOM's a ValueError, the posture
    estimator's a configuration error: no single except caught them all."""
    with pytest.raises(NotFittedError, match="fit") as caught:
        use()
    assert isinstance(caught.value, SensorimotorError | RuntimeError)
    assert not isinstance(caught.value, ValueError)
