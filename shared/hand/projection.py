"""Parameters -> fingertip pixels without rendering: forward kinematics + camera projection.

This is what the hand-posture PSOM samples (243 + 500 evaluations): it is pure numpy,
batched, and agrees with the rendered images (tests/shared/test_hand.py).
"""

from __future__ import annotations

import numpy as np

from sensorimotor.hand.camera import Camera
from sensorimotor.hand.geometry import HandGeometry
from sensorimotor.hand.kinematics import fingertips_hand_frame, hand_rotation
from sensorimotor.hand.postures import full_params, joint_angles

_DEFAULT_GEOMETRY = HandGeometry()
_DEFAULT_CAMERA = Camera()


def fingertips_world(params: np.ndarray, geometry: HandGeometry | None = None) -> np.ndarray:
    """Fingertip landmarks in world coordinates (m), (..., 5 | 8) -> (..., 5, 3)."""
    params = full_params(params)
    geometry = geometry or _DEFAULT_GEOMETRY
    tips = fingertips_hand_frame(joint_angles(params[..., :3]), geometry)
    rot = hand_rotation(params[..., 3], params[..., 4])
    return np.einsum("...ij,...fj->...fi", rot, tips)


def fingertips(params: np.ndarray, geometry: HandGeometry | None = None,
               camera: Camera | None = None, supersample: int = 1) -> np.ndarray:
    """Projected pixel positions ``(x, y)`` of the five fingertips (thumb first).

    Parameters
    ----------
    params : array, shape (..., 5) or (..., 8)
        ``open, fist, grip, roll, pitch`` [, ``scale, shift_x, shift_y``]; see
        :mod:`sensorimotor.hand.postures`.
    geometry, camera : the hand and camera (defaults: :class:`HandGeometry`,
        :class:`Camera`, i.e. 80 x 80 images).
    supersample : the renderer's supersampling factor, for sub-pixel agreement with
        its images.

    Returns
    -------
    pixels : array, shape (..., 5, 2), pixel coordinates as in :mod:`~sensorimotor.hand.camera`.
    """
    camera = camera or _DEFAULT_CAMERA
    params = full_params(params, camera)
    world = fingertips_world(params, geometry)
    return camera.project(world, params[..., None, 5:8], supersample)
