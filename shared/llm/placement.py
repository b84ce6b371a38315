"""Placement of the input prototypes w_r^(in): random subset, k-means (LBG) or SOM."""

from __future__ import annotations

import numpy as np
from sklearn.cluster import KMeans
from threadpoolctl import threadpool_limits

from sensorimotor.llm.errors import EmptyDataError, InvalidParameterError
from sensorimotor.som import SOM, SOMSchedule, near_square_shape

PLACEMENTS = ("kmeans", "som", "random")


def place_prototypes(
    X: np.ndarray,
    n_nodes: int,
    method: str,
    rng: np.random.Generator,
    som_topology=None,
    som_epochs: int = 30,
) -> np.ndarray:
    """Choose ``n_nodes`` input prototypes for the data ``X``.

    Parameters
    ----------
    X : shape (n, L), n >= n_nodes.
    method : ``"random"`` (a random subset of the rows), ``"kmeans"`` (that subset
        refined by Lloyd/LBG iterations, scikit-learn's KMeans) or ``"som"`` (a batch
        Kohonen map on ``som_topology``; default a near-square grid of n_nodes).
    rng : the generator that seeds every random choice.

    Returns
    -------
    shape (n_nodes, L)
    """
    if method not in PLACEMENTS:
        raise InvalidParameterError(f"placement must be one of {PLACEMENTS}, got {method!r}")
    if X.shape[0] < n_nodes:
        raise EmptyDataError(
            f"{n_nodes} nodes need at least {n_nodes} training samples, got {X.shape[0]}; "
            "use fewer nodes or more data."
        )
    seed = int(rng.integers(2**31 - 1))
    if method == "random":
        return X[rng.choice(X.shape[0], n_nodes, replace=False)].copy()
    if method == "kmeans":
        if n_nodes == 1:
            return X.mean(axis=0, keepdims=True)
        km = KMeans(n_clusters=n_nodes, init="random", n_init=3, random_state=seed)
        # one thread: KMeans' OpenMP pool oversubscribes a busy machine (1 s instead of 5 ms)
        with threadpool_limits(limits=1):
            return km.fit(X).cluster_centers_.astype(np.float64)
    topology = som_topology if som_topology is not None else near_square_shape(n_nodes)
    som = SOM(topology, SOMSchedule(n_epochs=som_epochs), random_state=seed).fit(X)
    if som.prototypes_.shape[0] != n_nodes:
        raise InvalidParameterError(
            f"som_topology has {som.prototypes_.shape[0]} nodes but n_nodes={n_nodes}"
        )
    return som.prototypes_
