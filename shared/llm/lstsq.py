"""Direct least-squares fit of all w_r^(out) and A_r for fixed prototypes (weighted ridge).

For fixed w_in and activities g (n, N) the output (3) is linear in the parameters
``c_r = w_out_r - A_r w_in_r`` and ``A_r``:

    y(x) = sum_r g_r(x) (c_r + A_r x).

Two fits are offered:

- ``"joint"``: minimise ``sum_n ||y_n - y(x_n)||^2 + ridge * sum_r ||A_r||^2`` over all
  nodes at once; the exact least-squares optimum of the blended output.  Its normal
  matrix has N (L+1) rows, so it is used up to ``JOINT_MAX_PARAMS``.
- ``"local"``: each node alone minimises ``sum_n g_nr ||y_n - c_r - A_r x_n||^2 +
  ridge ||A_r||^2``, a weighted ridge regression per node with the activities as weights
  (the mixture-of-experts fit).  It costs N solves of size min(n, L) and equals the
  joint fit for winner-take-all activities.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

JOINT_MAX_PARAMS = 3000
_OFFSET_RIDGE = 1e-9


def _solve(gram: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    try:
        return scipy.linalg.solve(gram, rhs, assume_a="pos")
    except (np.linalg.LinAlgError, scipy.linalg.LinAlgError):
        return np.linalg.lstsq(gram, rhs, rcond=None)[0]


def _penalty(n_in: int, ridge: float, weight: float) -> np.ndarray:
    pen = np.full(n_in + 1, ridge)
    pen[0] = _OFFSET_RIDGE * max(weight, 1.0)
    return pen


def weighted_ridge(
    dx: np.ndarray, Y: np.ndarray, w: np.ndarray, ridge: float
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted ridge regression ``Y ~ b + dx A^T`` with an unpenalised offset ``b``.

    Minimises ``sum_n w_n ||y_n - b - A dx_n||^2 + ridge ||A||^2`` by centring on the
    weighted means (which absorbs the offset) and solving the smaller of the primal
    (L x L) and dual (n x n) systems; both give the same A.

    Parameters
    ----------
    dx : shape (n, L); Y : shape (n, M); w : shape (n,), positive weights.

    Returns
    -------
    ``(b (M,), A (M, L))``
    """
    sw = float(w.sum())
    mx = w @ dx / sw
    my = w @ Y / sw
    sq = np.sqrt(w)[:, None]
    Xs = (dx - mx) * sq
    Ys = (Y - my) * sq
    n, n_in = Xs.shape
    if n < n_in:  # dual: A^T = Xs^T (Xs Xs^T + ridge I)^-1 Ys
        gram = Xs @ Xs.T
        gram[np.diag_indices_from(gram)] += ridge
        At = Xs.T @ _solve(gram, Ys)
    else:
        gram = Xs.T @ Xs
        gram[np.diag_indices_from(gram)] += ridge
        At = _solve(gram, Xs.T @ Ys)
    return my - mx @ At, At.T


def fit_local(
    X: np.ndarray, Y: np.ndarray, g: np.ndarray, w_in: np.ndarray, ridge: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per-node weighted ridge; returns ``(w_out (N, M), A (N, M, L))``.

    A node with no activity above 1e-12 on any sample gets the mean output and A = 0,
    as the adaptive rules' start gives an empty Voronoi cell.

    Parameters
    ----------
    X : shape (n, L); Y : shape (n, M); g : shape (n, N) activities; w_in : shape (N, L).
    """
    n, n_in = X.shape
    n_nodes = w_in.shape[0]
    m_out = Y.shape[1]
    w_out = np.empty((n_nodes, m_out))
    A = np.empty((n_nodes, m_out, n_in))
    for r in range(n_nodes):
        sel = g[:, r] > 1e-12
        if not sel.any():  # a node no sample reaches (e.g. a duplicate prototype under
            w_out[r], A[r] = Y.mean(axis=0), 0.0  # winner-take-all): the mean, flat
            continue
        w_out[r], A[r] = weighted_ridge(X[sel] - w_in[r], Y[sel], g[sel, r], ridge)
    return w_out, A


def fit_joint(
    X: np.ndarray, Y: np.ndarray, g: np.ndarray, w_in: np.ndarray, ridge: float
) -> tuple[np.ndarray, np.ndarray]:
    """Joint ridge fit of the blended output; returns ``(w_out (N, M), A (N, M, L))``.

    Each node's block uses the local coordinates x - w_in_r, so the ridge term shrinks
    A_r towards zero without biasing w_out_r, exactly as in :func:`fit_local`.
    """
    n, n_in = X.shape
    n_nodes = w_in.shape[0]
    m_out = Y.shape[1]
    k = n_in + 1
    phi = np.empty((n, n_nodes, k))
    phi[:, :, 0] = g
    phi[:, :, 1:] = g[:, :, None] * (X[:, None, :] - w_in[None, :, :])
    phi = phi.reshape(n, n_nodes * k)
    gram = phi.T @ phi
    pen = np.tile(_penalty(n_in, ridge, n / n_nodes), n_nodes)
    gram[np.diag_indices_from(gram)] += pen
    theta = _solve(gram, phi.T @ Y).reshape(n_nodes, k, m_out)
    return theta[:, 0, :].copy(), np.transpose(theta[:, 1:, :], (0, 2, 1)).copy()


def fit_outputs(
    X: np.ndarray, Y: np.ndarray, g: np.ndarray, w_in: np.ndarray, ridge: float, mode: str
) -> tuple[np.ndarray, np.ndarray]:
    """Dispatch to :func:`fit_joint` or :func:`fit_local` (``mode`` "joint", "local", "auto")."""
    if mode == "auto":
        sparse = bool(np.all(np.count_nonzero(g, axis=1) == 1))
        mode = "local" if sparse or w_in.shape[0] * (X.shape[1] + 1) > JOINT_MAX_PARAMS else "joint"
    if mode == "joint":
        return fit_joint(X, Y, g, w_in, ridge)
    return fit_local(X, Y, g, w_in, ridge)
