"""Learned regression peers of the PSOM: kNN, MLP, GP (scikit-learn) and GMR (``gmr``).

Generic on purpose: every peer sees exactly ``(X_train, Y_train)`` (the PSOM's own samples,
arranged in the mapping direction the experiment asks for) and predicts ``Y`` for
``X_test``. Inputs are standardized, outputs standardized where the method benefits.
Each peer gets a fair, cheap model selection on its training set only:

- ``knn``: k-nearest neighbours, distance-weighted, k chosen by 3-fold cross-validation;
- ``mlp``: multilayer perceptron 2 x 64 tanh units, L-BFGS, up to 10000 iterations;
- ``gp``: Gaussian-process regression, constant x anisotropic RBF + white noise kernel,
  hyperparameters by maximum marginal likelihood (2 restarts up to 300 samples, else none:
  each likelihood evaluation costs O(n^3));
- ``gmr``: Gaussian mixture regression on the joint ``[X, Y]`` (EM, k-means++ start, OAS
  shrinkage), number of components (1 to 16) chosen by 3-fold cross-validation, conditioned
  on ``X``.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sensorimotor.errors import InvalidInputError

PEER_METHODS = ("knn", "mlp", "gp", "gmr")
METHOD_LABELS = {
    "knn": "k-nearest neighbours (scikit-learn)",
    "mlp": "multilayer perceptron 2x64 (scikit-learn)",
    "gp": "Gaussian process, ARD RBF (scikit-learn)",
    "gmr": "Gaussian mixture regression (gmr)",
}


@dataclass
class PeerPrediction:
    """What one peer predicted and how long it took.

    ``Y_pred`` has shape (n_test, n_outputs); ``params`` records the selected hyperparameters.
    """

    method: str
    Y_pred: np.ndarray
    fit_seconds: float
    predict_seconds_per_query: float
    train_samples: int
    params: dict = field(default_factory=dict)


def _standardize(X_train: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mean = X_train.mean(axis=0)
    std = X_train.std(axis=0)
    return mean, np.where(std > 1e-12, std, 1.0)


def _kfold_rmse(fit_predict: Callable, X: np.ndarray, Y: np.ndarray, seed: int,
                folds: int = 3) -> float:
    order = np.random.default_rng(seed).permutation(len(X))
    sq = 0.0
    for k in range(folds):
        test = order[k::folds]
        train = np.setdiff1d(order, test)
        sq += float(((fit_predict(X[train], Y[train], X[test]) - Y[test]) ** 2).sum())
    return np.sqrt(sq / Y.size)


def _knn(X, Y, seed):
    from sklearn.neighbors import KNeighborsRegressor

    def fp(k):
        def fit_predict(a, b, c):
            return KNeighborsRegressor(n_neighbors=k, weights="distance").fit(a, b).predict(c)

        return fit_predict

    ks = [k for k in (1, 2, 3, 4, 6, 8, 12) if k <= (2 * len(X)) // 3]
    best = min(ks, key=lambda k: _kfold_rmse(fp(k), X, Y, seed))
    model = KNeighborsRegressor(n_neighbors=best, weights="distance").fit(X, Y)
    return model.predict, {"n_neighbors": best}


def _mlp(X, Y, seed):
    from sklearn.neural_network import MLPRegressor

    model = MLPRegressor(hidden_layer_sizes=(64, 64), activation="tanh", solver="lbfgs", alpha=1e-6,
                         max_iter=10000, tol=1e-10, random_state=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ConvergenceWarning at max_iter is expected
        model.fit(X, Y)
    return model.predict, {"hidden": [64, 64], "alpha": 1e-6, "iterations": model.n_iter_}


def _gp(X, Y, seed):
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    kernel = ConstantKernel(1.0, (1e-3, 1e3)) * RBF(np.ones(X.shape[1]), (1e-2, 1e3)) + \
        WhiteKernel(1e-6, (1e-12, 1e-1))
    restarts = 2 if len(X) <= 300 else 0
    model = GaussianProcessRegressor(kernel=kernel, normalize_y=True,
                                     n_restarts_optimizer=restarts, random_state=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # bound warnings of the hyperparameter search
        model.fit(X, Y)
    return model.predict, {"kernel": str(model.kernel_)}


def _gmm(a: np.ndarray, b: np.ndarray, k: int, seed: int):
    from gmr import GMM

    gmm = GMM(n_components=k, random_state=seed)
    gmm.from_samples(np.hstack([a, b]), init_params="kmeans++",
                     oracle_approximating_shrinkage=True)
    inputs = np.arange(a.shape[1])
    return lambda c: gmm.predict(inputs, c)


def _gmr(X, Y, seed):
    dim = X.shape[1] + Y.shape[1]
    ks = [k for k in (1, 2, 4, 8, 16) if k * (dim + 1) <= (2 * len(X)) // 3] or [1]
    scores = {k: _kfold_rmse(lambda a, b, c, k=k: _gmm(a, b, k, seed)(c), X, Y, seed)
              for k in ks}
    best = min(scores, key=scores.get)
    return _gmm(X, Y, best, seed), {"n_components": best}


_PEERS = {"knn": _knn, "mlp": _mlp, "gp": _gp, "gmr": _gmr}


def fit_predict(method: str, X_train: np.ndarray, Y_train: np.ndarray, X_test: np.ndarray,
                seed: int = 0) -> PeerPrediction:
    """Train peer ``method`` on ``(X_train, Y_train)`` and predict ``Y`` for ``X_test``.

    Parameters
    ----------
    method : {"knn", "mlp", "gp", "gmr"}
    X_train : array, shape (n_train, n_inputs)
    Y_train : array, shape (n_train, n_outputs)
    X_test : array, shape (n_test, n_inputs)
    seed : int
        Seed of every random choice (folds, initial weights, EM start).

    Returns
    -------
    PeerPrediction
        ``Y_pred`` of shape (n_test, n_outputs), in the units of ``Y_train``.
    """
    if method not in _PEERS:
        raise InvalidInputError(f"unknown peer {method!r}; use one of {', '.join(_PEERS)}")
    X_train, Y_train, X_test = (np.asarray(a, dtype=float) for a in (X_train, Y_train, X_test))
    if X_train.ndim != 2 or Y_train.ndim != 2 or len(X_train) != len(Y_train):
        raise InvalidInputError(
            f"X_train (n, k) and Y_train (n, m) must be 2-D with equal n, got "
            f"{X_train.shape} and {Y_train.shape}"
        )
    if X_test.ndim != 2 or X_test.shape[1] != X_train.shape[1]:
        raise InvalidInputError(f"X_test must have shape (n, {X_train.shape[1]}), "
                                f"got {X_test.shape}")
    from threadpoolctl import threadpool_limits  # installed with scikit-learn

    mx, sx = _standardize(X_train)
    my, sy = _standardize(Y_train)
    # One BLAS thread: these are small matrices, and on a shared 2-core machine OpenBLAS
    # threads spin against each other (MLP fit measured 154 s CPU with 2 threads, 4.8 s with 1).
    with threadpool_limits(limits=1):
        t0 = time.perf_counter()
        predict, params = _PEERS[method]((X_train - mx) / sx, (Y_train - my) / sy, seed)
        t1 = time.perf_counter()
        Yz = np.asarray(predict((X_test - mx) / sx)).reshape(len(X_test), -1)
        t2 = time.perf_counter()
    return PeerPrediction(method=method, Y_pred=Yz * sy + my, fit_seconds=t1 - t0,
                          predict_seconds_per_query=(t2 - t1) / max(len(X_test), 1),
                          train_samples=len(X_train), params=params)
