"""How good an estimated posture is: reprojection error, 3-D fingertip error, parameter error.

- Reprojection error (px): the estimated posture goes through the hand model's projection
  (:func:`sensorimotor.hand.fingertips`, which agrees with the rendered images to sub-pixel
  accuracy) and its four fingertips are compared with the observed ones; per hand the mean
  Euclidean distance over the four tips.
- 3-D fingertip error (mm): the mean distance between the five fingertips of the estimated
  and of the true hand in the world. This sees what the image does not: a posture tilted
  towards instead of away from the camera (the near-mirror pitch) projects almost the same
  tips but puts them centimetres off in depth. :data:`WRONG_POSTURE_MM` marks a grossly
  wrong posture (about the length of a distal phalanx plus a half; on exact observations
  the PSOM's own interpolation error stays below 20 mm for 99.97 % of validation hands).
- Parameter error: per parameter, as a fraction of its range.
"""

from __future__ import annotations

import numpy as np

from sensorimotor.hand import ParamRanges, fingertips_world
from sensorimotor.posture.model import observed_tips, posture_box

WRONG_POSTURE_MM = 20.0


def reprojection_error(params: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """Mean pixel distance of the re-projected four tips to ``observed`` (B, 4, 2): (B,)."""
    return np.linalg.norm(observed_tips(params) - observed, axis=-1).mean(axis=-1)


def tip_error_3d(params: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Mean 3-D distance (mm) of all five fingertips, estimated vs true posture: (B,)."""
    diff = fingertips_world(params) - fingertips_world(truth)
    return 1e3 * np.linalg.norm(diff, axis=-1).mean(axis=-1)


def param_errors(params: np.ndarray, truth: np.ndarray,
                 ranges: ParamRanges | None = None) -> np.ndarray:
    """Errors of the five parameters as fractions of their ranges, shape (B, 5)."""
    box = posture_box(ranges)
    return (np.asarray(params, float) - np.asarray(truth, float)) / (box[:, 1] - box[:, 0])
