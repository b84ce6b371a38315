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
Every value must be finite, and :func:`full_params` refuses values far outside any
sensible use (they overflow the kinematics or make pybullet's renderer hang): the three
weights and the two angles must lie within ``+-POSTURE_LIMIT`` (100; angles in rad),
``scale`` in ``(0, SCALE_LIMIT]`` (10), and, when the camera is known (rendering,
:func:`~sensorimotor.hand.fingertips`), ``|shift_x| <= width`` and ``|shift_y| <= height``
of the image (a larger shift moves the whole hand out of the image).
The fist's default range stops at 0.6 because with a full grip on top the fingers
already close into a fist (larger sums push the phalanges through the palm); any value
may still be passed explicitly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from sensorimotor import checks
from sensorimotor.checks import as_real_array, is_integer
from sensorimotor.hand.camera import Camera
from sensorimotor.hand.errors import ParameterShapeError, ParameterValueError
from sensorimotor.hand.geometry import FINGERS

POSTURE_NAMES: tuple[str, ...] = ("open", "fist", "grip", "roll", "pitch")
PLACEMENT_NAMES: tuple[str, ...] = ("scale", "shift_x", "shift_y")
PARAM_NAMES: tuple[str, ...] = POSTURE_NAMES + PLACEMENT_NAMES
NEUTRAL_PLACEMENT = np.array([1.0, 0.0, 0.0])
POSTURE_LIMIT = 100.0
"""Largest magnitude accepted for the three weights and the two angles (rad)."""
SCALE_LIMIT = 10.0
"""Largest accepted ``scale`` (the hand 10 times its default size fills the image)."""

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
    """Sampling ranges ``(lo, hi)`` of the eight parameters (see the module docstring).

    Each range is a pair of finite numbers with ``lo <= hi``; the weight and angle ranges
    must lie within ``+-POSTURE_LIMIT``, the scale range within ``(0, SCALE_LIMIT]``
    (:class:`ParameterValueError` otherwise).
    """

    open: tuple[float, float] = (0.0, 1.0)
    fist: tuple[float, float] = (0.0, 0.6)
    grip: tuple[float, float] = (0.0, 1.0)
    roll: tuple[float, float] = (float(np.radians(-40.0)), float(np.radians(40.0)))
    pitch: tuple[float, float] = (float(np.radians(-30.0)), float(np.radians(30.0)))
    scale: tuple[float, float] = (0.8, 1.1)
    shift_x: tuple[float, float] = (-6.0, 6.0)
    shift_y: tuple[float, float] = (-6.0, 6.0)

    def __post_init__(self) -> None:
        for field in fields(self):
            value = getattr(self, field.name)
            try:
                pair = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                pair = None
            if pair is None or pair.shape != (2,) or not np.all(np.isfinite(pair)) \
                    or pair[0] > pair[1]:
                raise ParameterValueError(
                    f"ParamRanges.{field.name} must be a pair (lo, hi) of finite numbers "
                    f"with lo <= hi, got {value!r}")
            if field.name == "scale":
                if not (0 < pair[0] and pair[1] <= SCALE_LIMIT):
                    raise ParameterValueError(
                        f"ParamRanges.scale must lie in (0, {SCALE_LIMIT}], got {value!r}")
            elif field.name in POSTURE_NAMES and np.any(np.abs(pair) > POSTURE_LIMIT):
                raise ParameterValueError(
                    f"ParamRanges.{field.name} must lie within +-{POSTURE_LIMIT}, "
                    f"got {value!r}")

    def bounds(self, names: tuple[str, ...] = PARAM_NAMES) -> np.ndarray:
        """Lower and upper bounds of the named parameters, shape (len(names), 2)."""
        return np.array([getattr(self, name) for name in names], dtype=float)


def check_count(n: int, name: str = "n") -> int:
    """``n`` as an int if it is a non-negative integer, else :class:`ParameterValueError`."""
    if not is_integer(n) or n < 0:
        raise ParameterValueError(f"{name} must be a non-negative integer, got {n!r}")
    return int(n)


def as_generator(seed: np.random.Generator | int | None) -> np.random.Generator:
    """``np.random.default_rng(seed)`` (a generator is returned as is), with the package's error."""
    return checks.as_generator(seed, ParameterValueError, "seed")


def check_fingers(indices: Sequence[int]) -> np.ndarray:
    """Finger indices as an int array, each 0 (thumb) .. 4 (little), else ParameterValueError."""
    arr = np.asarray(indices, dtype=object).ravel() if np.ndim(indices) else None
    if arr is None or not all(is_integer(i)
                              and 0 <= i < len(FINGERS) for i in arr):
        raise ParameterValueError(
            f"finger indices must be a sequence of integers 0 (thumb) .. {len(FINGERS) - 1} "
            f"(little), got {indices!r}")
    return arr.astype(int)


def sample_params(n: int, rng: np.random.Generator | int | None = None,
                  ranges: ParamRanges | None = None, *, placement: bool = True) -> np.ndarray:
    """Draw ``n`` parameter vectors uniformly from ``ranges``.

    Parameters
    ----------
    n : number of vectors, an integer >= 0.
    rng : seed (integer >= 0), None, or a numpy Generator.

    Returns
    -------
    params : array, shape (n, 8) if ``placement`` else (n, 5)
    """
    n = check_count(n)
    rng = as_generator(rng)
    names = PARAM_NAMES if placement else POSTURE_NAMES
    b = (ranges or ParamRanges()).bounds(names)
    return b[:, 0] + (b[:, 1] - b[:, 0]) * rng.random((n, len(names)))


def _as_float_array(values: object, what: str) -> np.ndarray:
    return as_real_array(values, ParameterValueError,
                         f"{what} must be a rectangular array of real numbers")


def _worst(values: np.ndarray, centre: float = 0.0) -> float:
    """The value farthest from ``centre``, for error messages."""
    flat = np.ravel(values)
    return float(flat[np.argmax(np.abs(flat - centre))])


def full_params(params: np.ndarray, camera: Camera | None = None, *,
                ndim: int | tuple[int, ...] | None = None) -> np.ndarray:
    """Validate ``params`` (..., 5 | 8) and return it with the placement filled in, (..., 8).

    Parameters
    ----------
    params : the parameters (see the module docstring for names and accepted ranges).
    camera : the camera the placement refers to; given, the shifts are checked against its
        image size (``|shift_x| <= width``, ``|shift_y| <= height``).
    ndim : the accepted number(s) of axes of ``params`` (any if None).

    Raises
    ------
    ParameterShapeError
        Not ending in 5 or 8 values, or not ``ndim`` axes.
    ParameterValueError
        Not numbers, not finite, or outside the accepted ranges: weights and angles within
        ``+-POSTURE_LIMIT`` (100), scale in ``(0, SCALE_LIMIT]`` (10), shifts within the
        image size.
    """
    params = _as_float_array(params, "params")
    if params.ndim == 0 or params.shape[-1] not in (5, 8):
        raise ParameterShapeError(
            f"params must end in 5 values {POSTURE_NAMES} or 8 values {PARAM_NAMES}, "
            f"got shape {params.shape}")
    if ndim is not None and params.ndim not in np.atleast_1d(ndim):
        want = " or ".join({1: "(5 | 8,)", 2: "(n, 5 | 8)"}.get(d, f"{d} axes")
                           for d in np.atleast_1d(ndim))
        raise ParameterShapeError(f"params must have shape {want}, got shape {params.shape}")
    if not np.all(np.isfinite(params)):
        raise ParameterValueError("params must be finite")
    if np.any(np.abs(params[..., :5]) > POSTURE_LIMIT):
        raise ParameterValueError(
            f"the weights and angles {POSTURE_NAMES} (params[..., :5]) must lie within "
            f"+-{POSTURE_LIMIT} (angles in rad), got {_worst(params[..., :5])}")
    if params.shape[-1] == 5:
        neutral = np.broadcast_to(NEUTRAL_PLACEMENT, params.shape[:-1] + (3,))
        params = np.concatenate([params, neutral], -1)
    if np.any(params[..., 5] <= 0) or np.any(params[..., 5] > SCALE_LIMIT):
        raise ParameterValueError(
            f"scale (params[..., 5]) must be in (0, {SCALE_LIMIT}] (1 = default size), "
            f"got {_worst(params[..., 5], SCALE_LIMIT / 2)}")
    if camera is not None and (np.any(np.abs(params[..., 6]) > camera.width)
                               or np.any(np.abs(params[..., 7]) > camera.height)):
        raise ParameterValueError(
            f"shift_x, shift_y (params[..., 6:8]) must lie within +-{camera.width} and "
            f"+-{camera.height} px (the image size), got {_worst(params[..., 6:8])}; a larger "
            "shift moves the hand out of the image")
    return params


def joint_angles(coefficients: np.ndarray) -> np.ndarray:
    """Joint angles of the superposed posture, (..., 3) coefficients -> (..., 5, 4) rad.

    Raises :class:`ParameterShapeError` unless ``coefficients`` ends in 3 values and
    :class:`ParameterValueError` unless they are finite numbers within ``+-POSTURE_LIMIT``.
    """
    c = _as_float_array(coefficients, "coefficients")
    if c.ndim == 0 or c.shape[-1] != len(BASIS):
        raise ParameterShapeError(
            f"coefficients must end in 3 values (open, fist, grip), got shape {c.shape}")
    if not np.all(np.isfinite(c)) or np.any(np.abs(c) > POSTURE_LIMIT):
        raise ParameterValueError(
            f"coefficients (open, fist, grip) must be finite and within +-{POSTURE_LIMIT}")
    return np.einsum("...b,bfj->...fj", c, BASIS)
