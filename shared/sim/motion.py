"""Joint commands: checking them against the limits, and moving towards them at bounded speed."""

from __future__ import annotations

import numpy as np

from sensorimotor.checks import as_real_array
from sensorimotor.sim.errors import JointCommandError


def check_joints(joints, limits: np.ndarray, what: str = "joints") -> np.ndarray:
    """Return ``joints`` as a float array (n,) if it is a valid command for ``limits`` (n, 2).

    Raises
    ------
    JointCommandError
        Wrong length, a non-number, NaN or infinity, or a value outside its limits; the
        message names the joint, its value and its range.
    """
    n = len(limits)
    if _has_bool(joints):  # numpy would take True for 1 rad
        raise JointCommandError(f"{what} must be {n} numbers (radians), got booleans",
                                where=what)
    try:
        q = as_real_array(joints, JointCommandError, f"{what} must be {n} numbers (radians)")
    except JointCommandError as exc:
        raise JointCommandError(str(exc), where=what) from None
    if q.ndim != 1 or len(q) != n:
        raise JointCommandError(f"{what} must be {n} numbers (radians), got shape "
                                f"{tuple(q.shape)}", where=what)
    bad = np.flatnonzero(~np.isfinite(q))
    if bad.size:
        j = int(bad[0])
        raise JointCommandError(f"{what}[{j}] is {q[j]}: joint angles must be finite",
                                where=f"{what}[{j}]")
    lo, hi = limits[:, 0], limits[:, 1]
    out = np.flatnonzero((q < lo - 1e-9) | (q > hi + 1e-9))
    if out.size:
        j = int(out[0])
        with np.errstate(over="ignore"):  # 1e308 rad has no finite degrees
            deg = np.rad2deg(q[j])
        raise JointCommandError(
            f"{what}[{j}] = {q[j]:.6g} rad ({deg:.6g} deg) is outside the limits "
            f"[{lo[j]:.4f}, {hi[j]:.4f}] rad ([{np.rad2deg(lo[j]):.1f}, "
            f"{np.rad2deg(hi[j]):.1f}] deg)", where=f"{what}[{j}]")
    return np.clip(q, lo, hi)


def _has_bool(values) -> bool:
    try:
        arr = values if isinstance(values, np.ndarray) else np.asarray(values, dtype=object)
    except ValueError:  # ragged: refused by the shape check
        return False
    if arr.dtype.kind == "b":
        return True
    return arr.dtype.kind == "O" and any(isinstance(v, bool | np.bool_) for v in arr.ravel())


def step_towards(current: np.ndarray, target: np.ndarray, max_speed: float,
                 dt: float) -> np.ndarray:
    """One step of a straight joint-space move at bounded speed.

    All joints arrive together: the joint with the farthest to go moves at
    ``max_speed`` (rad/s), the others proportionally slower; within ``max_speed * dt``
    of the target the step lands on it exactly.

    Parameters
    ----------
    current, target : shape (n,), radians.
    max_speed : rad/s, > 0.
    dt : s, >= 0.

    Returns
    -------
    shape (n,), the joints after the step.
    """
    delta = np.asarray(target, float) - np.asarray(current, float)
    far = float(np.abs(delta).max()) if delta.size else 0.0
    reach = max_speed * dt
    if far <= reach:
        return np.array(target, dtype=float)
    return np.asarray(current, float) + delta * (reach / far)
