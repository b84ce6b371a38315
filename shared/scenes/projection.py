"""Pixels back to the world: viewing rays, their meeting with a horizontal plane, and camera poses.

Cameras are described the way the camera-image message carries them: intrinsics ``K``
(3, 3) for camera coordinates x right, y down, z forward (OpenCV), and the camera pose
in the world, i.e. the rotation ``R`` (3, 3) whose columns are the camera axes in world
coordinates and the position ``C`` (3,) of the optical centre. A world point ``X`` is
seen at ``K R^T (X - C)`` (homogeneous). Pixel coordinates are those of
:meth:`sensorimotor.scenes.camera.CameraInfo.project` (its intrinsics reproduce it).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from sensorimotor.scenes.camera import CameraInfo
from sensorimotor.scenes.errors import SceneConfigError


def camera_pose(camera: CameraInfo) -> tuple[np.ndarray, np.ndarray]:
    """The optical frame of ``camera`` in the world: rotation (3, 3) and position (3,)."""
    extrinsics = camera.extrinsics  # world -> OpenCV camera
    rotation = extrinsics[:3, :3].T
    return rotation, -rotation @ extrinsics[:3, 3]


def pose_quaternion(rotation: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) -> unit quaternion ``(x, y, z, w)``, shape (4,)."""
    return Rotation.from_matrix(np.asarray(rotation, float)).as_quat()


def quaternion_matrix(quaternion) -> np.ndarray:
    """Quaternion ``(x, y, z, w)`` -> rotation matrix (3, 3); the quaternion need not be unit."""
    q = np.asarray(quaternion, float)
    if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
        raise SceneConfigError(f"a quaternion is 4 finite numbers, not all 0; got {q.tolist()}")
    return Rotation.from_quat(q).as_matrix()


def pixel_rays(intrinsics: np.ndarray, rotation: np.ndarray, pixels) -> np.ndarray:
    """World directions of the viewing rays through ``pixels``.

    Parameters
    ----------
    intrinsics : shape (3, 3), K.
    rotation : shape (3, 3), camera axes in world coordinates (columns).
    pixels : shape (n, 2) or (2,), pixel coordinates (x, y) = (column, row).

    Returns
    -------
    directions : shape (n, 3), unit vectors (z forward of the camera before rotation).
    """
    px = np.atleast_2d(np.asarray(pixels, float))
    if px.shape[1] != 2:
        raise SceneConfigError(f"pixels must have shape (n, 2), got {px.shape}")
    hom = np.c_[px, np.ones(len(px))]
    cam = np.linalg.solve(np.asarray(intrinsics, float), hom.T).T
    world = cam @ np.asarray(rotation, float).T
    return world / np.linalg.norm(world, axis=1, keepdims=True)


def backproject_to_plane(intrinsics: np.ndarray, rotation: np.ndarray, position: np.ndarray,
                         pixels, plane_z) -> np.ndarray:
    """Where the viewing rays through ``pixels`` meet the horizontal plane(s) ``z = plane_z``.

    Parameters
    ----------
    intrinsics, rotation : as in :func:`pixel_rays`.
    position : shape (3,), the camera's optical centre in the world.
    pixels : shape (n, 2) or (2,).
    plane_z : float or shape (n,), the height of each plane.

    Returns
    -------
    points : shape (n, 3), on the planes (z equals ``plane_z``).

    Raises
    ------
    SceneConfigError
        A ray is parallel to the plane or meets it behind the camera.
    """
    rays = pixel_rays(intrinsics, rotation, pixels)
    centre = np.asarray(position, float)
    z = np.broadcast_to(np.asarray(plane_z, float), (len(rays),))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (z - centre[2]) / rays[:, 2]
    if not np.all(np.isfinite(t)) or np.any(t <= 0):
        raise SceneConfigError("a viewing ray does not meet the plane in front of the camera "
                               "(camera below the plane or looking away from it)")
    return centre + t[:, None] * rays


def plane_slopes(rotation: np.ndarray, intrinsics: np.ndarray, pixels) -> np.ndarray:
    """How the meeting point of each ray moves in (x, y) per metre of plane height, (n, 2).

    The meeting point with ``z = z0 + h`` is the one with ``z = z0`` plus ``h`` times
    this slope; a height fitted by least squares is linear in it.
    """
    rays = pixel_rays(intrinsics, rotation, pixels)
    return rays[:, :2] / rays[:, 2:3]
