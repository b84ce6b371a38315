"""Where a toy *is* on the table: the centroid of its footprint, seen straight from above.

A toy's body origin is the centre of its mesh's bounding box, which for a lopsided
shape lies off the object: the mug's lies between the cup and the tip of its handle.
The point a camera (or a hand) finds, and the one this package calls the object's
position, is the centroid of its top-view silhouette: the object rendered with an
orthographic camera looking straight down, as a uniform area. For a symmetric toy it is
the body origin; for the mug it lies 8 mm from it towards the cup's axis, for the bolt
4 mm towards its head.

The offset from the body origin is measured once per class (at scale 1, yaw 0) by
rendering, cached, and turned with the toy's yaw and scaled with its scale.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pybullet as p

from sensorimotor.scenes.shapes import CLASSES, create_toy, footprint_radius
from sensorimotor.scenes.toys import ObjectLabel, class_id

RESOLUTION = 256
"""Pixels across the orthographic render (about 0.3 mm each for a 7 cm toy)."""


def _orthographic(half: float, near: float, far: float) -> np.ndarray:
    """OpenGL orthographic projection of the square ``[-half, half]^2``, shape (4, 4)."""
    return np.array([[1.0 / half, 0.0, 0.0, 0.0],
                     [0.0, 1.0 / half, 0.0, 0.0],
                     [0.0, 0.0, -2.0 / (far - near), -(far + near) / (far - near)],
                     [0.0, 0.0, 0.0, 1.0]])


@cache
def footprint_offset(class_name: str) -> tuple[float, float]:
    """Footprint centroid minus body origin, (x, y) in m, at scale 1 and yaw 0 (cached).

    Rendered with TinyRenderer's pixel convention (a point at normalised device
    coordinates ``(u, v)`` lands on column ``(u + 1) N / 2`` and row ``(1 - v) N / 2 - 1``,
    see :mod:`sensorimotor.scenes.camera`), so a symmetric toy gives (0, 0).
    """
    toy = CLASSES[class_id(class_name)]
    half = 1.2 * footprint_radius(toy, 1.0)
    client = p.connect(p.DIRECT)
    try:
        body = create_toy(toy, (0.0, 0.0, 0.0), 0.0, 1.0, client)
        view = p.computeViewMatrix([0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [0.0, 1.0, 0.0])
        _, _, _, _, seg = p.getCameraImage(
            RESOLUTION, RESOLUTION, viewMatrix=view,
            projectionMatrix=_orthographic(half, 0.1, 2.0).T.ravel().tolist(),
            renderer=p.ER_TINY_RENDERER, shadow=0, physicsClientId=client)
    finally:
        p.disconnect(physicsClientId=client)
    rows, cols = np.nonzero(np.asarray(seg).reshape(RESOLUTION, RESOLUTION) == body)
    pixel = 2.0 * half / RESOLUTION
    x = -half + cols.mean() * pixel
    y = half - (rows.mean() + 1.0) * pixel
    return float(x), float(y)


def footprint_centre(class_name: str, position, yaw: float, scale: float = 1.0) -> np.ndarray:
    """The footprint centroid of a toy whose body origin is at ``position`` (3,), shape (3,).

    The height is that of ``position`` (the table top the toy rests on).
    """
    dx, dy = footprint_offset(class_name)
    c, s = math.cos(yaw), math.sin(yaw)
    pos = np.asarray(position, float).copy()
    pos[:2] += scale * np.array([c * dx - s * dy, s * dx + c * dy])
    return pos


def label_centre(label: ObjectLabel) -> np.ndarray:
    """:func:`footprint_centre` of a rendered object's label, shape (3,)."""
    return footprint_centre(label.class_name, label.position, label.yaw, label.scale)
