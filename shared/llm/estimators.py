"""LLM networks as estimators: :class:`LLMRegressor` and :class:`LLMClassifier`.

When to use which fit (16 nodes, beta 2, on the smooth 2-D -> 2-D map of
``tests/shared/test_llm.py`` with 2000 samples, and in ``sensorimotor reproduce objects``):

- ``"lstsq"`` is the default: for fixed prototypes it gives the optimum of the
  (ridge-regularised) squared error in one solve, 10-100x faster than the adaptive
  epochs (0.07 s against 2 s), deterministic, and with no learning rates to tune; with
  k-means prototypes it beat the adaptive rules (test RMSE 0.030 against 0.035), and on
  the colour toy-piece jets (accuracy 0.990 against 0.984); on the grey jets the
  adaptive rules scored 0.982 against 0.974 on the test views, though cross-validation
  on the 200 training views preferred lstsq (0.985 against 0.980).  It needs all data at once
  and, in joint mode, a system of N (L+1) unknowns (the local mode scales to any N).
- ``"adaptive"`` (rules 4-6) also moves the input prototypes, so it wins when the
  placement is poor (a random subset of the data: RMSE 0.027 against 0.035 for
  lstsq), and it is the only choice for streamed or drifting data, where it keeps
  learning sample by sample in constant memory.  Its result depends on the
  learning-rate schedule and epochs.
- ``"both"`` (lstsq start, adaptive epochs, lstsq polish) combined the two on the
  smooth map (RMSE 0.023 with random placement) at the cost of the adaptive epochs.
"""

from __future__ import annotations

import inspect
from dataclasses import asdict

import numpy as np

from sensorimotor.checks import is_integer, is_real
from sensorimotor.llm import lstsq, network
from sensorimotor.llm.adaptive import AdaptiveSchedule, Params, adapt
from sensorimotor.llm.errors import (
    InputScaleError,
    InvalidParameterError,
    NotFittedError,
    ShapeMismatchError,
)
from sensorimotor.llm.placement import PLACEMENTS, place_prototypes
from sensorimotor.llm.validation import (
    as_generator,
    as_labels,
    as_matrix,
    check_int,
    check_real,
    check_scale,
    same_rows,
)

FIT_METHODS = ("lstsq", "adaptive", "both")
LSTSQ_MODES = ("auto", "joint", "local")
CONSTANT_RTOL = 1e-12
"""A feature is constant when its std is at most this fraction of its |mean| (or 0)."""


def _check_beta(name: str, beta: float) -> float:
    beta = check_real(name, beta, allow_inf=True)
    if not (beta > 0.0):
        raise InvalidParameterError(
            f"{name} must be > 0 (math.inf for winner-take-all), got {beta}"
        )
    return beta


