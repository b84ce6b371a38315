"""The hand-posture PSOM of paper section 7: 3^5 samples of the hand's forward transform.

The configuration manifold is 5-D: the basis-posture weights ``open, fist, grip`` and the
rotations ``roll, pitch`` of :mod:`sensorimotor.hand`. The embedding is 13-D: those five
parameters and the pixel positions ``(u, v) = (column, row)`` of four fingertips, in the
order and with the names of :data:`DIMS`::

    open fist grip roll pitch  thumb_u thumb_v  index_u index_v  middle_u middle_v
    little_u little_v

Which four fingertips: thumb, index, middle and little. Measured on 3000 validation hands
(seed 321, postures uniform in the range, 3^5 nodes at :data:`INSET`) for every choice of
four; "wrong": the five fingertips more than 20 mm off in 3-D
(:data:`~sensorimotor.posture.metrics.WRONG_POSTURE_MM`):

==========================  ==============  ===============  ===========================
fingertips                  wrong, 1 start  wrong, 8 starts  wrong, 8 starts, 1 px noise
==========================  ==============  ===============  ===========================
thumb index middle ring     0.97 %          0.13 %          4.40 %
thumb index middle little   0.43 %          0.03 %          2.70 %
thumb index ring little     0.57 %          0.03 %          3.63 %
thumb middle ring little    1.67 %          0.13 %          4.13 %
index middle ring little    2.27 %          0.20 %          12.50 %
==========================  ==============  ===============  ===========================

(median reprojection error 0.37-0.47 px for all of them on exact tips.) Thumb and index
carry the precision grip, which the other fingers barely show; middle and little are the
two tips farthest apart across the palm, so they see roll and the spread of the open hand
best, and the ring tip adds little beside them. Without the thumb the rotations are
poorly fixed (noise sensitivity triples).

Nodes: three per axis, equidistant with the border nodes moved inward by
:data:`INSET` of each axis range (the idea of the C-PSOM's Chebyshev spacing, which moves
them 6.7 %). Mean (99th percentile) forward interpolation error of the four tips on
3000 validation hands (seed 123): equidistant 0.86 (1.59) px, Chebyshev 0.55 (1.06),
inset 0.10 0.48 (1.05), 0.12 0.46 (1.23), 0.13 0.46 (1.32), 0.16 0.47 (1.63); 0.12 is
the compromise between mean and tail. The box of the best-match search is the sampling
range of the hand model (:class:`~sensorimotor.hand.ParamRanges`), so postures beyond the
outer nodes are reached by the PSOM's polynomial continuation, never beyond the range.
"""

from __future__ import annotations

import numpy as np

from sensorimotor.checks import as_real_array
from sensorimotor.hand import FINGERS, POSTURE_NAMES, ParamRanges, fingertips
from sensorimotor.models.spacing import axis_nodes
from sensorimotor.posture.errors import ObservationShapeError
from sensorimotor.psom import PSOM, grid_points

TIP_FINGERS: tuple[int, ...] = (0, 1, 2, 4)
"""Indices into :data:`sensorimotor.hand.FINGERS` of the four fingertips of the embedding."""
TIP_NAMES: tuple[str, ...] = tuple(FINGERS[f] for f in TIP_FINGERS)
PARAM_DIMS: list[str] = list(POSTURE_NAMES)
TIP_DIMS: list[str] = [f"{name}_{axis}" for name in TIP_NAMES for axis in ("u", "v")]
DIMS: list[str] = PARAM_DIMS + TIP_DIMS
"""The 13 embedding dimensions: 5 posture parameters, then (u, v) of the four fingertips."""
N_PARAMS = len(PARAM_DIMS)
N_NODES = 3
INSET = 0.12
MAX_TIP_PX = 1e6
"""Farther from the image than this, a fingertip is not an observation (the squared
residuals of the search would overflow long before the PSOM's own limit)."""
N_STARTS = 8
"""Default starts of the built-in model (see :mod:`sensorimotor.posture.estimate`)."""


def posture_box(ranges: ParamRanges | None = None) -> np.ndarray:
    """Low and high end of the five posture parameters, shape (5, 2)."""
    return (ranges or ParamRanges()).bounds(POSTURE_NAMES)


def observed_tips(params: np.ndarray) -> np.ndarray:
    """The four embedded fingertips of postures ``params`` (B, 5), shape (B, 4, 2) (px)."""
    return fingertips(np.asarray(params, dtype=float))[..., list(TIP_FINGERS), :]


def embed(params: np.ndarray) -> np.ndarray:
    """The 13-D embedding of postures: (B, 5) -> (B, 13) in the order of :data:`DIMS`."""
    params = np.atleast_2d(np.asarray(params, dtype=float))
    tips = observed_tips(params).reshape(len(params), -1)
    return np.concatenate([params, tips], axis=1)


def as_tip_vectors(tips: np.ndarray) -> np.ndarray:
    """Observed fingertips (B, 4, 2), (B, 8), (4, 2) or (8,) as (B, 8) pixel vectors."""
    arr = as_real_array(tips, ObservationShapeError, "fingertips must be pixel coordinates")
    if arr.shape in ((4, 2), (8,)):
        arr = arr.reshape(1, 8)
    if arr.ndim == 3 and arr.shape[1:] == (4, 2):
        arr = arr.reshape(len(arr), 8)
    if arr.ndim != 2 or arr.shape[1] != 8:
        raise ObservationShapeError(
            f"fingertips must be (B, 4, 2) or (B, 8) pixels of {', '.join(TIP_NAMES)} "
            f"(u, v each), got shape {np.shape(tips)}")
    if not np.all(np.isfinite(arr)):
        raise ObservationShapeError("fingertip positions must be finite")
    if arr.size and float(np.max(np.abs(arr))) > MAX_TIP_PX:  # 1e200 gave residual inf
        raise ObservationShapeError(f"fingertip positions must lie within +-{MAX_TIP_PX:g} px "
                                    f"of the image, got {float(np.max(np.abs(arr))):.3g}")
    return arr


def grid_nodes(n: int = N_NODES, inset: float = INSET,
               ranges: ParamRanges | None = None) -> list[np.ndarray]:
    """Per-axis node positions of the posture grid: ``n`` per axis, border nodes inset."""
    return axis_nodes(posture_box(ranges), n, "inset", inset)


def hand_posture_psom(n: int = N_NODES, inset: float = INSET, n_starts: int = N_STARTS,
                      ranges: ParamRanges | None = None, max_iter: int = 100) -> PSOM:
    """The fitted hand-posture PSOM: ``n**5`` samples of :func:`embed` (243 for n = 3).

    The search box is :func:`posture_box`; the projections come from the hand model's
    numpy projection :func:`sensorimotor.hand.fingertips` (no rendering, a few ms).
    """
    nodes = grid_nodes(n, inset, ranges)
    bounds = [(float(lo), float(hi)) for lo, hi in posture_box(ranges)]
    psom = PSOM(nodes, bounds=bounds, n_starts=n_starts, max_iter=max_iter)
    return psom.fit(embed(grid_points(nodes)), dims=DIMS)
