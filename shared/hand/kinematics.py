"""Forward kinematics of the hand in numpy, batched: joint angles and rotations -> link frames.

This is the model's own kinematics; the pybullet multibody built by
:mod:`sensorimotor.hand.render` uses the same chain (link frame = parent frame x fixed
offset x joint rotation), and the tests check that both agree.
"""

from __future__ import annotations

import numpy as np

from sensorimotor.hand.geometry import HandGeometry


def _rotation(a: np.ndarray, i: int, j: int) -> np.ndarray:
    """Rotations by angles ``a`` in the plane of axes ``i -> j``, (...,) -> (..., 3, 3)."""
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    m = np.zeros(a.shape + (3, 3))
    k = 3 - i - j
    m[..., k, k] = 1.0
    m[..., i, i] = c
    m[..., j, j] = c
    m[..., i, j] = -s
    m[..., j, i] = s
    return m


def rot_x(a: np.ndarray) -> np.ndarray:
    """Rotations about ``x`` by angles ``a`` (rad), shape (...,) -> (..., 3, 3)."""
    return _rotation(a, 1, 2)


def rot_y(a: np.ndarray) -> np.ndarray:
    """Rotations about ``y`` by angles ``a`` (rad), shape (...,) -> (..., 3, 3)."""
    return _rotation(a, 2, 0)


def rot_z(a: np.ndarray) -> np.ndarray:
    """Rotations about ``z`` by angles ``a`` (rad), shape (...,) -> (..., 3, 3)."""
    return _rotation(a, 0, 1)


def hand_rotation(roll: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """Orientation of the hand frame in the world, shape (...,) -> (..., 3, 3).

    ``roll`` turns the hand about the arm axis (hand ``y``), then ``pitch`` tilts the arm
    about the world ``x`` axis, which is perpendicular to the arm and to the line of
    sight (the camera looks along world ``-z``): ``R = Rx(pitch) @ Ry(roll)``.
    """
    return rot_x(pitch) @ rot_y(roll)


def finger_frames(angles: np.ndarray, geometry: HandGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Frames of the three phalanges of every finger in the hand frame.

    Parameters
    ----------
    angles : array, shape (..., 5, 4)
        Joint angles (rad) per finger (thumb first) and joint ``j0..j3``.
    geometry : HandGeometry

    Returns
    -------
    rotations : array, shape (..., 5, 3, 3, 3)
        Orientation of phalanx ``k`` (axis -3) of each finger; its capsule runs along
        the local ``y``.
    origins : array, shape (..., 5, 3, 3)
        Position of each phalanx's proximal joint.
    """
    angles = np.asarray(angles, dtype=float)
    rots, origins = [], []
    for f, finger in enumerate(geometry.fingers):
        q = angles[..., f, :]
        r0 = rot_z(finger.yaw) @ rot_z(q[..., 0])
        r1 = r0 @ rot_x(q[..., 1])
        p1 = np.broadcast_to(np.asarray(finger.base, dtype=float), r1.shape[:-1])
        r2 = r1 @ rot_y(finger.twist) @ rot_x(q[..., 2])
        p2 = p1 + finger.lengths[0] * r1[..., :, 1]
        r3 = r2 @ rot_x(q[..., 3])
        p3 = p2 + finger.lengths[1] * r2[..., :, 1]
        rots.append(np.stack([r1, r2, r3], -3))
        origins.append(np.stack([p1, p2, p3], -2))
    return np.stack(rots, -4), np.stack(origins, -3)


def fingertips_hand_frame(angles: np.ndarray, geometry: HandGeometry) -> np.ndarray:
    """Fingertip landmarks (end-cap centres of the distal phalanges), (..., 5, 4) -> (..., 5, 3)."""
    rots, origins = finger_frames(angles, geometry)
    lengths = np.array([f.lengths[2] for f in geometry.fingers])
    return origins[..., 2, :] + lengths[:, None] * rots[..., 2, :, 1]