class LLMRegressor:
    """Local Linear Map network for continuous outputs (paper eqs. 1-6).

    Parameters
    ----------
    n_nodes : number of nodes N.
    beta_train, beta_recall : inverse temperatures of eq. (2) used while fitting and
        in :meth:`predict`; ``math.inf`` means winner-take-all.  ``beta_recall=None``
        takes ``beta_train``.  With ``normalize_distance`` (default) distances are
        divided by ``scale_``, the mean distance of a training sample to its nearest
        prototype, so beta is dimensionless: beta = 1 lets a node's activity fall by
        a factor e per typical quantisation distance.
    placement : ``"kmeans"`` (random subset refined by LBG / k-means), ``"som"``
        (Kohonen map on ``som_topology``, default a near-square grid) or ``"random"``.
    fit_method : ``"lstsq"`` (direct weighted ridge fit of all w_out, A for the placed
        prototypes), ``"adaptive"`` (rules 4-6 from w_out = node-cell means, A = 0) or
        ``"both"`` (lstsq start, adaptive epochs that also move the prototypes, then a
        final lstsq polish for the moved prototypes).
    ridge : ridge penalty on the A_r (in standardised input units).
    lstsq_mode : ``"joint"``, ``"local"`` or ``"auto"`` (see :mod:`sensorimotor.llm.lstsq`).
    activity_weighted : use the activity-weighted variant of rules (4)-(6).
    schedule : :class:`AdaptiveSchedule` for the adaptive epochs.
    standardize : z-score the inputs before everything (recommended for features of
        unequal scale; the parameters then live in standardised coordinates).
    progress : show a tqdm bar over adaptive epochs (stderr).
    random_state : seed or numpy Generator.

    Attributes
    ----------
    n_nodes_ : int, the number of nodes trained, N below: ``n_nodes`` for the regressor;
        fewer for a stratified :class:`LLMClassifier` whose classes have fewer samples
        than their share of nodes.
    w_in_ : shape (N, L), w_out_ : shape (N, M), A_ : shape (N, M, L) — in the internal
        (standardised) input coordinates; :attr:`prototypes_` gives w_in in input units.
    scale_ : distance scale; x_mean_, x_std_ : shape (L,), the standardisation.
    n_features_in_ : L; n_outputs_ : M.

    Notes
    -----
    The estimator protocol of scikit-learn is followed without depending on it:
    :meth:`get_params` / :meth:`set_params` give and take every constructor argument, so
    ``sklearn.base.clone``, ``cross_val_score`` and ``GridSearchCV`` accept the networks.
    """

    _estimator_type = "regressor"  # scikit-learn < 1.6 reads this instead of the tags
    _y_1d = False  # fit was given a 1-D Y: predict returns shape (n,)

    def __init__(
        self,
        n_nodes: int = 10,
        beta_train: float = 2.0,
        beta_recall: float | None = None,
        placement: str = "kmeans",
        fit_method: str = "lstsq",
        ridge: float = 1e-3,
        lstsq_mode: str = "auto",
        activity_weighted: bool = False,
        schedule: AdaptiveSchedule | None = None,
        standardize: bool = True,
        normalize_distance: bool = True,
        som_topology=None,
        progress: bool = False,
        random_state=0,
    ) -> None:
        self.n_nodes = n_nodes
        self.beta_train = beta_train
        self.beta_recall = beta_recall
        self.placement = placement
        self.fit_method = fit_method
        self.ridge = ridge
        self.lstsq_mode = lstsq_mode
        self.activity_weighted = activity_weighted
        self.schedule = schedule
        self.standardize = standardize
        self.normalize_distance = normalize_distance
        self.som_topology = som_topology
        self.progress = progress
        self.random_state = random_state

    # ------------------------------------------------------------------ checks
    def _validate_params(self) -> None:
        check_int("n_nodes", self.n_nodes, 1)
        _check_beta("beta_train", self.beta_train)
        if self.beta_recall is not None:
            _check_beta("beta_recall", self.beta_recall)
        if self.placement not in PLACEMENTS:
            raise InvalidParameterError(f"placement must be one of {PLACEMENTS}")
        if self.fit_method not in FIT_METHODS:
            raise InvalidParameterError(f"fit_method must be one of {FIT_METHODS}")
        if self.lstsq_mode not in LSTSQ_MODES:
            raise InvalidParameterError(f"lstsq_mode must be one of {LSTSQ_MODES}")
        check_real("ridge", self.ridge, 0.0)
        if self.schedule is not None:
            if not isinstance(self.schedule, AdaptiveSchedule):
                raise InvalidParameterError(
                    f"schedule must be an AdaptiveSchedule or None, got {self.schedule!r}"
                )
            self.schedule.validate()
        as_generator(self.random_state)

    def _check_fitted(self) -> None:
        if not hasattr(self, "w_in_"):
            raise NotFittedError(f"{type(self).__name__} is not fitted; call fit() or load()")

    # ------------------------------------------------------------------ fitting
    def _standardize_fit(self, X: np.ndarray) -> np.ndarray:
        if self.standardize:
            self.x_mean_ = X.mean(axis=0)
            std = X.std(axis=0)
            if not np.all(np.isfinite(std)):
                raise InputScaleError("X's spread overflows float64; rescale the features.")
            constant = (std == 0.0) | (std <= CONSTANT_RTOL * np.abs(self.x_mean_))
            self.x_std_ = np.where(constant, 1.0, std)
        else:
            self.x_mean_ = np.zeros(X.shape[1])
            self.x_std_ = np.ones(X.shape[1])
        return (X - self.x_mean_) / self.x_std_

    def _transform(self, X: np.ndarray) -> np.ndarray:
        return check_scale((X - self.x_mean_) / self.x_std_, "X (standardised)")

    def _place(self, Z: np.ndarray, rng: np.random.Generator, labels=None) -> np.ndarray:
        return place_prototypes(Z, int(self.n_nodes), self.placement, rng, self.som_topology)

    def _distance_scale(self, Z: np.ndarray, w_in: np.ndarray) -> float:
        if not self.normalize_distance:
            return 1.0
        d = network.distances(Z, w_in)
        scale = float(d.min(axis=1).mean())
        if scale <= 1e-9 and w_in.shape[0] > 1:  # every sample is a prototype
            dp = network.distances(w_in, w_in) + np.diag(np.full(w_in.shape[0], np.inf))
            scale = 0.5 * float(dp.min(axis=1).mean())
        return scale if scale > 1e-9 else 1.0

    def _fit_arrays(self, X: np.ndarray, Y: np.ndarray, labels=None) -> LLMRegressor:
        self._validate_params()
        rng = as_generator(self.random_state)
        Z = self._standardize_fit(X)
        w_in = self._place(Z, rng, labels)
        self.scale_ = self._distance_scale(Z, w_in)
        beta = float(self.beta_train)
        n_in, m_out = Z.shape[1], Y.shape[1]
        if self.fit_method in ("lstsq", "both"):
            w_out, A = self._lstsq(Z, Y, w_in, beta)
        else:
            w_out, A = self._cell_means(Z, Y, w_in), np.zeros((w_in.shape[0], m_out, n_in))
        if self.fit_method in ("adaptive", "both"):
            p = Params(w_in.copy(), w_out, A)
            adapt(p, Z, Y, beta, self.scale_, self.schedule or AdaptiveSchedule(), rng,
                  self.activity_weighted, self._progress_bar())
            w_in, w_out, A = p.w_in, p.w_out, p.A
            if self.fit_method == "both":
                w_out, A = self._lstsq(Z, Y, w_in, beta)
        self.w_in_, self.w_out_, self.A_ = w_in, w_out, A
        self.n_nodes_ = w_in.shape[0]
        self.n_features_in_, self.n_outputs_ = n_in, m_out
        return self

    def _lstsq(self, Z, Y, w_in, beta):
        g = network.activities(network.distances(Z, w_in) / self.scale_, beta)
        return lstsq.fit_outputs(Z, Y, g, w_in, float(self.ridge), self.lstsq_mode)

    @staticmethod
    def _cell_means(Z: np.ndarray, Y: np.ndarray, w_in: np.ndarray) -> np.ndarray:
        win = np.argmin(network.distances(Z, w_in), axis=1)
        out = np.tile(Y.mean(axis=0), (w_in.shape[0], 1))
        for r in np.unique(win):
            out[r] = Y[win == r].mean(axis=0)
        return out

    def _progress_bar(self):
        if not self.progress:
            return None
        from tqdm import tqdm

        n = (self.schedule or AdaptiveSchedule()).n_epochs
        bar = tqdm(total=n, desc="LLM epochs", leave=False)
        return lambda epoch: bar.update(1) if epoch < n - 1 else (bar.update(1), bar.close())

    def fit(self, X, Y) -> LLMRegressor:
        """Learn the map from inputs to outputs.

        Parameters
        ----------
        X : array-like, shape (n, L)
        Y : array-like, shape (n, M), or shape (n,) for one output (then :meth:`predict`
            returns shape (n,) too, as scikit-learn's regressors do).

        Returns
        -------
        self
        """
        X = as_matrix(X, "X")
        Y2 = as_matrix(Y, "Y", column=True)
        same_rows(X, Y2)
        self._fit_arrays(X, Y2)
        self._y_1d = np.ndim(Y) == 1
        return self

    # ------------------------------------------------------------------ recall
    def activities(self, X, beta: float | None = None) -> np.ndarray:
        """Node activities g_r(x) of eq. (2), shape (n, N), at ``beta`` (default: recall beta)."""
        self._check_fitted()
        Z = self._transform(as_matrix(X, "X", self.n_features_in_))
        return network.activities(network.distances(Z, self.w_in_) / self.scale_,
                                  self._recall_beta(beta))

    def _recall_beta(self, beta: float | None) -> float:
        if beta is not None:
            return _check_beta("beta", beta)
        return float(self.beta_recall if self.beta_recall is not None else self.beta_train)

    def _outputs(self, X, beta: float | None) -> np.ndarray:
        """Network output of eq. (3), always shape (n, M)."""
        self._check_fitted()
        Z = self._transform(as_matrix(X, "X", self.n_features_in_))
        g = network.activities(network.distances(Z, self.w_in_) / self.scale_,
                               self._recall_beta(beta))
        return network.blend(Z, g, self.w_in_, self.w_out_, self.A_)

    def predict(self, X, beta: float | None = None) -> np.ndarray:
        """Network output of eq. (3) (or winner-take-all).

        Parameters
        ----------
        X : array-like, shape (n, L)
        beta : recall inverse temperature (default ``beta_recall``).

        Returns
        -------
        shape (n, M), or shape (n,) when :meth:`fit` was given a 1-D ``Y``.
        """
        out = self._outputs(X, beta)
        return out[:, 0] if self._y_1d else out

    def score(self, X, Y) -> float:
        """Coefficient of determination R^2 over all outputs."""
        self._check_fitted()
        X = as_matrix(X, "X", self.n_features_in_)
        Y = as_matrix(Y, "Y", self.n_outputs_)
        same_rows(X, Y)
        resid = ((Y - self._outputs(X, None)) ** 2).sum()
        total = ((Y - Y.mean(axis=0)) ** 2).sum()
        return float(1.0 - resid / total) if total > 0 else 0.0

    @property
    def prototypes_(self) -> np.ndarray:
        """Input prototypes w_in in input units, shape (N, L)."""
        self._check_fitted()
        return self.w_in_ * self.x_std_ + self.x_mean_

    @property
    def jacobians_(self) -> np.ndarray:
        """Local Jacobians A_r in input units, shape (N, M, L)."""
        self._check_fitted()
        return self.A_ / self.x_std_[None, None, :]

    # ------------------------------------------------------------------ parameters
    @classmethod
    def _param_defaults(cls) -> dict:
        """The constructor's arguments and their defaults, in order; a subclass's own
        ``__init__`` adds arguments and may change defaults (the classifier's n_nodes)."""
        defaults = {}
        for klass in reversed(cls.__mro__):
            init = klass.__dict__.get("__init__")
            if klass is object or init is None:
                continue
            for p in inspect.signature(init).parameters.values():
                if p.name != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
                    defaults[p.name] = p.default
        return defaults

    @classmethod
    def _param_names(cls) -> list[str]:
        """The constructor's argument names, in order."""
        return list(cls._param_defaults())

    def get_params(self, deep: bool = True) -> dict:
        """Every constructor argument, as given (scikit-learn's estimator protocol).

        Parameters
        ----------
        deep : accepted for scikit-learn; no parameter is itself an estimator, so the
            answer is the same either way.

        Returns
        -------
        dict of parameter name to value; ``type(self)(**self.get_params())`` is an
        unfitted copy.
        """
        return {name: getattr(self, name) for name in self._param_names()}

    def set_params(self, **params) -> LLMRegressor:
        """Set constructor arguments by name; values are checked by the next :meth:`fit`.

        Raises
        ------
        InvalidParameterError : for a name the constructor does not take.

        Returns
        -------
        self
        """
        names = self._param_names()
        unknown = sorted(set(params) - set(names))
        if unknown:
            raise InvalidParameterError(
                f"{type(self).__name__} has no parameter {', '.join(map(repr, unknown))}; "
                f"valid parameters are {names}"
            )
        for name, value in params.items():
            setattr(self, name, value)
        return self

    def __repr__(self) -> str:
        defaults = self._param_defaults()
        args = [f"{k}={v!r}" for k, v in self.get_params().items()
                if not _is_default(v, defaults[k])]
        return f"{type(self).__name__}({', '.join(args)})"

    def __sklearn_tags__(self):
        """Tags for scikit-learn >= 1.6 (only scikit-learn calls this, so it is installed)."""
        from sklearn.utils import RegressorTags, Tags, TargetTags

        return Tags(estimator_type="regressor", regressor_tags=RegressorTags(),
                    target_tags=TargetTags(required=True, multi_output=True))

    # ------------------------------------------------------------------ persistence
    def _json_params(self) -> dict:
        """The constructor arguments as a JSON-friendly dict (the model file's header).

        ``random_state`` is kept when it is None or an int seed; a numpy Generator
        cannot be written and is left out (a loaded model then has the default seed).
        """
        sched = self.schedule
        topo = self.som_topology
        params = {
            "n_nodes": int(self.n_nodes),
            "beta_train": float(self.beta_train),
            "beta_recall": None if self.beta_recall is None else float(self.beta_recall),
            "placement": self.placement,
            "fit_method": self.fit_method,
            "ridge": float(self.ridge),
            "lstsq_mode": self.lstsq_mode,
            "activity_weighted": bool(self.activity_weighted),
            "schedule": None if sched is None else asdict(sched),
            "standardize": bool(self.standardize),
            "normalize_distance": bool(self.normalize_distance),
            "som_topology": None if topo is None else np.asarray(topo).tolist(),
            "progress": bool(self.progress),
        }
        if self.random_state is None or is_integer(self.random_state):
            params["random_state"] = (None if self.random_state is None
                                      else int(self.random_state))
        return params

    def _arrays(self) -> dict[str, np.ndarray]:
        return {"w_in": self.w_in_, "w_out": self.w_out_, "A": self.A_,
                "x_mean": self.x_mean_, "x_std": self.x_std_, "scale": np.array(self.scale_)}

    def _set_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        self.w_in_, self.w_out_, self.A_ = arrays["w_in"], arrays["w_out"], arrays["A"]
        self.x_mean_, self.x_std_ = arrays["x_mean"], arrays["x_std"]
        self.scale_ = float(arrays["scale"])
        n_nodes, m_out, n_in = self.A_.shape
        if self.w_in_.shape != (n_nodes, n_in) or self.w_out_.shape != (n_nodes, m_out):
            raise ShapeMismatchError("saved LLM arrays have inconsistent shapes")
        self.n_nodes_ = n_nodes
        self.n_features_in_, self.n_outputs_ = n_in, m_out

    def save(self, path) -> None:
        """Write the fitted network to ``path`` (a ``.npz`` file, no pickles)."""
        from sensorimotor.llm.io import save_model

        self._check_fitted()
        save_model(self, path)

    @classmethod
    def load(cls, path):
        """Read a network written by :meth:`save`."""
        from sensorimotor.llm.io import load_model

        model = load_model(path)
        if not isinstance(model, cls):
            raise InvalidParameterError(
                f"{path} holds a {type(model).__name__}, not {cls.__name__}"
            )
        return model


