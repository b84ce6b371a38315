"""A synthetic articulated hand: posture parameters -> rendered images and fingertip labels.

A palm, a forearm and five fingers of three phalanges each, built as a pybullet multibody
and rendered in 3-D (TinyRenderer, DIRECT) to monochrome images on a black background.
The posture is a linear superposition of three basis postures (open hand, fist,
precision grip) plus two rotations; for zoom data also a placement and size in the image
(parameters in :mod:`sensorimotor.hand.postures`). Labels are exact: the projected
fingertip pixels (:func:`fingertips`, pure numpy, no rendering) and their visibility.

Example
-------
>>> from sensorimotor.hand import HandRenderer, sample_params
>>> params = sample_params(10, rng=0)
>>> with HandRenderer() as renderer:
...     batch = renderer.render_batch(params)
>>> batch.images.shape, batch.tips.shape
((10, 80, 80), (10, 5, 2))
"""

from sensorimotor.hand.camera import Camera
from sensorimotor.hand.dataset import render_dataset
from sensorimotor.hand.geometry import FINGERS, FingerGeometry, HandGeometry
from sensorimotor.hand.postures import (
    BASIS,
    PARAM_NAMES,
    PLACEMENT_NAMES,
    POSTURE_NAMES,
    ParamRanges,
    joint_angles,
    sample_params,
)
from sensorimotor.hand.projection import fingertips, fingertips_world
from sensorimotor.hand.render import HandRenderer, Lighting, RenderedBatch

__all__ = [
    "BASIS", "FINGERS", "PARAM_NAMES", "PLACEMENT_NAMES", "POSTURE_NAMES", "Camera",
    "FingerGeometry", "HandGeometry", "HandRenderer", "Lighting", "ParamRanges",
    "RenderedBatch", "fingertips", "fingertips_world", "joint_angles", "render_dataset",
    "sample_params",
]
