"""Coercion of joint-angle arguments to a ``(B, n_joints)`` float array, and joint sampling."""

from __future__ import annotations

import numpy as np

from sensorimotor.checks import as_generator, as_real_array, is_integer
from sensorimotor.kinematics.errors import (
    JointArrayShapeError,
    JointArrayValueError,
    SamplingArgumentError,
)


def as_joint_array(q: np.ndarray) -> np.ndarray:
    """Return ``q`` as a float array of any shape, refusing non-numbers and non-finite angles.

    Raises
    ------
    JointArrayValueError
        ``q`` is not a rectangular array of real numbers (strings, complex numbers, ragged
        lists) or holds NaN or infinite angles.
    """
    arr = as_real_array(q, JointArrayValueError,
                        "joint angles must be a rectangular array of real numbers (rad)")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[:3].tolist()
        raise JointArrayValueError(
            f"joint angles must be finite (rad); NaN or inf at index {bad}"
            + (" ..." if np.count_nonzero(~np.isfinite(arr)) > 3 else "")
        )
    return arr


def as_joint_batch(q: np.ndarray, n_joints: int) -> tuple[np.ndarray, bool]:
    """Return ``q`` as a float array of shape ``(B, n_joints)`` and whether it was one pose.

    Parameters
    ----------
    q : array-like, shape (B, n_joints) or (n_joints,)
        Joint angles in radians, finite.
    n_joints : int
        Number of joints of the arm.

    Returns
    -------
    batch : ndarray, shape (B, n_joints)
    single : bool
        True when ``q`` was a single pose of shape ``(n_joints,)``; callers then squeeze
        the batch axis of their results.

    Raises
    ------
    JointArrayShapeError
        Another shape.
    JointArrayValueError
        Not real numbers, or not finite (see :func:`as_joint_array`).
    """
    arr = as_joint_array(q)
    if arr.ndim == 1 and arr.shape[0] == n_joints:
        return arr[None, :], True
    if arr.ndim == 2 and arr.shape[1] == n_joints:
        return arr, False
    raise JointArrayShapeError(arr.shape, n_joints)


def squeeze_if(single: bool, *arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """Drop the leading batch axis of every array when ``single`` is true."""
    return tuple(a[0] if single else a for a in arrays)


def sample_box(n: int, rng: np.random.Generator | int | None, box: np.ndarray) -> np.ndarray:
    """Joint angles drawn uniformly from ``box`` (n_joints, 2), shape (n, n_joints).

    ``rng`` is a seed (integer >= 0), None (fresh entropy) or a numpy Generator (used as is).

    Raises
    ------
    SamplingArgumentError
        ``n`` is not an integer >= 0, or ``rng`` is not a usable seed.
    """
    if not is_integer(n) or n < 0:
        raise SamplingArgumentError(f"n must be a non-negative integer, got {n!r}")
    gen = as_generator(rng, SamplingArgumentError, "rng")
    return gen.uniform(box[:, 0], box[:, 1], size=(int(n), len(box)))
