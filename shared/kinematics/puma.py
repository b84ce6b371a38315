"""PUMA 560 forward kinematics (standard Denavit-Hartenberg convention), vectorized.

The DH table is the one of issue 3 (Corke's ``puma560`` model without tool offset):
``a = 0, 0.4318, 0.0203, 0, 0, 0`` m, ``d = 0, 0, 0.15005, 0.4318, 0, 0`` m,
``alpha = pi/2, 0, -pi/2, pi/2, -pi/2, 0``. Frame ``i`` follows from frame ``i-1`` by
``Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``. The reported position is the origin of the
last DH frame, which coincides with the wrist centre (``a4 = a5 = a6 = d5 = d6 = 0``), so it
depends on ``theta1..theta3`` only.

The home pose is issue 3's ``q = (0, pi/4, pi, 0, pi/4, 0)`` (the paper centres its nodes on
a "home position" ``theta*`` without giving its values); joint 3 is limited to
``[-225 deg, 45 deg]``, so we use the equivalent ``-pi`` and the training box
``HOME +- 45 deg`` lies inside every joint limit.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sensorimotor.checks import is_integer
from sensorimotor.kinematics.errors import JointArrayShapeError, SamplingArgumentError
from sensorimotor.kinematics.joints import as_joint_array, as_joint_batch, sample_box, squeeze_if

N_JOINTS = 6
DH_A = np.array([0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0])
DH_D = np.array([0.0, 0.0, 0.15005, 0.4318, 0.0, 0.0])
DH_ALPHA = np.array([np.pi / 2, 0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, 0.0])

#: Joint limits of the PUMA 560 in radians, shape (6, 2) (Corke's model).
JOINT_LIMITS = np.deg2rad(
    np.array([[-160, 160], [-45, 225], [-225, 45], [-110, 170], [-100, 100], [-266, 266]], float)
)
#: Home pose (joint 3 at -pi, the equivalent of the paper's pi inside the joint limits).
HOME = np.array([0.0, np.pi / 4, -np.pi, 0.0, np.pi / 4, 0.0])
#: Half width of the training box around HOME, per joint (the paper's +- 45 deg).
HALF_RANGE = np.deg2rad(45.0)
#: Training ranges HOME +- 45 deg, shape (6, 2): columns low, high.
RANGES = np.stack([HOME - HALF_RANGE, HOME + HALF_RANGE], axis=1)

PUMA_DIMS = [
    "theta1", "theta2", "theta3", "theta4", "theta5", "theta6",
    "x", "y", "z", "ax", "ay", "az", "nx", "ny", "nz",
]  # fmt: skip
POSITION_DIMS = ["theta1", "theta2", "theta3", "x", "y", "z"]


class Pose(NamedTuple):
    """Wrist-centre pose; each field has shape (B, 3) (or (3,) for a single pose)."""

    position: np.ndarray
    approach: np.ndarray
    normal: np.ndarray


def dh_transforms(q: np.ndarray) -> np.ndarray:
    """Homogeneous transforms of the DH frames 0..6 in the base frame.

    Parameters
    ----------
    q : array-like, shape (B, 6) or (6,)
        Joint angles in radians.

    Returns
    -------
    T : ndarray, shape (B, 7, 4, 4) (or (7, 4, 4))
        ``T[:, 0]`` is the identity (base frame), ``T[:, i]`` is frame ``i``.
    """
    qb, single = as_joint_batch(q, N_JOINTS)
    B = qb.shape[0]
    T = np.empty((B, N_JOINTS + 1, 4, 4))
    T[:, 0] = np.eye(4)
    ct, st = np.cos(qb), np.sin(qb)
    ca, sa = np.cos(DH_ALPHA), np.sin(DH_ALPHA)
    A = np.zeros((B, N_JOINTS, 4, 4))
    A[..., 0, 0], A[..., 0, 1], A[..., 0, 2], A[..., 0, 3] = ct, -st * ca, st * sa, DH_A * ct
    A[..., 1, 0], A[..., 1, 1], A[..., 1, 2], A[..., 1, 3] = st, ct * ca, -ct * sa, DH_A * st
    A[..., 2, 1], A[..., 2, 2], A[..., 2, 3] = sa, ca, DH_D
    A[..., 3, 3] = 1.0
    for i in range(N_JOINTS):
        T[:, i + 1] = T[:, i] @ A[:, i]
    return T[0] if single else T


def fk(q: np.ndarray) -> Pose:
    """Wrist-centre position, approach vector (z column) and normal vector (x column).

    Parameters
    ----------
    q : array-like, shape (B, 6) or (6,)
        Joint angles in radians.

    Returns
    -------
    Pose
        ``position`` in metres, unit ``approach`` and ``normal``; each (B, 3) or (3,).
    """
    qb, single = as_joint_batch(q, N_JOINTS)
    T6 = dh_transforms(qb)[:, -1]
    return Pose(*squeeze_if(single, T6[:, :3, 3], T6[:, :3, 2], T6[:, :3, 0]))


def position(q: np.ndarray) -> np.ndarray:
    """Wrist-centre position from the first three joints.

    Parameters
    ----------
    q : array-like, shape (B, 3), (B, 6), (3,) or (6,)
        Joint angles in radians; only ``theta1..theta3`` are used.

    Returns
    -------
    p : ndarray, shape (B, 3) or (3,)

    Raises
    ------
    JointArrayShapeError, JointArrayValueError
        Another shape; not finite real numbers.
    """
    arr = as_joint_array(q)
    if arr.ndim not in (1, 2) or arr.shape[-1] not in (3, N_JOINTS):
        raise JointArrayShapeError(arr.shape, (3, N_JOINTS))
    if arr.shape[-1] == 3:
        pad = np.zeros(arr.shape[:-1] + (3,))
        arr = np.concatenate([arr, pad], axis=-1)
    return fk(arr).position


def embed(q: np.ndarray) -> np.ndarray:
    """The paper's 15-D embedding ``(theta1..theta6, x, y, z, ax, ay, az, nx, ny, nz)``.

    Parameters
    ----------
    q : array-like, shape (B, 6) or (6,)

    Returns
    -------
    w : ndarray, shape (B, 15) or (15,), in the order of :data:`PUMA_DIMS`.
    """
    qb, single = as_joint_batch(q, N_JOINTS)
    pose = fk(qb)
    w = np.concatenate([qb, pose.position, pose.approach, pose.normal], axis=1)
    return w[0] if single else w


def embed_position(q: np.ndarray) -> np.ndarray:
    """The 6-D embedding ``(theta1, theta2, theta3, x, y, z)`` of the positioning task.

    Parameters
    ----------
    q : array-like, shape (B, 3) or (3,)

    Returns
    -------
    w : ndarray, shape (B, 6) or (6,), in the order of :data:`POSITION_DIMS`.
    """
    qb, single = as_joint_batch(q, 3)
    w = np.concatenate([qb, position(qb)], axis=1)
    return w[0] if single else w


def sample_joints(n: int, rng: np.random.Generator | int | None = None,
                  n_joints: int = N_JOINTS) -> np.ndarray:
    """Joint angles drawn uniformly from the training box, shape (n, n_joints).

    Parameters
    ----------
    n : number of poses, an integer >= 0.
    rng : seed (integer >= 0), None or a numpy Generator (used as is).
    n_joints : the first ``n_joints`` joints (1..6) are drawn.

    Raises
    ------
    SamplingArgumentError
        A negative or non-integer ``n`` or ``n_joints`` outside 1..6, or a bad ``rng``.
    """
    if not is_integer(n_joints) \
            or not 1 <= n_joints <= N_JOINTS:
        raise SamplingArgumentError(
            f"n_joints must be an integer from 1 to {N_JOINTS}, got {n_joints!r}")
    return sample_box(n, rng, RANGES[:n_joints])


def rotation(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of the last DH frame, shape (B, 3, 3) or (3, 3)."""
    T = dh_transforms(q)
    return T[..., -1, :3, :3]
