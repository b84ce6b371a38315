"""Coercion of joint-angle arguments to a ``(B, n_joints)`` float array."""

from __future__ import annotations

import numpy as np

from sensorimotor.kinematics.errors import JointArrayShapeError


def as_joint_batch(q: np.ndarray, n_joints: int) -> tuple[np.ndarray, bool]:
    """Return ``q`` as a float array of shape ``(B, n_joints)`` and whether it was one pose.

    Parameters
    ----------
    q : array-like, shape (B, n_joints) or (n_joints,)
        Joint angles in radians.
    n_joints : int
        Number of joints of the arm.

    Returns
    -------
    batch : ndarray, shape (B, n_joints)
    single : bool
        True when ``q`` was a single pose of shape ``(n_joints,)``; callers then squeeze
        the batch axis of their results.
    """
    arr = np.asarray(q, dtype=float)
    if arr.ndim == 1 and arr.shape[0] == n_joints:
        return arr[None, :], True
    if arr.ndim == 2 and arr.shape[1] == n_joints:
        return arr, False
    raise JointArrayShapeError(arr.shape, n_joints)


def squeeze_if(single: bool, *arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """Drop the leading batch axis of every array when ``single`` is true."""
    return tuple(a[0] if single else a for a in arrays)
