"""The three basis postures and the posture parameters of the hand.

A posture is the linear superposition of three basis postures (joint angles, rad),

    q = open * Q_OPEN + fist * Q_FIST + grip * Q_GRIP,

plus two rotations of the whole hand (``roll`` about the arm axis, ``pitch`` about the
axis perpendicular to the arm and the line of sight), as in section 7 of the paper.
For the zoom data a placement in the image is added (``scale``, ``shift_x``,
``shift_y``): a similarity of the image about its centre, equivalent to zooming and
shifting the camera's sensor, so it leaves the hand's 3-D appearance unchanged.

Parameter vector (last axis of every ``params`` array), names and default ranges:

=====  =========  ===========================  ============================
index  name       meaning                      default sampling range
=====  =========  ===========================  ============================
0      open       weight of the open hand      [0, 1]
1      fist       weight of the fist           [0, 0.6]
2      grip       weight of the precision grip [0, 1]
3      roll       about the arm axis (rad)     [-40 deg, 40 deg]
4      pitch      about image x axis (rad)     [-30 deg, 30 deg]
5      scale      image size factor            [0.8, 1.1]   (1 if absent)
6      shift_x    image shift right (px)       [-6, 6]      (0 if absent)
7      shift_y    image shift down (px)        [-6, 6]      (0 if absent)
=====  =========  ===========================  ============================

A ``params`` array may end in 5 values (posture only, placement neutral) or all 8.
The fist's default range stops at 0.6 because with a full grip on top the fingers
already close into a fist (larger sums push the phalanges through the palm); any value
may still be passed explicitly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sensorimotor.hand.errors import ParameterShapeError, ParameterValueError

POSTURE_NAMES: tuple[str, ...] = ("open", "fist", "grip", "roll", "pitch")
PLACEMENT_NAMES: tuple[str, ...] = ("scale", "shift_x", "shift_y")
PARAM_NAMES: tuple[str, ...] = POSTURE_NAMES + PLACEMENT_NAMES
NEUTRAL_PLACEMENT = np.array([1.0, 0.0, 0.0])

# Joint angles in degrees, rows thumb..little, columns j0 (abduction) j1 j2 j3 (flexion).
_OPEN_DEG = [[-15.0, 15.0, 0.0, 0.0],
             [-10.0, 0.0, 0.0, 0.0],
             [0.0, 0.0, 0.0, 0.0],
             [8.0, 0.0, 0.0, 0.0],
             [16.0, 0.0, 0.0, 0.0]]
_FIST_DEG = [[25.0, 40.0, 35.0, 30.0],
             [0.0, 85.0, 100.0, 60.0],
             [0.0, 88.0, 100.0, 60.0],
             [2.0, 88.0, 100.0, 60.0],
             [5.0, 85.0, 100.0, 60.0]]
# The thumb row of the grip is solved so that the thumb's and the index finger's tip
# capsules touch (tests/shared/test_hand.py checks the contact).
_GRIP_DEG = [[21.91, 32.55, 21.44, 12.0],
             [0.0, 40.0, 55.0, 30.0],
             [0.0, 15.0, 20.0, 10.0],
             [0.0, 18.0, 22.0, 10.0],
             [0.0, 20.0, 25.0, 12.0]]

Q_OPEN = np.radians(_OPEN_DEG)
Q_FIST = np.radians(_FIST_DEG)
Q_GRIP = np.radians(_GRIP_DEG)
BASIS = np.stack([Q_OPEN, Q_FIST, Q_GRIP])
"""The basis postures, shape (3, 5, 4): open, fist, grip."""


@dataclass(frozen=True)
class ParamRanges:
    """Sampling ranges ``(lo, hi)`` of the eight parameters (see the module docstring)."""

    open: tuple[float, float] = (0.0, 1.0)
    fist: tuple[float, float] = (0.0, 0.6)
    grip: tuple[float, float] = (0.0, 1.0)
    roll: tuple[float, float] = (float(np.radians(-40.0)), float(np.radians(40.0)))
    pitch: tuple[float, float] = (float(np.radians(-30.0)), float(np.radians(30.0)))
    scale: tuple[float, float] = (0.8, 1.1)
    shift_x: tuple[float, float] = (-6.0, 6.0)
    shift_y: tuple[float, float] = (-6.0, 6.0)

    def bounds(self, names: tuple[str, ...] = PARAM_NAMES) -> np.ndarray:
        """Lower and upper bounds of the named parameters, shape (len(names), 2)."""
        return np.array([getattr(self, name) for name in names], dtype=float)


def sample_params(n: int, rng: np.random.Generator | int | None = None,
                  ranges: ParamRanges | None = None, *, placement: bool = True) -> np.ndarray:
    """Draw ``n`` parameter vectors uniformly from ``ranges``.

    Returns
    -------
    params : array, shape (n, 8) if ``placement`` else (n, 5)
    """
    if n < 0:
        raise ParameterValueError(f"n must be >= 0, got {n}")
    rng = np.random.default_rng(rng)
    names = PARAM_NAMES if placement else POSTURE_NAMES
    b = (ranges or ParamRanges()).bounds(names)
    return b[:, 0] + (b[:, 1] - b[:, 0]) * rng.random((n, len(names)))


def full_params(params: np.ndarray) -> np.ndarray:
    """Validate ``params`` (..., 5 | 8) and return it with the placement filled in, (..., 8)."""
    params = np.asarray(params, dtype=float)
    if params.ndim == 0 or params.shape[-1] not in (5, 8):
        raise ParameterShapeError(
            f"params must end in 5 values {POSTURE_NAMES} or 8 values {PARAM_NAMES}, "
            f"got shape {params.shape}")
    if not np.all(np.isfinite(params)):
        raise ParameterValueError("params must be finite")
    if params.shape[-1] == 5:
        neutral = np.broadcast_to(NEUTRAL_PLACEMENT, params.shape[:-1] + (3,))
        params = np.concatenate([params, neutral], -1)
    if np.any(params[..., 5] <= 0):
        raise ParameterValueError("scale (params[..., 5]) must be > 0")
    return params


def joint_angles(coefficients: np.ndarray) -> np.ndarray:
    """Joint angles of the superposed posture, (..., 3) coefficients -> (..., 5, 4) rad."""
    c = np.asarray(coefficients, dtype=float)
    return np.einsum("...b,bfj->...fj", c, BASIS)
