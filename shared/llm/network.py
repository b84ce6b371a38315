"""The LLM network's forward pass: node outputs (1), soft-max gating (2) and blending (3).

The parameters of a network with N nodes, L inputs and M outputs are

- ``w_in``  : shape (N, L), input prototypes w_r^(in);
- ``w_out`` : shape (N, M), output prototypes w_r^(out);
- ``A``     : shape (N, M, L), the local Jacobians A_r.

Node r answers ``y_r(x) = w_out_r + A_r (x - w_in_r)`` (eq. 1).  The network's answer is
either the best-matching node's (winner-take-all, ``beta = inf``) or the blend
``y(x) = sum_r g_r(x) y_r(x)`` with ``g_r = softmax(-beta d_r(x))`` (eqs. 2-3), where
``d_r(x) = ||x - w_in_r|| / scale``.  The distance ``scale`` makes beta dimensionless
(see :class:`~sensorimotor.llm.estimators.LLMRegressor`).
"""

from __future__ import annotations

import math

import numpy as np


def distances(X: np.ndarray, w_in: np.ndarray) -> np.ndarray:
    """Euclidean distances d_r(x).

    Computed as ``|x - c|^2 - 2 (x - c).(w_r - c) + |w_r - c|^2`` with ``c`` the mean of
    the prototypes: distances do not depend on the origin, and expanding about the
    origin itself cancels catastrophically for data far from it (a spread of 1 at an
    offset of 1e8 lost every digit).  The rounding error of d_r^2 is about
    eps (|x - c|^2 + |w_r - c|^2): small against d_r^2 unless the prototypes' own extent
    dwarfs the distances that matter (structure of size 1 spread over 1e8).

    Parameters
    ----------
    X : shape (n, L)
    w_in : shape (N, L)

    Returns
    -------
    shape (n, N)
    """
    ref = w_in.mean(axis=0)
    Xc = X - ref
    Wc = w_in - ref
    sq = Xc @ (-2.0 * Wc).T
    sq += np.einsum("nl,nl->n", Xc, Xc)[:, None]
    sq += np.einsum("rl,rl->r", Wc, Wc)[None, :]
    np.maximum(sq, 0.0, out=sq)
    return np.sqrt(sq, out=sq)


def activities(d: np.ndarray, beta: float) -> np.ndarray:
    """Soft-max activities g_r(x) of eq. (2); one-hot winner for ``beta = inf``.

    Parameters
    ----------
    d : shape (n, N), scaled distances.
    beta : inverse temperature, > 0, or ``math.inf`` for winner-take-all.

    Returns
    -------
    shape (n, N), rows summing to 1.
    """
    if math.isinf(beta):
        g = np.zeros_like(d)
        g[np.arange(d.shape[0]), np.argmin(d, axis=1)] = 1.0
        return g
    z = -beta * (d - d.min(axis=1, keepdims=True))
    g = np.exp(z)
    g /= g.sum(axis=1, keepdims=True)
    return g


def blend(
    X: np.ndarray, g: np.ndarray, w_in: np.ndarray, w_out: np.ndarray, A: np.ndarray
) -> np.ndarray:
    """Network output of eq. (3) for given activities.

    Only the nodes with non-zero activity are evaluated when g is sparse (the
    winner-take-all case), which keeps recall O(n M L) instead of O(n N M L).

    Parameters
    ----------
    X : shape (n, L)
    g : shape (n, N), activities.

    Returns
    -------
    shape (n, M)
    """
    nnz = np.count_nonzero(g, axis=1)
    if np.all(nnz == 1):
        win = np.argmax(g, axis=1)
        dx = X - w_in[win]
        return w_out[win] + np.einsum("nml,nl->nm", A[win], dx)
    offset = w_out - np.einsum("rml,rl->rm", A, w_in)  # (N, M)
    n_nodes, m_out, n_in = A.shape
    lin = (X @ A.reshape(n_nodes * m_out, n_in).T).reshape(-1, n_nodes, m_out)
    return np.einsum("nr,nrm->nm", g, lin) + g @ offset
