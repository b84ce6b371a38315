"""A Kohonen self-organizing map with a neighbourhood topology chosen by the caller.

Written by hand (batch Kohonen map, numpy only) because no well-kept SOM library is a
dependency and the LLM networks need only prototype placement: the map finds N
prototypes w_r in input space whose neighbourhood relations follow a lattice the caller
gives (a chain for a 1-D manifold, a grid for a 2-D one, any coordinates in general).

The batch map (Kohonen 1995) alternates best-match assignment with the update

    w_r = sum_n h(r, s(x_n)) x_n / sum_n h(r, s(x_n)),
    h(r, s) = exp(-|c_r - c_s|^2 / (2 sigma^2)),

where c_r are the lattice coordinates, while sigma shrinks geometrically from
``sigma_start`` to ``sigma_end``.  It is deterministic given the initialisation and
needs no learning rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sensorimotor.checks import MAX_ABS, as_generator, as_real_array, is_integer, is_real
from sensorimotor.errors import InvalidInputError, NotFittedError


class SOMError(InvalidInputError):
    """A SOM argument (topology, data, schedule) is invalid."""


class SOMNotFittedError(NotFittedError):
    """The SOM was asked for its best matches before :meth:`SOM.fit`."""



def _positive(name: str, value) -> float:
    if not (is_real(value) and math.isfinite(value) and value > 0):
        raise SOMError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _rng(random_state) -> np.random.Generator:
    return as_generator(random_state, SOMError)


def _as_data(X, n_cols: int | None = None) -> np.ndarray:
    """``X`` as a finite float64 (n, L) array, n, L >= 1, |x| <= ``MAX_ABS``."""
    arr = as_real_array(X, SOMError, "X must be a rectangular array of real numbers")
    want = "L" if n_cols is None else n_cols
    if arr.ndim != 2 or 0 in arr.shape or (n_cols is not None and arr.shape[1] != n_cols):
        raise SOMError(f"X must be a non-empty (n, {want}) array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise SOMError("X holds NaN or infinite values; clean them first")
    if float(np.max(np.abs(arr))) > MAX_ABS:
        raise SOMError(f"X holds values beyond {MAX_ABS:g}, where distances overflow; "
                       "rescale the data")
    return arr


def grid_lattice(shape: tuple[int, ...]) -> np.ndarray:
    """Integer lattice coordinates of a rectangular grid.

    Parameters
    ----------
    shape : the grid size per lattice axis, e.g. ``(5,)`` for a chain, ``(4, 6)`` for a grid.

    Returns
    -------
    shape (prod(shape), len(shape)), in C order.
    """
    if not isinstance(shape, tuple | list) or len(shape) == 0 \
            or not all(is_integer(s) and s >= 1 for s in shape):
        raise SOMError(f"grid shape must be a non-empty tuple or list of positive ints, "
                       f"got {shape!r}")
    axes = [np.arange(int(s), dtype=np.float64) for s in shape]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(shape))


def near_square_shape(n: int) -> tuple[int, int]:
    """The 2-D grid a x b = n with a <= b closest to square (a chain 1 x n for a prime n)."""
    if not is_integer(n) or n < 1:
        raise SOMError(f"the number of nodes must be an int >= 1, got {n!r}")
    n = int(n)
    a = int(np.floor(np.sqrt(n)))
    while n % a:
        a -= 1
    return a, n // a


@dataclass(frozen=True)
class SOMSchedule:
    """Annealing of the batch map: neighbourhood width (in lattice units) and epochs."""

    n_epochs: int = 30
    sigma_start: float | None = None  # None: half the largest lattice extent
    sigma_end: float = 0.3

    def __post_init__(self) -> None:
        if not is_integer(self.n_epochs) or self.n_epochs < 1:
            raise SOMError(f"n_epochs must be an int >= 1, got {self.n_epochs!r}")
        if self.sigma_start is not None:
            _positive("sigma_start", self.sigma_start)
        _positive("sigma_end", self.sigma_end)


class SOM:
    """Batch Kohonen SOM.

    Parameters
    ----------
    topology : tuple or list of ints (a rectangular grid, e.g. ``(4, 6)`` or ``[4, 6]``)
        or array of shape (N, q) of lattice coordinates, one row per node; the
        neighbourhood is Gaussian in these coordinates.
    schedule : :class:`SOMSchedule`.
    random_state : None, int or numpy Generator.  Used only when the lattice has more
        axes than the data (q > L): the map then starts from prototypes drawn at random
        from the data.  Otherwise it starts from the data's principal plane (PCA), and
        the fit is deterministic whatever ``random_state`` is.

    Attributes
    ----------
    lattice_ : shape (N, q)
    prototypes_ : shape (N, L)
    """

    def __init__(self, topology, schedule: SOMSchedule | None = None, random_state=0) -> None:
        self.topology = topology
        self.schedule = SOMSchedule() if schedule is None else schedule
        self.random_state = random_state

    def _lattice(self) -> np.ndarray:
        topo = self.topology
        if isinstance(topo, tuple) or (
                isinstance(topo, list) and all(is_integer(s) for s in topo)):
            return grid_lattice(topo)
        try:
            lat = np.asarray(topo, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise SOMError(f"topology must be a grid shape (tuple or list of ints) or an (N, q) "
                           f"coordinate array of numbers ({exc})") from exc
        if lat.ndim != 2 or lat.shape[0] < 1 or not np.all(np.isfinite(lat)):
            raise SOMError(
                f"topology must be a grid shape (tuple or list of ints) or a finite (N, q) "
                f"coordinate array; got shape {lat.shape}"
            )
        if lat.size and float(np.max(np.abs(lat))) > MAX_ABS:
            raise SOMError(f"topology coordinates beyond {MAX_ABS:g} overflow the "
                           "neighbourhood; rescale them")
        return lat

    def fit(self, X) -> SOM:
        """Place the prototypes on the data ``X`` of shape (n, L)."""
        X = _as_data(X)
        if not isinstance(self.schedule, SOMSchedule):
            raise SOMError(f"schedule must be a SOMSchedule, got {self.schedule!r}")
        lat = self._lattice()
        n_nodes = lat.shape[0]
        if X.shape[0] < n_nodes:
            raise SOMError(f"need at least as many samples ({X.shape[0]}) as nodes ({n_nodes})")
        rng = _rng(self.random_state)
        w = _pca_init(X, lat) if lat.shape[1] <= X.shape[1] else X[rng.choice(len(X), n_nodes)]
        lat_d2 = ((lat[:, None, :] - lat[None, :, :]) ** 2).sum(-1)
        sched = self.schedule
        extent = float(np.ptp(lat, axis=0).max()) if n_nodes > 1 else 1.0
        s0 = sched.sigma_start if sched.sigma_start is not None else max(extent / 2.0, 1.0)
        n_ep = max(int(sched.n_epochs), 1)
        for epoch in range(n_ep):
            sigma = s0 * (sched.sigma_end / s0) ** (epoch / max(n_ep - 1, 1))
            bmu = self._best_match(X, w)
            h = np.exp(-lat_d2[:, bmu] / (2.0 * sigma**2))  # (N, n)
            den = h.sum(axis=1, keepdims=True)
            w = np.where(den > 1e-12, (h @ X) / np.maximum(den, 1e-12), w)
        self.lattice_ = lat
        self.prototypes_ = w
        return self

    @staticmethod
    def _best_match(X: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Index of the nearest prototype per row, shape (n,).

        Expanded about the prototypes' mean c, not the origin (which cancels
        catastrophically for data far from it): ``|x - w_r|^2 = |x - c|^2
        - 2 (x - c).(w_r - c) + |w_r - c|^2``, whose first term is the same for every
        node and is left out.
        """
        ref = w.mean(axis=0)
        wc = w - ref
        score = (X - ref) @ (-2.0 * wc).T
        score += (wc * wc).sum(1)[None, :]
        return np.argmin(score, axis=1)

    def predict(self, X) -> np.ndarray:
        """Index of the best-matching node per row of ``X`` (n, L); returns shape (n,)."""
        if not hasattr(self, "prototypes_"):
            raise SOMNotFittedError("SOM is not fitted; call fit(X) first")
        X = _as_data(X, self.prototypes_.shape[1])
        return self._best_match(X, self.prototypes_)

    def quantization_error(self, X) -> float:
        """Mean distance from each row of ``X`` to its best-matching prototype."""
        idx = self.predict(X)
        X = _as_data(X, self.prototypes_.shape[1])
        return float(np.linalg.norm(X - self.prototypes_[idx], axis=1).mean())


def _pca_init(X: np.ndarray, lat: np.ndarray) -> np.ndarray:
    """Spread the lattice over the principal plane of the data (the usual SOM start)."""
    mean = X.mean(axis=0)
    _, s, vt = np.linalg.svd(X - mean, full_matrices=False)
    q = min(lat.shape[1], s.size)  # fewer samples than lattice axes: the axes they span
    std = s[:q] / np.sqrt(max(len(X) - 1, 1))
    centred = lat[:, :q] - lat[:, :q].mean(axis=0)
    span = np.where(np.ptp(lat[:, :q], axis=0) > 0, np.ptp(lat[:, :q], axis=0), 1.0)
    return mean + (centred / span * 2.0 * std[None, :]) @ vt[:q]
