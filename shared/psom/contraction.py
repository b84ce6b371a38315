"""The manifold point ``w(s)`` and its Jacobian at one location, compiled (numba).

The search kernels of :mod:`sensorimotor.psom.lm` inline these functions, and numba's cache
checks only their own file: after editing this one, delete the cache
(``find shared -name '*.nbi' -delete``) or the search keeps the old code.

Why compiled and why not the outer products of :mod:`sensorimotor.psom.basis`: the
best-match search evaluates the manifold once per Levenberg-Marquardt iteration of every
query; in numpy a single evaluation is ~25 calls of a few microseconds each, far above
its arithmetic (profile of `sensorimotor bench completion`, last numpy version: 1.26 ms
per puma6 query, of which under 0.1 ms arithmetic).

The tensor-product basis (eq. 12) lets the sum ``w(s) = sum_r H(r, s) w_r`` be taken
one grid axis at a time: contracting the slowest axis of the prototype array (shape
``(n_0, ..., n_{d-1}, D)``) with the 1-D basis values ``L_0(s_0)`` leaves an array of
shape ``(n_1, ..., D)``, and so on. The gradient rides along: contracting with the
derivatives ``L_i'(s_i)`` instead, at axis i, gives ``dw/ds_i``. At level k there are
k + 1 partial sums (the value and k derivatives), each ``prod(n_k..) D`` long, so the
whole evaluation costs about ``2 N D`` multiply-adds for the first axis and a
geometrically shrinking amount for the rest (3^6 grid, D = 9: ~24k, against ~56k for
forming ``H``, ``dH`` and multiplying them by the prototypes).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def axis_factors(s, coef, dcoef, centre, half_span, shape, val, der):  # pragma: no cover
    """1-D Lagrange values and derivatives at ``s`` (d,) into ``val``, ``der`` (d, n_max).

    ``coef[i, j]`` are the coefficients (increasing powers of the scaled variable
    ``u = (s_i - centre_i) / half_span_i``) of the j-th polynomial of axis i, ``dcoef``
    those of its derivative in u; evaluated by Horner's rule.
    """
    for i in range(s.size):
        u = (s[i] - centre[i]) / half_span[i]
        n = shape[i]
        for j in range(n):
            v = coef[i, j, n - 1]
            for p in range(n - 2, -1, -1):
                v = v * u + coef[i, j, p]
            val[i, j] = v
            dv = 0.0
            for p in range(n - 2, -1, -1):
                dv = dv * u + dcoef[i, j, p]
            der[i, j] = dv / half_span[i]


@njit(cache=True, nogil=True, inline='always')
def _contract(src, n, vec, dst):  # pragma: no cover
    """``dst[m] = sum_j vec[j] src[j * M + m]`` for ``src`` of length ``n * M``.

    Written over row views: an index like ``j * M + m`` makes numba check it for
    wrap-around, which kept LLVM from vectorising the loop (measured 4.5x slower).
    """
    m_out = dst.size
    row = src[:m_out]
    a = vec[0]
    for m in range(m_out):
        dst[m] = a * row[m]
    for j in range(1, n):
        a = vec[j]
        row = src[j * m_out:(j + 1) * m_out]
        for m in range(m_out):
            dst[m] += a * row[m]


@njit(cache=True, nogil=True)
def manifold(W, shape, val, der, gradient, w, jt):  # pragma: no cover
    """``w(s)`` and, if ``gradient``, the transposed Jacobian, from the axis factors.

    Parameters
    ----------
    W : array, shape (N * D,)
        Prototypes in C order of the grid, flattened (D fastest).
    shape : int array, shape (d,)
    val, der : arrays, shape (d, n_max)
        From :func:`axis_factors`.
    gradient : bool
    w : array, shape (D,)
        Receives the manifold point.
    jt : array, shape (d, D)
        Receives ``dw_m / ds_i`` at ``jt[i, m]`` (if ``gradient``).
    """
    d = shape.size
    size = W.size
    # Scratch allocated here and the contraction inlined: LLVM then knows the arrays do
    # not alias and vectorises the loops (measured 2x faster than buffers passed in).
    # The partial sums never need more than N * D numbers (see the module notes).
    buf_a, buf_b = np.empty(size), np.empty(size)
    # Level 0 -> 1: the prototypes are the only partial sum.
    n = shape[0]
    size_next = size // n
    cur, nxt = buf_a, buf_b
    _contract(W, n, val[0], cur[:size_next])
    if gradient:
        _contract(W, n, der[0], cur[size_next:2 * size_next])
    size = size_next
    for k in range(1, d):
        n = shape[k]
        size_next = size // n
        n_sums = k + 1 if gradient else 1  # partial sums held at level k
        for t in range(n_sums):
            _contract(cur[t * size:(t + 1) * size], n, val[k],
                      nxt[t * size_next:(t + 1) * size_next])
        if gradient:
            _contract(cur[:size], n, der[k],
                      nxt[n_sums * size_next:(n_sums + 1) * size_next])
        cur, nxt = nxt, cur
        size = size_next
    # size == D now: sum 0 is the value, sum 1 + i the derivative along axis i.
    w[:] = cur[:size]
    if gradient:
        for i in range(d):
            jt[i, :] = cur[(1 + i) * size:(2 + i) * size]
