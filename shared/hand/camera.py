"""The camera: a pinhole looking at the hand along world ``-z``, and pybullet's pixel convention.

Pixel coordinates throughout this package are ``(x, y) = (column, row)`` of the image
array, with integer values at pixel *centres* (OpenCV's convention): pixel
``image[i, j]`` covers ``[j - 0.5, j + 0.5] x [i - 0.5, i + 0.5]``.

pybullet's TinyRenderer does not put a point at the pixel of the textbook formula
``x = (ndc_x + 1) W / 2 - 0.5``, ``y = (1 - ndc_y) H / 2 - 0.5``: rendered markers sit
half a pixel further right and half a pixel higher, i.e. ``x = (ndc_x + 1) W / 2`` and
``y = (1 - ndc_y) H / 2 - 1`` (the "-1 row offset"). Measured with rendered spheres at 80,
81 and 160 pixels (tests/shared/test_hand.py repeats the check). With supersampling by
``s`` (render ``s W x s H`` and average ``s x s`` blocks) the offsets become
``-(s - 1) / (2 s)`` and ``-(s + 1) / (2 s)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sensorimotor.checks import is_integer, is_real
from sensorimotor.hand.errors import CameraError

# Offsets of TinyRenderer's pixel centres against ((ndc_x + 1) W / 2, (1 - ndc_y) H / 2).
_RENDER_OFFSET = np.array([0.0, -1.0])


@dataclass(frozen=True)
class Camera:
    """A perspective camera on the world ``z`` axis looking at ``target``.

    Attributes
    ----------
    width, height : image size (px).
    fov_deg : vertical field of view (deg).
    distance : from the camera to ``target`` (m).
    target : (3,) point seen at the image centre at neutral placement (m).
    near, far : clipping planes (m).

    Raises
    ------
    CameraError
        ``width`` or ``height`` not a positive integer, ``fov_deg`` not in (0, 180),
        ``distance`` not finite and > 0, clipping planes not ``0 < near < far`` (finite),
        or ``target`` not three finite numbers.
    """

    width: int = 80
    height: int = 80
    fov_deg: float = 22.6
    distance: float = 0.6
    target: tuple[float, float, float] = (0.0, 0.045, 0.0)
    near: float = 0.1
    far: float = 2.0

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if not is_integer(value) or value < 1:
                raise CameraError(f"Camera.{name} must be a positive integer (pixels), "
                                  f"got {value!r}")
        for name in ("fov_deg", "distance", "near", "far"):
            value = getattr(self, name)
            if not is_real(value) or not np.isfinite(value):
                raise CameraError(f"Camera.{name} must be a finite number, got {value!r}")
        if not 0 < self.fov_deg < 180:
            raise CameraError(f"Camera.fov_deg must be in (0, 180) degrees, got {self.fov_deg}")
        if self.distance <= 0:
            raise CameraError(f"Camera.distance must be > 0 (m), got {self.distance}")
        if not 0 < self.near < self.far:
            raise CameraError("Camera clipping planes must satisfy 0 < near < far, got "
                              f"near={self.near}, far={self.far}")
        try:
            target = np.asarray(self.target, dtype=float)
        except (TypeError, ValueError) as exc:
            raise CameraError(f"Camera.target must be 3 numbers (x, y, z) in m, got "
                              f"{self.target!r}") from exc
        if target.shape != (3,) or not np.all(np.isfinite(target)):
            raise CameraError(f"Camera.target must be 3 finite numbers (x, y, z) in m, got "
                              f"{self.target!r}")

    def view_matrix(self) -> np.ndarray:
        """World -> eye transform, shape (4, 4) (eye on ``+z`` of the target, up = ``+y``)."""
        m = np.eye(4)
        m[:3, 3] = -(np.asarray(self.target, dtype=float) + [0.0, 0.0, self.distance])
        return m

    def projection_matrix(self, scale: float = 1.0, shift_x: float = 0.0,
                          shift_y: float = 0.0) -> np.ndarray:
        """Eye -> clip transform (OpenGL), shape (4, 4), with an image placement.

        The placement scales the image by ``scale`` about its centre, then shifts it by
        ``shift_x`` px to the right and ``shift_y`` px down.
        """
        f = 1.0 / np.tan(np.radians(self.fov_deg) / 2)
        aspect = self.width / self.height
        n, fa = self.near, self.far
        p = np.array([[f / aspect, 0, 0, 0],
                      [0, f, 0, 0],
                      [0, 0, (fa + n) / (n - fa), 2 * fa * n / (n - fa)],
                      [0, 0, -1, 0]], dtype=float)
        a = np.eye(4)
        a[0, 0] = a[1, 1] = scale
        a[0, 3] = 2 * shift_x / self.width
        a[1, 3] = -2 * shift_y / self.height
        return a @ p

    def pixel_offset(self, supersample: int = 1) -> np.ndarray:
        """Offset (x, y) of rendered pixel centres for a render supersampled by ``supersample``."""
        s = supersample
        return _RENDER_OFFSET / s - (s - 1) / (2 * s)

    def project(self, points: np.ndarray, placement: np.ndarray | None = None,
                supersample: int = 1) -> np.ndarray:
        """Pixel coordinates of world points as rendered, (..., 3) -> (..., 2).

        Parameters
        ----------
        points : array, shape (..., 3), world coordinates (m).
        placement : array, shape (..., 3) broadcastable to the points' leading axes,
            ``(scale, shift_x, shift_y)``; ``None`` for neutral.
        supersample : the renderer's supersampling factor.
        """
        points = np.asarray(points, dtype=float)
        eye = points - (np.asarray(self.target, dtype=float) + [0.0, 0.0, self.distance])
        f = 1.0 / np.tan(np.radians(self.fov_deg) / 2)
        aspect = self.width / self.height
        depth = -eye[..., 2]
        ndc = np.stack([f / aspect * eye[..., 0] / depth, f * eye[..., 1] / depth], -1)
        if placement is not None:
            placement = np.asarray(placement, dtype=float)
            s = placement[..., 0:1]
            shift = placement[..., 1:3] * [2 / self.width, -2 / self.height]
            ndc = s * ndc + shift
        x = (ndc[..., 0] + 1) * self.width / 2
        y = (1 - ndc[..., 1]) * self.height / 2
        return np.stack([x, y], -1) + self.pixel_offset(supersample)
