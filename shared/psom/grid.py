"""Node positions along the axes of the PSOM's cartesian grid."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from sensorimotor.checks import as_real_array, is_integer
from sensorimotor.psom.errors import GridError


def equidistant_nodes(lo: float, hi: float, n: int) -> np.ndarray:
    """``n`` equally spaced node positions from ``lo`` to ``hi`` inclusive, shape (n,)."""
    return np.linspace(lo, hi, _node_count(n))


def _node_count(n) -> int:
    """``n`` as a node count (an integer >= 2), or :class:`GridError`."""
    if not is_integer(n) or n < 2:
        raise GridError(f"an axis needs an integer number of nodes >= 2, got {n!r}")
    return int(n)


def chebyshev_nodes(lo: float, hi: float, n: int) -> np.ndarray:
    """Chebyshev-spaced node positions on ``[lo, hi]``, shape (n,): the "C-PSOM" spacing.

    The nodes are the zeros of the Chebyshev polynomial ``T_n`` mapped onto the
    interval, ``(lo + hi)/2 - (hi - lo)/2 * cos((2k + 1) pi / (2n))``. They move the
    border nodes inward (by 6.7 % of the span for n = 3, 2.4 % for n = 5) and crowd
    them towards the ends, which tames the Runge oscillation of the Lagrange basis
    near the borders of the grid. The samples still cover the interval: the PSOM is
    evaluated on all of ``[lo, hi]`` and beyond by its polynomial continuation.
    """
    n = _node_count(n)
    k = np.arange(n)
    return (lo + hi) / 2 - (hi - lo) / 2 * np.cos((2 * k + 1) * np.pi / (2 * n))


def validate_nodes(nodes: Sequence[Sequence[float]]) -> list[np.ndarray]:
    """Check per-axis node positions and return them as float arrays.

    Raises
    ------
    GridError
        If there are no axes, an axis has fewer than 2 nodes, a node is not finite
        or two nodes of one axis coincide.
    """
    if isinstance(nodes, np.ndarray) and nodes.ndim == 1:
        raise GridError("nodes must be a list of per-axis node arrays, not one flat array")
    if isinstance(nodes, str | bytes | Mapping) or not isinstance(nodes, Sequence | np.ndarray):
        raise GridError(f"nodes must be a list of per-axis node arrays, got {type(nodes).__name__}")
    if len(nodes) == 0:
        raise GridError("the grid needs at least one axis")
    axes = []
    for i, axis in enumerate(nodes):
        t = as_real_array(axis, GridError, f"axis {i}: node positions must be real numbers")
        if t.ndim != 1:
            raise GridError(f"axis {i}: node positions must be a 1-D list, got shape {t.shape}")
        if t.size < 2:
            raise GridError(f"axis {i}: an axis needs at least 2 nodes, got {t.size}")
        if not np.all(np.isfinite(t)):
            raise GridError(f"axis {i}: node positions must be finite")
        gaps = np.diff(np.sort(t))
        span = float(t.max() - t.min())
        if np.any(gaps <= 1e-12 * max(span, 1.0)):
            raise GridError(f"axis {i}: duplicate node positions {t.tolist()}")
        axes.append(t)
    return axes


def grid_points(nodes: Sequence[Sequence[float]]) -> np.ndarray:
    """Coordinates of every grid node in C order (last axis fastest), shape (N, d)."""
    axes = validate_nodes(nodes)
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)
