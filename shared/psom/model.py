"""The Parametrized Self-Organizing Map: a continuous associative memory (paper section 5).

A PSOM is a d-dimensional manifold in R^D through N = prod(n_i) prototypes placed on
a cartesian grid of node positions (eq. 7-9, basis eq. 12). Given a partial vector
and per-dimension weights it finds the best-match location s (eq. 10) by
Levenberg-Marquardt and returns the completed vector w(s) (eq. 11).

Where the time goes: the search runs compiled (:mod:`sensorimotor.psom.lm`), one query
at a time, large batches split over threads. The numpy version before it spent a single
query's 1.26 ms (puma6) almost all in numpy call overhead (~25 calls per LM iteration plus
the query checks); its batches spent half their time forming the basis gradient. What is
left in Python per call is the query checks and the result objects: see the README's PSOM
speed section for the last profile.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from sensorimotor.checks import MAX_ABS, as_real_array, is_integer, is_real
from sensorimotor.psom import lm, starts
from sensorimotor.psom.basis import LagrangeBasis
from sensorimotor.psom.errors import NotFittedError, PrototypeError, QueryError
from sensorimotor.psom.grid import grid_points, validate_nodes
from sensorimotor.psom.query import as_locations, named_query, prepare_queries
from sensorimotor.psom.results import BatchCompletion, Completion

PARALLEL_MIN_QUERIES = 64
"""Batches from this many queries up are split over threads (below, one thread is faster)."""

_POOL: ThreadPoolExecutor | None = None
_CACHE_LOCK = threading.Lock()


def compile_search() -> None:
    """Compile the search kernels now (or load them from numba's on-disk cache).

    The first completion on a machine compiles them, which takes 10-20 s of CPU; after
    that every process loads the cached machine code in well under a second. The PSOM
    server calls this before it announces itself, so that no query waits for the compiler.
    """
    nodes = [np.array([0.0, 1.0])]
    PSOM(nodes).fit(np.array([[0.0, 0.0], [1.0, 1.0]])).complete(np.array([0.5, np.nan]))


def _nearest(Xa: np.ndarray, Ca: np.ndarray, Wa: np.ndarray, k: int) -> np.ndarray:
    """Indices (B, k) of the k nearest nodes (compiled; see :mod:`.starts`)."""
    index = np.empty((Xa.shape[0], k), dtype=np.int64)
    starts.best_nodes(Xa, Ca, Wa, k, index)
    return index


def _pool() -> ThreadPoolExecutor:
    """The threads batches are split over: one per CPU this process may use."""
    global _POOL
    with _CACHE_LOCK:  # queries on several threads may ask for it first at once
        if _POOL is None:
            _POOL = ThreadPoolExecutor(len(os.sched_getaffinity(0)), thread_name_prefix="psom")
    return _POOL


MAX_STARTS, MAX_ITER = 10_000, 1_000_000
"""Largest n_starts and max_iter a PSOM takes (the compiled search counts in int64)."""


def _bounded_int(value, what: str, largest: int) -> int:
    """``value`` as an int in ``1..largest``, or :class:`QueryError`."""
    value = _positive_int(value, what)
    if value > largest:
        raise QueryError(f"{what} must be at most {largest}, got {value}")
    return value


def _bounds_pairs(bounds) -> list[tuple[float | None, float | None]] | None:
    """``bounds`` as (low, high) pairs of numbers or None, or :class:`QueryError`."""
    if bounds is None:
        return None
    try:
        pairs = [tuple(b) for b in bounds]
    except TypeError:
        raise QueryError("bounds must be a list of (low, high) pairs, one per grid axis") from None
    for i, pair in enumerate(pairs):
        if len(pair) != 2 or not all(v is None or (is_real(v) and not np.isnan(v))
                                     for v in pair):
            raise QueryError(f"bounds of axis {i} must be (low, high), numbers or null; "
                             f"got {pair!r}")
    return pairs


def _positive_int(value, what: str) -> int:
    """``value`` as an int >= 1, or :class:`QueryError`."""
    if not is_integer(value) or value < 1:
        raise QueryError(f"{what} must be an integer >= 1, got {value!r}")
    return int(value)


DEFAULT_MARGIN = 0.1
"""Default widening of the box for s beyond the grid's hull, as a fraction of each axis span."""


class PSOM:
    """Parametrized Self-Organizing Map.

    Parameters
    ----------
    nodes : sequence of d array-likes, axis i of shape (n_i,)
        Node positions along each axis of the grid (any distinct finite values,
        e.g. :func:`equidistant_nodes` or :func:`chebyshev_nodes`).
    margin : float, default 0.1
        The best-match search keeps s inside the grid's hull widened on each side by
        ``margin`` times the axis span: the Lagrange polynomials extrapolate poorly far
        outside the nodes. Ignored for axes given in ``bounds``.
    bounds : sequence of d (low, high) pairs, optional
        Explicit box for s; ``None`` or +-inf entries leave a side open.
    n_starts : int, default 1
        Default number of starts of the search: the best discrete nodes under the
        query's weighted distance; the completion with the lowest residual wins.
    max_iter : int, default 100
        Levenberg-Marquardt iteration limit per start.

    Attributes
    ----------
    prototypes_ : array, shape (N, D)
        Prototypes in C order of the grid (last axis fastest); set by :meth:`fit`.
    dims_ : list of str or None
        Names of the D embedding dimensions.
    lower_, upper_ : arrays, shape (d,)
        The box of the best-match search.
    """

    def __init__(self, nodes: Sequence[Sequence[float]], *, margin: float = DEFAULT_MARGIN,
                 bounds: Sequence[tuple[float | None, float | None]] | None = None,
                 n_starts: int = 1, max_iter: int = 100):
        self.nodes = validate_nodes(nodes)
        if not (is_real(margin) and np.isfinite(margin) and margin >= 0):
            raise PrototypeError(f"margin must be a finite number >= 0, got {margin!r}")
        self.margin = float(margin)
        self.bounds = _bounds_pairs(bounds)
        self.n_starts = _bounded_int(n_starts, "n_starts", MAX_STARTS)
        self.max_iter = _bounded_int(max_iter, "max_iter", MAX_ITER)
        self.basis_ = LagrangeBasis(self.nodes)
        self._grid = grid_points(self.nodes)  # (N, d) node coordinates, C order
        self.lower_, self.upper_ = self._box()

    # -- construction -------------------------------------------------------------------------
    def _box(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.array([t.min() for t in self.nodes]) - self.margin * 2 * self.basis_.half_span
        hi = np.array([t.max() for t in self.nodes]) + self.margin * 2 * self.basis_.half_span
        if self.bounds is not None:
            if len(self.bounds) != self.d:
                raise QueryError(f"bounds must give {self.d} (low, high) pairs")
            for i, (b_lo, b_hi) in enumerate(self.bounds):
                lo[i] = -np.inf if b_lo is None else float(b_lo)
                hi[i] = np.inf if b_hi is None else float(b_hi)
                if not lo[i] < hi[i]:
                    raise QueryError(f"bounds of axis {i}: low must be below high")
        return lo, hi

    def fit(self, prototypes, dims: Sequence[str] | None = None) -> PSOM:
        """Attach the prototypes ``w_r`` (paper eq. 7).

        Parameters
        ----------
        prototypes : array-like, shape (N, D) or (n_1, ..., n_d, D)
            One prototype per grid node in C order (last axis fastest).
        dims : sequence of D str, optional
            Names of the embedding dimensions (unique).

        Returns
        -------
        self
        """
        # A copy, always: the model must not change when the caller reuses its array.
        W = np.array(as_real_array(prototypes, PrototypeError, "prototypes must be real numbers"),
                     dtype=float, order="C")
        N = int(np.prod(self.grid_shape))
        if W.ndim == self.d + 1 and W.shape[:-1] == self.grid_shape:
            W = W.reshape(N, W.shape[-1])
        if W.ndim != 2 or W.shape[0] != N or W.shape[1] < 1:
            raise PrototypeError(f"prototypes must have shape ({N}, D) for a grid of shape "
                                 f"{self.grid_shape}, got {W.shape}")
        if not np.all(np.isfinite(W)):
            raise PrototypeError("prototypes must be finite (found NaN or inf)")
        if float(np.max(np.abs(W))) > MAX_ABS:
            raise PrototypeError(f"prototypes hold values beyond {MAX_ABS:g}, where the "
                                 "search's squared distances overflow; rescale them")
        if dims is not None:
            if isinstance(dims, str) or not isinstance(dims, Sequence | np.ndarray):
                raise PrototypeError(f"dims must be a list of {W.shape[1]} names, got {dims!r}")
            dims = [str(n) for n in dims]
            if len(dims) != W.shape[1] or len(set(dims)) != len(dims):
                raise PrototypeError(f"dims must be {W.shape[1]} unique names, got {dims}")
        self.prototypes_ = W
        self.dims_ = dims
        self._w_flat = self.prototypes_.ravel()
        self._spread = W.var(axis=0)  # the values' scale per dimension, for the search
        self._restricted_cache: dict[bytes, np.ndarray] = {}
        return self

    def __getstate__(self) -> dict:
        """The model without its search cache: the cache is derived, can hold 8 copies of
        the prototypes' columns, and other threads may be adding to it while this runs."""
        state = self.__dict__.copy()  # one C-level copy: atomic under the GIL
        state.pop("_restricted_cache", None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if "prototypes_" in state:
            self._restricted_cache = {}

    # -- shape ----------------------------------------------------------------------------------
    @property
    def d(self) -> int:
        """Intrinsic dimension of the manifold (number of grid axes)."""
        return len(self.nodes)

    @property
    def D(self) -> int:
        """Embedding dimension."""
        return self._prototypes().shape[1]

    @property
    def grid_shape(self) -> tuple[int, ...]:
        return self.basis_.shape

    def _prototypes(self) -> np.ndarray:
        if not hasattr(self, "prototypes_"):
            raise NotFittedError("this PSOM has no prototypes yet; call fit(prototypes) first")
        return self.prototypes_

    # -- the manifold ---------------------------------------------------------------------------
    def value(self, s) -> np.ndarray:
        """The manifold point ``w(s)``: shape (D,) for s (d,), (B, D) for s (B, d)."""
        W = self._prototypes()
        S, single = as_locations(s, self.d)
        if S.shape[0] == 0:
            return np.empty((0, W.shape[1]))
        H, _ = self.basis_.evaluate(S, gradient=False)
        w = H @ W
        return w[0] if single else w

    def jacobian(self, s) -> np.ndarray:
        """The analytic Jacobian ``dw/ds``: shape (D, d) for s (d,), (B, D, d) for s (B, d)."""
        W = self._prototypes()
        S, single = as_locations(s, self.d)
        if S.shape[0] == 0:
            return np.empty((0, W.shape[1], self.d))
        _, dH = self.basis_.evaluate(S)  # (d, B, N)
        J = (dH @ W).transpose(1, 2, 0)
        return J[0] if single else J

    # -- associative completion -----------------------------------------------------------------
    def best_nodes(self, X: np.ndarray, C: np.ndarray, k: int = 1) -> np.ndarray:
        """Indices (B, k) of the k nodes nearest under the weighted distance, best first.

        ``X``, ``C``: (B, D) queries and weights, checked as in :meth:`complete_batch`.
        """
        W = self._prototypes()
        X, C, _ = prepare_queries(X, C, None, W.shape[1], self.d, self.dims_)
        k = min(_positive_int(k, "k"), self._grid.shape[0])
        if X.shape[0] == 0:
            return np.empty((0, k), dtype=np.int64)
        active = (C > 0).any(axis=0)
        return _nearest(np.ascontiguousarray(X[:, active]), np.ascontiguousarray(C[:, active]),
                        self._restricted(active), k)

    def node_positions(self, index: np.ndarray) -> np.ndarray:
        """Grid coordinates s of flat node indices, shape index.shape + (d,)."""
        self._prototypes()
        index = np.asarray(index)
        n = self._grid.shape[0]
        if index.dtype.kind not in "iu" or index.size and not (0 <= index.min()
                                                               and index.max() < n):
            raise QueryError(f"node indices must be integers in 0..{n - 1}")
        return self._grid[index]

    def complete_batch(self, X, C=None, S0=None, n_starts: int | None = None,
                       n_threads: int | None = None) -> BatchCompletion:
        """Complete B partial vectors at once (vectorized; no Python loop per query).

        Parameters
        ----------
        X : array-like, shape (B, D)
            Query vectors, NaN (or None) where a component is missing.
        C : array-like, shape (B, D) or (D,), optional
            Weights ``c_i >= 0``; default 1 where given, 0 where missing (eq. 11).
        S0 : array-like, shape (B, d) or (d,), optional
            Start of the search; default: the best discrete node.
        n_starts : int, optional
            Start from the k best discrete nodes (and S0, if given, in place of the
            first) and keep the lowest residual. Default: the model's ``n_starts``.
        n_threads : int, optional
            Threads to split the batch over; default: one per CPU this process may use
            for batches of :data:`PARALLEL_MIN_QUERIES` or more, else 1.

        Returns
        -------
        BatchCompletion
            A query far outside the prototypes' range (e.g. 1e170 for values of order 1)
            overflows: its residual is inf or NaN and ``converged`` is False.
        """
        W = self._prototypes()
        X, C, S0 = prepare_queries(X, C, S0, W.shape[1], self.d, self.dims_)
        B = X.shape[0]
        k = self.n_starts if n_starts is None else _bounded_int(n_starts, "n_starts", MAX_STARTS)
        k = min(k, W.shape[0])
        result = BatchCompletion(
            x=np.empty((B, W.shape[1])), s=np.empty((B, self.d)), residual=np.empty(B),
            iterations=np.empty(B, dtype=np.int64), converged=np.empty(B, dtype=bool),
            underdetermined=(C > 0).sum(axis=1) < self.d)
        if B == 0:
            return result
        if n_threads is None:
            n_threads = len(os.sched_getaffinity(0)) if B >= PARALLEL_MIN_QUERIES else 1
        self._solve(X, C, S0, k, min(_positive_int(n_threads, "n_threads"), B), result)
        finite = np.isfinite(result.residual) & np.isfinite(result.x).all(axis=1)
        np.logical_and(result.converged, finite, out=result.converged)  # overflow: not converged
        return result

    def _solve(self, X: np.ndarray, C: np.ndarray, S0: np.ndarray | None, k: int,
               n_threads: int, out: BatchCompletion) -> None:
        """Run the compiled search on every query, into ``out``; big batches on threads."""
        active = (C > 0).any(axis=0)  # only weighted dimensions enter the search
        Wa = self._restricted(active)
        Xa, Ca = np.ascontiguousarray(X[:, active]), np.ascontiguousarray(C[:, active])
        spread = np.ascontiguousarray(self._spread[active])
        b, opts = self.basis_, lm.LMOptions(max_iter=self.max_iter).as_array()

        def run(lo: int, hi: int) -> None:
            s0 = self._grid[_nearest(Xa[lo:hi], Ca[lo:hi], Wa, k)]  # (b, k, d)
            if S0 is not None:
                s0[:, 0, :] = S0[lo:hi]
            lm.solve(Xa[lo:hi], Ca[lo:hi], s0, self.lower_, self.upper_, opts,
                     b.coef, b.dcoef, b.centre, b.half_span, b.shape_array, Wa, spread,
                     self._w_flat,
                     out.x[lo:hi], out.s[lo:hi], out.residual[lo:hi], out.iterations[lo:hi],
                     out.converged[lo:hi])

        B = X.shape[0]
        if n_threads == 1:
            run(0, B)
        else:
            edges = np.linspace(0, B, n_threads + 1).astype(int)
            first, *rest = zip(edges[:-1], edges[1:], strict=True)
            futures = [_pool().submit(run, lo, hi) for lo, hi in rest]
            run(*first)  # this thread takes a share too
            for future in futures:
                future.result()

    def _restricted(self, active: np.ndarray) -> np.ndarray:
        """The prototypes' weighted columns, flattened (N * Da,); the last few are kept."""
        key = active.tobytes()
        Wa = self._restricted_cache.get(key)
        if Wa is None:
            Wa = np.ascontiguousarray(self.prototypes_[:, active]).ravel()
            with _CACHE_LOCK:  # the PSOM server completes on several threads at once
                if len(self._restricted_cache) >= 8:
                    self._restricted_cache.pop(next(iter(self._restricted_cache)))
                self._restricted_cache[key] = Wa
        return Wa

    def complete(self, x, c=None, s0=None, n_starts: int | None = None) -> Completion:
        """Complete one partial vector, as :meth:`complete_batch` does a batch.

        Parameters
        ----------
        x : array-like, shape (D,)
            The query, NaN (or None) where a component is missing.
        c : array-like, shape (D,), optional
            Weights ``c_i >= 0``; default 1 where given, 0 where missing (eq. 11).
        s0 : array-like, shape (d,), optional
            Start of the search; default: the best discrete node.
        n_starts : int, optional
            Start from this many best discrete nodes; default: the model's ``n_starts``.

        Returns
        -------
        Completion
            ``x`` (D,) the completed vector, ``s`` (d,) its manifold location, the
            weighted ``residual``, ``iterations``, whether it ``converged`` and whether it
            was ``underdetermined`` (see :class:`~sensorimotor.psom.Completion`).
        """
        # Lists go through the object path (None = missing, booleans refused); arrays stay
        # arrays, so a float query skips the per-element checks of the object path.
        X = x[None] if isinstance(x, np.ndarray) else np.asarray([x], dtype=object)
        if X.ndim != 2:
            raise QueryError(f"x must be one vector of {self.D} components, "
                             f"got shape {X.shape[1:]}")
        c = None if c is None else [c]
        s0 = None if s0 is None else [s0]
        return self.complete_batch(X, c, s0, n_starts)[0]

    def named_query(self, given: Mapping[str, float] | None = None,
                    weights: Mapping[str, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(x, c) from targets and weights keyed by dimension name; see :func:`named_query`."""
        self._prototypes()
        return named_query(given, weights, self.dims_)

    # -- persistence ----------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """The model as a portable JSON-ready document; see :mod:`sensorimotor.psom.io`."""
        from sensorimotor.psom.io import to_dict

        return to_dict(self)

    @classmethod
    def from_dict(cls, doc: Mapping) -> PSOM:
        """The model of a :meth:`to_dict` document (checked; ``ModelFormatError`` if not)."""
        from sensorimotor.psom.io import from_dict

        return from_dict(doc)

    def save(self, path) -> None:
        """Write :meth:`to_dict`'s document to ``path`` as strict JSON."""
        from sensorimotor.psom.io import save

        save(self, path)

    @classmethod
    def load(cls, path) -> PSOM:
        """The model saved at ``path`` by :meth:`save`."""
        from sensorimotor.psom.io import load

        return load(path)

    def content_hash(self) -> str:
        """``sha256:<hex>`` of everything that decides the answers (nodes, prototypes, names,
        search options)."""
        from sensorimotor.psom.io import content_hash

        return content_hash(self)
