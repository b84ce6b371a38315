"""Argument checks shared by the numeric packages: integers, real numbers and random seeds.

Each package raises its own errors; these helpers only decide (:func:`is_integer`,
:func:`is_real`) or take the error class to raise (:func:`as_real_array`,
:func:`as_generator`).
"""

from __future__ import annotations

import numbers

import numpy as np

MAX_ABS = 1e150
"""Largest |value| the distance-based learners accept: squared distances of larger
values overflow float64."""


def is_integer(value) -> bool:
    """Whether ``value`` is an integer (Python or numpy), not a bool."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def is_real(value) -> bool:
    """Whether ``value`` is a real number (Python or numpy; integers too), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def as_generator(seed, error: type[Exception], name: str = "random_state"
                 ) -> np.random.Generator:
    """The generator of ``seed``: None (fresh entropy), an integer >= 0, or a numpy
    Generator (returned as is); anything else raises ``error``."""
    if isinstance(seed, np.random.Generator):
        return seed
    if seed is not None and not (is_integer(seed) and seed >= 0):
        raise error(f"{name} must be None, an integer >= 0 or a numpy Generator, got {seed!r}")
    return np.random.default_rng(None if seed is None else int(seed))


def as_real_array(value, error: type[Exception], what: str, dtype=np.float64) -> np.ndarray:
    """``value`` as an array of ``dtype``, refusing what is not real numbers.

    Strings and complex numbers are refused (numpy would parse ``"0.5"`` and drop an
    imaginary part with only a warning), as are ragged lists and object arrays of
    non-numbers; ``error(f"{what} (<reason>)")`` is raised. Finiteness is not checked.
    """
    try:
        arr = np.asarray(value)
        if arr.dtype.kind not in "biufO":
            kinds = {"U": "got text", "S": "got bytes", "c": "got complex numbers"}
            raise TypeError(kinds.get(arr.dtype.kind, f"got dtype {arr.dtype}"))
        return arr.astype(dtype)
    except (TypeError, ValueError) as exc:
        raise error(f"{what} ({exc})") from None
