"""The discrete best match (paper eq. 10 over the nodes only): where each search starts.

Compiled (numba) rather than written as ``|x|^2 - 2 x W^T + |W|^2`` in numpy: that GEMM is
where OpenBLAS starts its threads (from about 40 queries up), which on a busy 2-core
machine cost ~14 ms per batch, ten times the whole search of 40 queries (measured).
The distance here is summed directly, ``sum_i c_i (x_i - w_ri)^2``, which also loses
nothing to cancellation.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def best_nodes(X, C, W, k, out):  # pragma: no cover
    """Indices of the k nodes nearest to each query, best first (ties: lower index).

    Parameters
    ----------
    X, C : arrays, shape (B, Da)
        Targets and weights; a component with weight 0 is skipped (it may be NaN).
    W : array, shape (N * Da,)
        Prototypes (restricted to the same Da dimensions), flattened.
    k : int
        How many nodes, ``1 <= k <= N``.
    out : int array, shape (B, k)
        Receives the indices.
    """
    B, Da = X.shape
    N = W.size // Da
    best = np.empty(k)  # distances of the k best so far, ascending
    for b in range(B):
        n_best = 0
        for r in range(N):
            row = W[r * Da:(r + 1) * Da]
            acc = 0.0
            for m in range(Da):
                if C[b, m] > 0:
                    diff = X[b, m] - row[m]
                    acc += C[b, m] * diff * diff
            if n_best == k and not acc < best[k - 1]:
                continue
            # insert r, keeping ties in index order (a later equal distance goes after)
            j = min(n_best, k - 1)
            while j > 0 and best[j - 1] > acc:
                best[j] = best[j - 1]
                out[b, j] = out[b, j - 1]
                j -= 1
            best[j] = acc
            out[b, j] = r
            n_best = min(n_best + 1, k)
