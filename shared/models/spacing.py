"""Node spacings along one PSOM axis: equidistant, Chebyshev and equidistant-with-inset.

``inset`` is ours: equidistant nodes on ``[lo + f*span, hi - f*span]``. Moving the border
nodes inward spreads the Lagrange interpolation error more evenly over ``[lo, hi]`` (the
same idea as the C-PSOM's Chebyshev spacing, which for n = 3 moves them 6.7 % inward and for
n = 5 2.4 %); the best fraction ``f`` depends on the map and was chosen per model on
validation targets drawn with a seed other than the experiments' (see
:mod:`sensorimotor.models.builtin`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sensorimotor.checks import as_real_array
from sensorimotor.errors import InvalidInputError
from sensorimotor.psom import chebyshev_nodes, equidistant_nodes


def inset_nodes(lo: float, hi: float, n: int, inset: float) -> np.ndarray:
    """``n`` equidistant nodes on ``[lo + inset*(hi-lo), hi - inset*(hi-lo)]``, shape (n,)."""
    if not 0.0 <= inset < 0.5:
        raise InvalidInputError(f"inset must be in [0, 0.5), got {inset}")
    span = hi - lo
    return equidistant_nodes(lo + inset * span, hi - inset * span, n)


SPACINGS: dict[str, Callable[[float, float, int], np.ndarray]] = {
    "equidistant": equidistant_nodes,
    "chebyshev": chebyshev_nodes,
}


def axis_nodes(ranges: np.ndarray, n: int, spacing: str, inset=0.0) -> list[np.ndarray]:
    """Per-axis nodes for a box.

    Parameters
    ----------
    ranges : array, shape (d, 2)
        Low and high end of each axis.
    n : int
        Nodes per axis.
    spacing : {"equidistant", "chebyshev", "inset"}
    inset : float or sequence of d floats
        Inset fraction per axis (only for ``"inset"``).

    Returns
    -------
    list of d arrays of shape (n,)
    """
    ranges = as_real_array(ranges, InvalidInputError, "ranges must be numbers")
    if ranges.ndim != 2 or ranges.shape[1] != 2 or len(ranges) == 0:
        raise InvalidInputError(f"ranges must be (low, high) per axis, shape (d, 2), got "
                                f"shape {ranges.shape}")
    if not (np.all(np.isfinite(ranges)) and np.all(ranges[:, 0] < ranges[:, 1])):
        raise InvalidInputError(f"every axis needs finite low < high, got {ranges.tolist()}")
    if spacing == "inset":
        fractions = as_real_array(inset, InvalidInputError, "inset must be numbers")
        if fractions.ndim > 1 or fractions.size not in (1, len(ranges)):
            raise InvalidInputError(f"inset must be one fraction or one per axis "
                                    f"({len(ranges)}), got shape {fractions.shape}")
        fractions = np.broadcast_to(fractions.ravel(), (len(ranges),))
        return [inset_nodes(lo, hi, n, f) for (lo, hi), f in zip(ranges, fractions, strict=True)]
    if spacing not in SPACINGS:
        raise InvalidInputError(
            f"unknown spacing {spacing!r}; use one of {', '.join([*SPACINGS, 'inset'])}"
        )
    return [SPACINGS[spacing](lo, hi, n) for lo, hi in ranges]