class LLMClassifier(LLMRegressor):
    """LLM network as a classifier: one output per class (one-hot targets), arg-max.

    Takes every parameter of :class:`LLMRegressor` (``n_nodes`` defaults to 20), plus

    stratified : place ``n_nodes`` prototypes class by class (in proportion to the
        class sizes, at least one per class) instead of on the pooled data.  A class
        gets at most one node per sample, so with few samples per class (a few views
        of each object) fewer than ``n_nodes`` nodes are trained: ``n_nodes_`` says
        how many.  Without stratification ``n_nodes`` samples are needed.

    Attributes
    ----------
    classes_ : shape (C,), the sorted class labels.
    n_nodes_ : int, the number of nodes trained (<= ``n_nodes``, >= C when stratified).
    """

    _estimator_type = "classifier"

    def __init__(self, n_nodes: int = 20, *, stratified: bool = True, **kwargs) -> None:
        super().__init__(n_nodes=n_nodes, **kwargs)
        self.stratified = stratified

    def _json_params(self) -> dict:
        return {**super()._json_params(), "stratified": bool(self.stratified)}

    def __sklearn_tags__(self):
        """Tags for scikit-learn >= 1.6 (only scikit-learn calls this, so it is installed)."""
        from sklearn.utils import ClassifierTags, Tags, TargetTags

        return Tags(estimator_type="classifier", classifier_tags=ClassifierTags(),
                    target_tags=TargetTags(required=True))

    def _place(self, Z, rng, labels=None):
        if not self.stratified or labels is None:
            return super()._place(Z, rng)
        classes, counts = np.unique(labels, return_counts=True)
        if int(self.n_nodes) < len(classes):
            raise InvalidParameterError(
                f"stratified placement needs n_nodes >= number of classes ({len(classes)})"
            )
        share = _apportion(int(self.n_nodes), counts)
        parts = [
            place_prototypes(Z[labels == c], int(k), self.placement, rng, None)
            for c, k in zip(classes, share, strict=True)
        ]
        return np.vstack(parts)

    def fit(self, X, labels) -> LLMClassifier:
        """Learn class labels ``labels`` (n,) from features ``X`` (n, L)."""
        X = as_matrix(X, "X")
        labels = as_labels(labels, "labels", X.shape[0])
        self.classes_, idx = np.unique(labels, return_inverse=True)
        onehot = np.eye(len(self.classes_))[idx]
        return self._fit_arrays(X, onehot, idx)

    def decision_function(self, X, beta: float | None = None) -> np.ndarray:
        """The network's C outputs, shape (n, C)."""
        return self._outputs(X, beta)

    def predict(self, X, beta: float | None = None) -> np.ndarray:
        """Class label of the largest output, shape (n,)."""
        self._check_fitted()
        return self.classes_[np.argmax(self.decision_function(X, beta), axis=1)]

    def predict_proba(self, X, beta: float | None = None) -> np.ndarray:
        """Outputs clipped at 0 and normalised to sum 1 per row, shape (n, C).

        LLM outputs are regression estimates of the one-hot targets, not calibrated
        probabilities; rows without a positive output get the uniform distribution.
        """
        out = np.clip(self.decision_function(X, beta), 0.0, None)
        tot = out.sum(axis=1, keepdims=True)
        uniform = np.full_like(out, 1.0 / out.shape[1])
        return np.where(tot > 0, out / np.where(tot > 0, tot, 1.0), uniform)

    def score(self, X, labels) -> float:
        """Accuracy."""
        self._check_fitted()
        X = as_matrix(X, "X", self.n_features_in_)
        labels = as_labels(labels, "labels", X.shape[0])
        return float(np.mean(self.predict(X) == labels))

    def _arrays(self):
        return {**super()._arrays(), "classes": self.classes_}

    def _set_arrays(self, arrays):
        super()._set_arrays(arrays)
        self.classes_ = arrays["classes"]


def _is_default(value, default) -> bool:
    """Whether a parameter still has its default (for :meth:`LLMRegressor.__repr__`)."""
    if value is default:
        return True
    if isinstance(value, bool) or isinstance(default, bool):
        return False  # True == 1, but they are different settings
    if (is_real(value) and is_real(default)) or (isinstance(value, str)
                                                 and isinstance(default, str)):
        return bool(value == default)
    return False


def _apportion(total: int, counts: np.ndarray) -> np.ndarray:
    """Split ``total`` nodes over classes in proportion to ``counts`` (>= 1 each).

    No class gets more nodes than it has samples, so the shares sum to
    ``min(total, counts.sum())``.
    """
    share = np.maximum(1, np.floor(total * counts / counts.sum())).astype(int)
    share = np.minimum(share, counts)
    order = np.argsort(-(total * counts / counts.sum() - share))
    i = 0
    while share.sum() < total and np.any(share < counts):
        c = order[i % len(order)]
        if share[c] < counts[c]:
            share[c] += 1
        i += 1
    while share.sum() > total:
        c = int(np.argmax(share))
        share[c] -= 1
    return share
