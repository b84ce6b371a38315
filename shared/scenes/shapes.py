"""The toy classes: pybullet_data meshes and shapes built from primitives, as visual bodies.

Each class has a base orientation that makes it rest naturally on the ground, a target
size (largest horizontal/vertical extent in metres at scale 1) and a colour.  Colours
are shared on purpose (yellow: duck, teddy, cross; red: lego, jenga, bolt; blue: mug,
domino; green: torus, soccer ball), so colour alone cannot tell the classes apart.
Textures of the meshes (the ball's patches, the jenga block's lettering) are modulated
by the colour, as in pybullet; the domino (black) and torus (rainbow) are painted plain.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pybullet as p
import pybullet_data

RED = (0.85, 0.16, 0.12, 1.0)
YELLOW = (0.95, 0.80, 0.20, 1.0)
BLUE = (0.20, 0.38, 0.92, 1.0)
GREEN = (0.22, 0.72, 0.28, 1.0)


@dataclass(frozen=True)
class ToyClass:
    """One object class.

    name : class label.
    mesh : path of an OBJ file relative to ``pybullet_data`` (None for primitive builds).
    base_euler : rotation (rad, xyz Euler) from the mesh frame to the resting pose.
    size : the largest extent (m) at scale 1.
    rgba : colour.
    axis_scale : extra non-uniform scale of the mesh axes (e.g. a unit cube -> a block).
    textured : keep the mesh's texture (modulated by the colour) or paint it plain.
    """

    name: str
    mesh: str | None
    base_euler: tuple[float, float, float]
    size: float
    rgba: tuple[float, float, float, float]
    axis_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    textured: bool = True


HALF_PI = math.pi / 2
CLASSES: tuple[ToyClass, ...] = (
    ToyClass("duck", "duck.obj", (HALF_PI, 0.0, 0.0), 0.070, YELLOW),
    ToyClass("lego", "lego/lego.obj", (HALF_PI, 0.0, 0.0), 0.050, RED),
    ToyClass("teddy", "teddy2_VHACD_CHs.obj", (HALF_PI, 0.0, 0.0), 0.075, YELLOW),
    ToyClass("mug", "objects/mug.obj", (0.0, 0.0, 0.0), 0.065, BLUE),
    ToyClass("soccer_ball", "soccerball.obj", (0.0, 0.0, 0.0), 0.055, GREEN),
    ToyClass("domino", "domino/domino.obj", (HALF_PI, 0.0, 0.0), 0.060, BLUE, textured=False),
    ToyClass("jenga", "jenga/jenga.obj", (0.0, 0.0, 0.0), 0.085, RED, (0.15, 0.05, 0.03)),
    ToyClass("torus", "torus/torus_textured.obj", (HALF_PI, 0.0, 0.0), 0.065, GREEN,
             textured=False),
    ToyClass("bolt", None, (0.0, 0.0, 0.0), 0.080, RED),
    ToyClass("cross", None, (0.0, 0.0, 0.0), 0.070, YELLOW),
)
CLASS_NAMES: tuple[str, ...] = tuple(c.name for c in CLASSES)


@lru_cache(maxsize=32)
def mesh_vertices(relpath: str) -> np.ndarray:
    """Vertices of an OBJ file in ``pybullet_data``, shape (V, 3) (read once, cached)."""
    path = os.path.join(pybullet_data.getDataPath(), relpath)
    with open(path) as fh:
        rows = [line.split()[1:4] for line in fh if line.startswith("v ")]
    return np.asarray(rows, dtype=np.float64)


def _rotation(euler) -> np.ndarray:
    return np.asarray(p.getMatrixFromQuaternion(p.getQuaternionFromEuler(euler))).reshape(3, 3)


@lru_cache(maxsize=32)
def mesh_frame(toy: ToyClass) -> tuple[float, tuple[float, float, float], tuple[float, ...]]:
    """Unit mesh scale, frame offset (centre on z axis, bottom at z = 0) and quaternion.

    Returns ``(scale, offset, quaternion)`` for scale factor 1 of ``toy.size``.
    """
    v = mesh_vertices(toy.mesh) * np.asarray(toy.axis_scale)
    rot = _rotation(toy.base_euler)
    vr = v @ rot.T
    extent = float(np.ptp(vr, axis=0).max())
    s = toy.size / extent
    vr = vr * s
    mid = (vr.min(axis=0) + vr.max(axis=0)) / 2.0
    offset = (-float(mid[0]), -float(mid[1]), -float(vr[:, 2].min()))
    return s, offset, tuple(p.getQuaternionFromEuler(toy.base_euler))


@lru_cache(maxsize=32)
def _unit_footprint_radius(toy: ToyClass) -> float:
    if toy.mesh is None:  # bolt: head and shaft along x; cross: two bars of width 0.28 L
        return 0.5 * toy.size * (1.0 if toy.name == "bolt" else math.hypot(1.0, 0.28))
    s, off, _ = mesh_frame(toy)
    v = (mesh_vertices(toy.mesh) * np.asarray(toy.axis_scale) * s) @ _rotation(toy.base_euler).T
    return float(np.linalg.norm(v[:, :2] + np.asarray(off[:2]), axis=1).max())


def footprint_radius(toy: ToyClass, scale: float) -> float:
    """Radius (m) of the smallest circle about the body origin holding the ground footprint."""
    return _unit_footprint_radius(toy) * scale


def create_toy(toy: ToyClass, position, yaw: float, scale: float, client: int,
               with_collision: bool = False, mass: float = 0.0) -> int:
    """Create the toy as a pybullet body resting on the plane z = position[2].

    Returns the body unique id.  ``with_collision`` adds a box collision shape of the
    object's bounding box (for a physics scene such as the arm's table).
    """
    if toy.mesh is not None:
        s, off, quat = mesh_frame(toy)
        k = s * scale
        vis = p.createVisualShape(
            p.GEOM_MESH, fileName=os.path.join(pybullet_data.getDataPath(), toy.mesh),
            meshScale=[k * a for a in toy.axis_scale], rgbaColor=list(toy.rgba),
            visualFramePosition=[o * scale for o in off], visualFrameOrientation=list(quat),
            physicsClientId=client)
        half = 0.5 * toy.size * scale
    else:
        vis, half = _primitive(toy, scale, client)
    col = -1
    if with_collision:
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[half, half, half],
                                     collisionFramePosition=[0, 0, half], physicsClientId=client)
    orn = p.getQuaternionFromEuler((0.0, 0.0, yaw))
    body = p.createMultiBody(mass, col, vis, basePosition=list(position), baseOrientation=orn,
                             physicsClientId=client)
    if toy.mesh is None:
        p.changeVisualShape(body, -1, rgbaColor=list(toy.rgba), physicsClientId=client)
    elif not toy.textured:
        p.changeVisualShape(body, -1, textureUniqueId=-1, physicsClientId=client)
    return body


def _primitive(toy: ToyClass, scale: float, client: int) -> tuple[int, float]:
    """Visual shape of a class built from primitives; returns (shape id, half size)."""
    L = toy.size * scale
    along_x = p.getQuaternionFromEuler((0.0, HALF_PI, 0.0))
    if toy.name == "bolt":  # a Baufix-like screw lying on its side: hex head and shaft
        r_head, r_shaft = 0.17 * L, 0.09 * L
        head_len = 0.18 * L
        shaft_len = L - head_len
        x0 = -L / 2
        vis = p.createVisualShapeArray(
            shapeTypes=[p.GEOM_CYLINDER, p.GEOM_CYLINDER],
            radii=[r_head, r_shaft], lengths=[head_len, shaft_len],
            visualFramePositions=[[x0 + head_len / 2, 0, r_head],
                                  [x0 + head_len + shaft_len / 2, 0, r_head]],
            visualFrameOrientations=[along_x, along_x], physicsClientId=client)
        return vis, L / 2
    if toy.name == "cross":  # a flat plus-shaped piece
        w, t = 0.28 * L, 0.2 * L
        vis = p.createVisualShapeArray(
            shapeTypes=[p.GEOM_BOX, p.GEOM_BOX],
            halfExtents=[[L / 2, w / 2, t / 2], [w / 2, L / 2, t / 2]],
            visualFramePositions=[[0, 0, t / 2], [0, 0, t / 2]], physicsClientId=client)
        return vis, L / 2
    raise ValueError(f"no primitive build for class {toy.name!r}")
