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

from dataclasses import dataclass

import numpy as np

from sensorimotor.errors import InvalidInputError


class SOMError(InvalidInputError):
    """A SOM argument (topology, data, schedule) is invalid."""


def grid_lattice(shape: tuple[int, ...]) -> np.ndarray:
    """Integer lattice coordinates of a rectangular grid.

    Parameters
    ----------
    shape : the grid size per lattice axis, e.g. ``(5,)`` for a chain, ``(4, 6)`` for a grid.

    Returns
    -------
    shape (prod(shape), len(shape)), in C order.
    """
    if len(shape) == 0 or any(int(s) < 1 for s in shape):
        raise SOMError(f"grid shape must be a non-empty tuple of positive ints, got {shape!r}")
    axes = [np.arange(int(s), dtype=np.float64) for s in shape]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(shape))


def near_square_shape(n: int) -> tuple[int, int]:
    """The 2-D grid a x b = n with a <= b closest to square (a chain 1 x n for a prime n)."""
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


class SOM:
    """Batch Kohonen SOM.

    Parameters
    ----------
    topology : tuple of ints (rectangular grid) or array of shape (N, q) of lattice
        coordinates, one row per node; the neighbourhood is Gaussian in these coordinates.
    schedule : :class:`SOMSchedule`.
    random_state : int or numpy Generator, for the initialisation.

    Attributes
    ----------
    lattice_ : shape (N, q)
    prototypes_ : shape (N, L)
    """

    def __init__(self, topology, schedule: SOMSchedule | None = None, random_state=0) -> None:
        self.topology = topology
        self.schedule = schedule or SOMSchedule()
        self.random_state = random_state

    def _lattice(self) -> np.ndarray:
        if isinstance(self.topology, tuple):
            return grid_lattice(self.topology)
        lat = np.asarray(self.topology, dtype=np.float64)
        if lat.ndim != 2 or lat.shape[0] < 1 or not np.all(np.isfinite(lat)):
            raise SOMError(
                f"topology must be a grid shape tuple or a finite (N, q) coordinate array; "
                f"got shape {lat.shape}"
            )
        return lat

    def fit(self, X) -> SOM:
        """Place the prototypes on the data ``X`` of shape (n, L)."""
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[0] == 0 or not np.all(np.isfinite(X)):
            raise SOMError(f"X must be a non-empty finite (n, L) array, got shape {X.shape}")
        lat = self._lattice()
        n_nodes = lat.shape[0]
        if X.shape[0] < n_nodes:
            raise SOMError(f"need at least as many samples ({X.shape[0]}) as nodes ({n_nodes})")
        rng = np.random.default_rng(self.random_state)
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
        d2 = (X * X).sum(1)[:, None] - 2.0 * X @ w.T + (w * w).sum(1)[None, :]
        return np.argmin(d2, axis=1)

    def predict(self, X) -> np.ndarray:
        """Index of the best-matching node per row of ``X`` (n, L); returns shape (n,)."""
        if not hasattr(self, "prototypes_"):
            raise SOMError("SOM is not fitted; call fit(X) first")
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.prototypes_.shape[1]:
            raise SOMError(f"X must have shape (n, {self.prototypes_.shape[1]}), got {X.shape}")
        return self._best_match(X, self.prototypes_)

    def quantization_error(self, X) -> float:
        """Mean distance from each row of ``X`` to its best-matching prototype."""
        idx = self.predict(X)
        return float(np.linalg.norm(np.asarray(X, float) - self.prototypes_[idx], axis=1).mean())


def _pca_init(X: np.ndarray, lat: np.ndarray) -> np.ndarray:
    """Spread the lattice over the principal plane of the data (the usual SOM start)."""
    mean = X.mean(axis=0)
    q = lat.shape[1]
    _, s, vt = np.linalg.svd(X - mean, full_matrices=False)
    std = s[:q] / np.sqrt(max(len(X) - 1, 1))
    centred = lat - lat.mean(axis=0)
    span = np.where(np.ptp(lat, axis=0) > 0, np.ptp(lat, axis=0), 1.0)
    return mean + (centred / span * 2.0 * std[None, :]) @ vt[:q]
