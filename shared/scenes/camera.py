"""Pinhole cameras for pybullet's TinyRenderer: matrices, intrinsics, projection, rendering."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from sensorimotor.checks import as_real_array, is_integer, is_real
from sensorimotor.scenes.errors import SceneConfigError


@dataclass(frozen=True)
class CameraInfo:
    """Everything needed to relate pixels of a frame to world points.

    Attributes
    ----------
    width, height : image size in pixels.
    fov_deg : vertical field of view.
    near, far : clipping planes (m).
    position, target, up : shape (3,), the camera pose in world coordinates.
    view_matrix, projection_matrix : shape (4, 4), OpenGL convention (column vectors),
        as pybullet uses them (pybullet's flat lists are column-major).
    intrinsics : shape (3, 3), K with focal lengths and principal point in pixels, for
        camera coordinates x right, y down, z forward (OpenCV); it reproduces
        :meth:`project` (the same pixel convention).
    """

    width: int
    height: int
    fov_deg: float
    near: float
    far: float
    position: np.ndarray
    target: np.ndarray
    up: np.ndarray
    view_matrix: np.ndarray = field(repr=False)
    projection_matrix: np.ndarray = field(repr=False)
    intrinsics: np.ndarray = field(repr=False)

    @property
    def extrinsics(self) -> np.ndarray:
        """Shape (4, 4): world -> OpenCV camera coordinates (x right, y down, z forward)."""
        return np.diag([1.0, -1.0, -1.0, 1.0]) @ self.view_matrix

    def project(self, points) -> np.ndarray:
        """Pixel coordinates (x, y) = (column, row) of world points, shape (n, 2).

        Coordinates are in pixel-index units, the frame of mask centroids: a rendered
        marker's mask centroid lands on its projection.  TinyRenderer's rasterisation gives
        ``x = (1 + ndc_x) W / 2`` and ``y = (1 - ndc_y) H / 2 - 1`` (the "-1 row offset";
        measured with rendered spheres in the tests, as in :mod:`sensorimotor.hand.camera`).
        A point in the camera's plane or behind it has no pixel: NaN (the perspective
        division would mirror it into the image).
        """
        pts = np.atleast_2d(as_real_array(points, SceneConfigError, "points must be numbers"))
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise SceneConfigError(f"points must have shape (n, 3), got {pts.shape}")
        hom = np.c_[pts, np.ones(len(pts))] @ (self.projection_matrix @ self.view_matrix).T
        w = hom[:, 3:4]
        with np.errstate(divide="ignore", invalid="ignore"):
            ndc = np.where(w > 0, hom[:, :3] / w, np.nan)
        col = (ndc[:, 0] + 1.0) * 0.5 * self.width
        row = (1.0 - ndc[:, 1]) * 0.5 * self.height - 1.0
        return np.c_[col, row]


def make_camera(
    position, target, up=(0.0, 0.0, 1.0), width: int = 160, height: int = 120,
    fov_deg: float = 45.0, near: float = 0.02, far: float = 3.0,
) -> CameraInfo:
    """A camera at ``position`` looking at ``target``, ``up`` (3,) not along the view.

    Raises
    ------
    SceneConfigError
        Sizes that are not integers >= 1, a field of view outside (0, 180) deg, clipping
        planes not 0 < near < far, a pose that is not finite (3,) vectors, ``target`` at
        ``position``, or ``up`` parallel to the view (the view matrix would be NaN and
        nothing would show).
    """
    if not (is_integer(width) and is_integer(height) and width >= 1 and height >= 1):
        raise SceneConfigError(f"width and height must be integers >= 1, got {width!r}, "
                               f"{height!r}")
    if not (is_real(fov_deg) and is_real(near) and is_real(far)
            and 0.0 < fov_deg < 180.0 and 0.0 < near < far < math.inf):
        raise SceneConfigError(f"need 0 < fov_deg < 180 and 0 < near < far, got fov_deg="
                               f"{fov_deg!r}, near={near!r}, far={far!r}")
    pos, tgt, upv = (_vector3(v, name) for v, name in
                     ((position, "position"), (target, "target"), (up, "up")))
    view_dir = tgt - pos
    if not np.linalg.norm(view_dir) > 0:
        raise SceneConfigError("the camera's target must differ from its position")
    if not np.linalg.norm(np.cross(view_dir, upv)) > 1e-9 * np.linalg.norm(view_dir) * \
            np.linalg.norm(upv):
        raise SceneConfigError(f"up {upv.tolist()} must not be parallel to the view "
                               f"direction {view_dir.tolist()} (looking straight down? give "
                               "another up, e.g. (1, 0, 0))")
    view = np.asarray(p.computeViewMatrix(pos.tolist(), tgt.tolist(), upv.tolist())).reshape(4, 4).T
    proj = np.asarray(
        p.computeProjectionMatrixFOV(fov_deg, width / height, near, far)
    ).reshape(4, 4).T
    fy = 0.5 * height / math.tan(math.radians(fov_deg) / 2.0)
    K = np.array([[fy, 0.0, width / 2.0], [0.0, fy, height / 2.0 - 1.0],
                  [0.0, 0.0, 1.0]])
    return CameraInfo(width, height, fov_deg, near, far, pos, tgt, upv, view, proj, K)


def _vector3(value, name: str) -> np.ndarray:
    v = as_real_array(value, SceneConfigError, f"the camera's {name} must be 3 numbers")
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise SceneConfigError(f"the camera's {name} must be 3 finite numbers, got "
                               f"{np.asarray(value).tolist()}")
    return v


@dataclass(frozen=True)
class Lighting:
    """TinyRenderer light: direction (towards the light), colour and Phong coefficients."""

    direction: tuple[float, float, float] = (0.3, -0.4, 1.0)
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    ambient: float = 0.6
    diffuse: float = 0.5
    specular: float = 0.1


def render(camera: CameraInfo, lighting: Lighting, client: int) -> tuple[np.ndarray, np.ndarray]:
    """Render with TinyRenderer (no shadows); returns rgb (H, W, 3) uint8 and seg (H, W) int.

    Background pixels have segmentation -1 (and come back white).
    """
    _, _, rgba, _, seg = p.getCameraImage(
        camera.width, camera.height,
        viewMatrix=camera.view_matrix.T.ravel().tolist(),
        projectionMatrix=camera.projection_matrix.T.ravel().tolist(),
        shadow=0, renderer=p.ER_TINY_RENDERER,
        lightDirection=list(lighting.direction), lightColor=list(lighting.color),
        lightAmbientCoeff=lighting.ambient, lightDiffuseCoeff=lighting.diffuse,
        lightSpecularCoeff=lighting.specular, physicsClientId=client,
    )
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(camera.height, camera.width, 4)[..., :3]
    return np.ascontiguousarray(rgb), np.asarray(seg, dtype=np.int64).reshape(
        camera.height, camera.width)
