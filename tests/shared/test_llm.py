"""Tests of the LLM networks (sensorimotor.llm)."""

from __future__ import annotations

import inspect
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sensorimotor.llm import (
    AdaptiveSchedule,
    EmptyDataError,
    InputScaleError,
    InvalidLabelError,
    InvalidParameterError,
    LLMClassifier,
    LLMRegressor,
    ModelFileError,
    NonFiniteInputError,
    NonNumericInputError,
    NotFittedError,
    ShapeMismatchError,
    load,
    lstsq,
    network,
)


def smooth_map(X: np.ndarray) -> np.ndarray:
    return np.c_[np.sin(2.0 * X[:, 0]) * X[:, 1], np.cos(3.0 * X[:, 1]) + X[:, 0] ** 2]


@pytest.fixture(scope="module")
def data_2d():
    rng = np.random.default_rng(1)
    X = rng.uniform(-1, 1, (1500, 2))
    Xt = rng.uniform(-1, 1, (400, 2))
    return X, smooth_map(X), Xt, smooth_map(Xt)


def rmse(a, b) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


# ---------------------------------------------------------------- the paper's properties
def test_one_node_learns_affine_map_exactly():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(200, 3))
    B = rng.normal(size=(2, 3))
    Y = X @ B.T + np.array([0.5, -2.0])
    net = LLMRegressor(n_nodes=1, ridge=0.0).fit(X, Y)
    Xt = rng.normal(size=(50, 3))
    assert np.allclose(net.predict(Xt), Xt @ B.T + np.array([0.5, -2.0]), atol=1e-8)
    assert np.allclose(net.jacobians_[0], B, atol=1e-8)


def test_one_node_adaptive_rules_converge_to_affine_map():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(300, 2))
    B = np.array([[1.5, -0.5]])
    Y = X @ B.T + 0.3
    sched = AdaptiveSchedule(n_epochs=40, batch_size=1, eps_start=(0.0, 0.5, 0.5),
                             eps_end=(0.0, 0.01, 0.1))
    net = LLMRegressor(n_nodes=1, fit_method="adaptive", schedule=sched).fit(X, Y)
    assert rmse(net.predict(X), Y) < 1e-3
    assert np.allclose(net.jacobians_[0], B, atol=1e-2)


def test_softmax_is_continuous_where_winner_take_all_jumps():
    rng = np.random.default_rng(3)
    X = rng.uniform(-1, 1, (400, 1))
    Y = np.abs(X) + 0.5 * (X > 0)  # a kinked, stepped target gives distinct node maps
    line = np.linspace(-1, 1, 4001)[:, None]
    step = line[1, 0] - line[0, 0]
    soft = LLMRegressor(n_nodes=4, beta_train=math.inf, beta_recall=2.0).fit(X, Y)
    wta = LLMRegressor(n_nodes=4, beta_train=math.inf).fit(X, Y)
    jump_soft = np.abs(np.diff(soft.predict(line)[:, 0])).max()
    jump_wta = np.abs(np.diff(wta.predict(line)[:, 0])).max()
    assert jump_wta > 0.05  # a discontinuity at a Voronoi border
    assert jump_soft < 50 * step  # Lipschitz-small steps everywhere
    assert jump_wta > 20 * jump_soft


def test_error_falls_as_nodes_are_added(data_2d):
    X, Y, Xt, Yt = data_2d
    errors = [rmse(LLMRegressor(n_nodes=n, beta_train=2.0).fit(X, Y).predict(Xt), Yt)
              for n in (1, 4, 16, 64)]
    assert all(a > b for a, b in zip(errors, errors[1:], strict=False)), errors
    assert errors[-1] < errors[0] / 20


@pytest.mark.parametrize("placement", ["kmeans", "som", "random"])
@pytest.mark.parametrize("fit_method", ["lstsq", "adaptive", "both"])
def test_every_placement_and_fit_learns_the_smooth_map(data_2d, placement, fit_method):
    X, Y, Xt, Yt = data_2d
    sched = AdaptiveSchedule(n_epochs=10, batch_size=32)
    net = LLMRegressor(n_nodes=16, placement=placement, fit_method=fit_method,
                       schedule=sched).fit(X, Y)
    assert rmse(net.predict(Xt), Yt) < 0.08 * Yt.std()


def _blobs(rng, centres, n_per=100, spread=0.05):
    return np.vstack([c + spread * rng.normal(size=(n_per, 2)) for c in centres])


def _n_clusters(points: np.ndarray, tol: float) -> int:
    labels = -np.ones(len(points), int)
    k = 0
    for i in range(len(points)):
        if labels[i] < 0:
            labels[np.linalg.norm(points - points[i], axis=1) < tol] = k
            k += 1
    return k


def test_activity_weighted_rule_clusters_prototypes_for_small_beta():
    rng = np.random.default_rng(5)
    centres = np.array([[0, 0], [1, 0], [0, 1], [1, 1]], float)
    X = _blobs(rng, centres)
    Y = np.zeros((len(X), 1))
    sched = AdaptiveSchedule(n_epochs=60, batch_size=8, eps_start=(0.3, 0.1, 0.1),
                             eps_end=(0.01, 0.01, 0.01))
    common = dict(n_nodes=8, placement="random", fit_method="adaptive", activity_weighted=True,
                  schedule=sched, standardize=False, normalize_distance=False)
    cold = LLMRegressor(beta_train=0.5, **common).fit(X, Y)  # below the critical beta
    hot = LLMRegressor(beta_train=60.0, **common).fit(X, Y)
    # small beta: every prototype coalesces at the (weighted) mean of the data
    assert np.abs(cold.prototypes_ - X.mean(axis=0)).max() < 0.05
    assert _n_clusters(cold.prototypes_, 0.1) == 1
    # large beta: the single cluster has split, at least one cluster per blob
    assert _n_clusters(hot.prototypes_, 0.1) >= 4
    near = np.linalg.norm(hot.prototypes_[:, None] - centres[None], axis=2).min(axis=0)
    assert near.max() < 0.15


def test_wta_joint_and_local_lstsq_agree(data_2d):
    X, Y, Xt, _ = data_2d
    a = LLMRegressor(n_nodes=9, beta_train=math.inf, lstsq_mode="joint").fit(X, Y)
    b = LLMRegressor(n_nodes=9, beta_train=math.inf, lstsq_mode="local").fit(X, Y)
    assert np.allclose(a.predict(Xt), b.predict(Xt), atol=1e-6)


def test_joint_lstsq_fits_the_blended_output_at_least_as_well(data_2d):
    X, Y, _, _ = data_2d
    a = LLMRegressor(n_nodes=9, beta_train=1.0, lstsq_mode="joint", ridge=1e-6).fit(X, Y)
    b = LLMRegressor(n_nodes=9, beta_train=1.0, lstsq_mode="local", ridge=1e-6).fit(X, Y)
    assert rmse(a.predict(X), Y) <= rmse(b.predict(X), Y) + 1e-9


# ---------------------------------------------------------------- invariants
@settings(max_examples=30, deadline=None)
@given(beta=st.floats(0.01, 50.0), seed=st.integers(0, 1000))
def test_activities_are_a_partition_of_unity(beta, seed):
    rng = np.random.default_rng(seed)
    d = rng.uniform(0, 10, (7, 5))
    g = network.activities(d, beta)
    assert np.all(g >= 0) and np.allclose(g.sum(axis=1), 1.0)
    assert np.all(np.argmax(g, axis=1) == np.argmin(d, axis=1))


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 1000), n_nodes=st.integers(1, 6), beta=st.floats(0.1, 20.0))
def test_a_constant_target_is_reproduced_everywhere(seed, n_nodes, beta):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(60, 3))
    Y = np.tile([2.0, -1.0], (60, 1))
    net = LLMRegressor(n_nodes=n_nodes, beta_train=beta, random_state=seed).fit(X, Y)
    assert np.allclose(net.predict(rng.normal(size=(10, 3))), [2.0, -1.0], atol=1e-5)


def test_fit_is_deterministic_for_a_seed(data_2d):
    X, Y, Xt, _ = data_2d
    kw = dict(n_nodes=8, fit_method="both", schedule=AdaptiveSchedule(n_epochs=3), random_state=4)
    a = LLMRegressor(**kw).fit(X, Y).predict(Xt)
    b = LLMRegressor(**kw).fit(X, Y).predict(Xt)
    assert np.array_equal(a, b)


# ---------------------------------------------------------------- classification
def test_classifier_separates_blobs_and_gives_proper_probabilities():
    rng = np.random.default_rng(2)
    centres = np.array([[0, 0], [3, 0], [0, 3]], float)
    X = _blobs(rng, centres, n_per=60, spread=0.7)
    y = np.repeat(np.array(["a", "b", "c"]), 60)
    Xt = _blobs(rng, centres, n_per=30, spread=0.7)
    yt = np.repeat(np.array(["a", "b", "c"]), 30)
    clf = LLMClassifier(n_nodes=6, beta_train=2.0).fit(X, y)
    assert clf.score(Xt, yt) > 0.95
    proba = clf.predict_proba(Xt)
    assert proba.shape == (90, 3) and np.allclose(proba.sum(axis=1), 1.0) and np.all(proba >= 0)
    assert set(clf.predict(Xt)) <= {"a", "b", "c"}


def test_stratified_placement_gives_every_class_a_node():
    rng = np.random.default_rng(0)
    X = np.vstack([rng.normal(0, 1, (200, 2)), rng.normal(5, 0.1, (5, 2))])
    y = np.r_[np.zeros(200, int), np.ones(5, int)]
    clf = LLMClassifier(n_nodes=4, stratified=True).fit(X, y)
    assert np.linalg.norm(clf.prototypes_ - 5.0, axis=1).min() < 0.5


# ---------------------------------------------------------------- errors
def test_errors_for_bad_shapes_empty_and_non_finite_data():
    X = np.zeros((10, 2))
    net = LLMRegressor(n_nodes=2)
    with pytest.raises(ShapeMismatchError):
        net.fit(X, np.zeros((9, 1)))
    with pytest.raises(ShapeMismatchError):
        net.fit(np.zeros(10), np.zeros(10))
    with pytest.raises(EmptyDataError):
        net.fit(np.zeros((0, 2)), np.zeros((0, 1)))
    with pytest.raises(EmptyDataError):
        LLMRegressor(n_nodes=20).fit(X, np.zeros(10))
    bad = X.copy()
    bad[3, 1] = np.nan
    with pytest.raises(NonFiniteInputError):
        net.fit(bad, np.zeros(10))
    with pytest.raises(NotFittedError):
        net.predict(X)
    rng = np.random.default_rng(0)
    net.fit(rng.normal(size=(10, 2)), np.zeros(10))
    with pytest.raises(ShapeMismatchError):
        net.predict(np.zeros((3, 5)))
    with pytest.raises(NonFiniteInputError):
        net.predict(np.full((1, 2), np.inf))
    for kwargs in ({"beta_train": 0.0}, {"placement": "grid"}, {"fit_method": "sgd"},
                   {"n_nodes": 0}, {"ridge": -1.0}):
        with pytest.raises(InvalidParameterError):
            LLMRegressor(**kwargs).fit(rng.normal(size=(10, 2)), np.zeros(10))
    with pytest.raises(ValueError):  # the errors are ValueErrors too
        net.predict(np.zeros((3, 5)))


def test_save_load_round_trip(tmp_path, data_2d):
    X, Y, Xt, _ = data_2d
    net = LLMRegressor(n_nodes=5, beta_train=3.0, beta_recall=1.0, fit_method="both",
                       schedule=AdaptiveSchedule(n_epochs=2)).fit(X, Y)
    net.save(tmp_path / "reg.npz")
    back = LLMRegressor.load(tmp_path / "reg.npz")
    assert np.array_equal(back.predict(Xt), net.predict(Xt))
    assert back.get_params() == net.get_params()
    labels = (X[:, 0] > 0).astype(int)
    clf = LLMClassifier(n_nodes=4).fit(X, labels)
    clf.save(tmp_path / "clf.npz")
    back_clf = load(tmp_path / "clf.npz")
    assert isinstance(back_clf, LLMClassifier)
    assert np.array_equal(back_clf.predict(Xt), clf.predict(Xt))
    with pytest.raises(InvalidParameterError):
        LLMClassifier.load(tmp_path / "reg.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a model")
    with pytest.raises(ModelFileError):
        load(tmp_path / "junk.npz")
    with pytest.raises(ModelFileError):
        load(tmp_path / "missing.npz")


# ---------------------------------------------------------------- input validation
@pytest.fixture(scope="module")
def rand_data():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(200, 2))
    Y = rng.normal(size=(200, 2))
    lab = (X[:, 0] > 0).astype(int)
    return X, Y, lab


@pytest.mark.parametrize("offset, kind", [(0.5, "f"), (0, "i"), (None, "U")])
def test_classifier_keeps_the_labels_and_their_dtype(rand_data, offset, kind):
    X, _, lab = rand_data
    y = np.array(["no", "yes"])[lab] if offset is None else lab + offset
    clf = LLMClassifier(n_nodes=6).fit(X, y)
    assert clf.classes_.dtype.kind == kind
    assert set(clf.predict(X).tolist()) <= set(y.tolist())
    assert clf.score(X, y) > 0.9


def test_classifier_refuses_nan_and_unsortable_labels(rand_data):
    X, _, lab = rand_data
    with pytest.raises(NonFiniteInputError, match="NaN"):
        LLMClassifier(n_nodes=6).fit(X, np.where(lab, np.nan, 1.0))
    for bad in (np.array([1, "x"] * 100, dtype=object), [None] * 200):
        with pytest.raises(InvalidLabelError, match="cannot be sorted"):
            LLMClassifier(n_nodes=6).fit(X, bad)


def test_classifier_float_labels_survive_save_load(tmp_path, rand_data):
    X, _, lab = rand_data
    clf = LLMClassifier(n_nodes=6).fit(X, lab + 0.5)
    clf.save(tmp_path / "c.npz")
    assert np.array_equal(load(tmp_path / "c.npz").predict(X), clf.predict(X))


@pytest.mark.parametrize("method", ["predict", "score", "predict_proba"])
def test_unfitted_classifier_raises_not_fitted(rand_data, method):
    X, _, lab = rand_data
    args = (X, lab) if method == "score" else (X,)
    with pytest.raises(NotFittedError):
        getattr(LLMClassifier(), method)(*args)


@settings(max_examples=10, deadline=None)
@given(exponent=st.sampled_from([-13, -8, 0, 5, 100, 140]))
def test_standardised_fit_is_scale_invariant(exponent):
    rng = np.random.default_rng(0)
    X = rng.normal(size=(200, 2))
    Y = rng.normal(size=(200, 2))
    ref = LLMRegressor(n_nodes=10).fit(X, Y).score(X, Y)
    s = 10.0**exponent
    assert LLMRegressor(n_nodes=10).fit(X * s, Y).score(X * s, Y) == pytest.approx(ref, abs=1e-6)


def test_constant_feature_is_still_detected(rand_data):
    X, Y, _ = rand_data
    Xc = np.c_[X, np.full(len(X), 1e5 + 0.1)]
    net = LLMRegressor(n_nodes=10).fit(Xc, Y)
    assert net.x_std_[2] == 1.0
    assert net.score(Xc, Y) == pytest.approx(LLMRegressor(n_nodes=10).fit(X, Y).score(X, Y))


def test_overflow_scale_values_are_refused(rand_data):
    X, Y, _ = rand_data
    with pytest.raises(InputScaleError, match="rescale"):
        LLMRegressor(n_nodes=10).fit(X * 1e200, Y)
    net = LLMRegressor(n_nodes=10).fit(X, Y)
    with pytest.raises(InputScaleError, match="rescale"):
        net.predict([[1e155, 0.0]])
    tiny = LLMRegressor(n_nodes=10).fit(X * 1e-13, Y)
    with pytest.raises(InputScaleError, match="rescale"):
        tiny.predict([[1e140, 0.0]])  # finite raw value, overflowing once standardised


@pytest.mark.parametrize("bad, error", [
    ([["a", "b"]] * 20, NonNumericInputError),
    ([[1.0, 2.0], [1.0]] * 10, ShapeMismatchError),
    (np.array([[1.0, "x"]] * 20, dtype=object), NonNumericInputError),
    (np.ones((20, 2)) * 1j, NonNumericInputError),
])
def test_non_numeric_or_ragged_x_is_refused(bad, error):
    with pytest.raises(error):
        LLMRegressor(n_nodes=2).fit(bad, np.zeros(20))


def test_score_refuses_mismatched_targets(rand_data):
    X, Y, lab = rand_data
    with pytest.raises(ShapeMismatchError):
        LLMRegressor(n_nodes=10).fit(X, Y).score(X, np.zeros(3))
    with pytest.raises(ShapeMismatchError):
        LLMRegressor(n_nodes=10).fit(X, Y).score(X, np.zeros((3, 2)))
    with pytest.raises(ShapeMismatchError):
        LLMClassifier(n_nodes=6).fit(X, lab).score(X, lab[:1])


@pytest.mark.parametrize("kwargs", [
    {"n_nodes": "a"}, {"n_nodes": None}, {"n_nodes": 2.5}, {"beta_train": "a"},
    {"beta_recall": float("nan")}, {"ridge": "a"}, {"ridge": np.inf}, {"schedule": {}},
    {"random_state": -1}, {"random_state": 1.5}, {"random_state": "a"},
])
def test_bad_hyperparameters_raise_invalid_parameter(rand_data, kwargs):
    X, Y, _ = rand_data
    with pytest.raises(InvalidParameterError):
        LLMRegressor(**kwargs).fit(X, Y)


def test_random_state_accepts_none_int_and_generator(rand_data):
    X, Y, _ = rand_data
    for rs in (None, 3, np.int64(3), np.random.default_rng(3)):
        assert LLMRegressor(n_nodes=4, random_state=rs).fit(X, Y).score(X, Y) > 0.0


@pytest.mark.parametrize("kwargs", [
    {"n_epochs": 1.5}, {"n_epochs": "3"}, {"batch_size": 0}, {"eps_start": (0.1, 0.2)},
    {"eps_start": "abc"}, {"eps_end": (0.0, 0.0, float("nan"))},
    # the rates must decay within [0, 1]: 0 <= eps_end <= eps_start <= 1
    {"eps_end": (0.001, 0.6, 0.05)}, {"eps_start": (1.5, 0.5, 0.5)},
    {"eps_end": (-0.001, 0.005, 0.05)},
])
def test_bad_adaptive_schedule_is_refused(kwargs):
    with pytest.raises(InvalidParameterError):
        AdaptiveSchedule(**kwargs)


# ---------------------------------------------------------------- model file validation
def _rewrite(path, out, header=None, drop=(), **arrays):
    with np.load(path) as data:
        content = {k: data[k] for k in data.files if k not in drop}
    if header is not None:
        content["header"] = np.array(json.dumps(header))
    content.update(arrays)
    with open(out, "wb") as fh:
        np.savez(fh, **content)
    return out


@pytest.fixture(scope="module")
def saved_model(tmp_path_factory, rand_data):
    X, Y, _ = rand_data
    path = tmp_path_factory.mktemp("model") / "reg.npz"
    LLMRegressor(n_nodes=5).fit(X, Y).save(path)
    with np.load(path) as data:
        header = json.loads(str(data["header"]))
    return path, header


def _with_params(header, **params):
    return {**header, "params": {**header["params"], **params}}


@pytest.mark.parametrize("case, match", [
    ("beta", "beta_train"), ("list_header", "JSON list"), ("no_params", "params"),
    ("unknown_param", "invalid parameter"), ("bad_schedule", "n_epochs"),
    ("no_w_in", "missing arrays"), ("bad_A", "'A'"), ("bad_x_std", "'x_std'"),
    ("array_scale", "'scale'"), ("string_w_in", "'w_in'"), ("flag", "standardize"),
    ("n_nodes", "n_nodes=4"),
])
def test_load_refuses_inconsistent_model_files(tmp_path, saved_model, case, match):
    path, header = saved_model
    out = tmp_path / "bad.npz"
    w_in = np.load(path)["w_in"]
    edits = {
        "beta": dict(header=_with_params(header, beta_train=-5)),
        "list_header": dict(header=[header]),
        "no_params": dict(header={k: v for k, v in header.items() if k != "params"}),
        "unknown_param": dict(header=_with_params(header, colour="red")),
        "bad_schedule": dict(header=_with_params(header, schedule={"n_epochs": 0})),
        "no_w_in": dict(drop=("w_in",)),
        "bad_A": dict(A=np.zeros((5, 2))),
        "bad_x_std": dict(x_std=np.ones(3)),
        "array_scale": dict(scale=np.ones(2)),
        "string_w_in": dict(w_in=w_in.astype(str)),
        "flag": dict(header=_with_params(header, standardize="yes")),
        "n_nodes": dict(header=_with_params(header, n_nodes=4)),
    }
    _rewrite(path, out, **edits[case])
    with pytest.raises(ModelFileError, match=match):
        load(out)


def test_load_refuses_a_npy_file(tmp_path):
    np.save(tmp_path / "model.npy", np.zeros(3))
    with pytest.raises(ModelFileError, match="npy"):
        load(tmp_path / "model.npy")


def test_load_refuses_bad_classes(tmp_path, rand_data):
    X, _, lab = rand_data
    LLMClassifier(n_nodes=4).fit(X, lab).save(tmp_path / "c.npz")
    _rewrite(tmp_path / "c.npz", tmp_path / "bad.npz", classes=np.array([0.0, np.nan]))
    with pytest.raises(ModelFileError, match="classes"):
        load(tmp_path / "bad.npz")
    _rewrite(tmp_path / "c.npz", tmp_path / "bad.npz", classes=np.array([0, 1, 2]))
    with pytest.raises(ModelFileError, match="classes"):
        load(tmp_path / "bad.npz")


def test_classifier_refuses_a_list_of_mixed_labels(rand_data):
    """numpy turns [1, "a"] into the strings "1", "a": the labels would silently change."""
    X, _, lab = rand_data
    with pytest.raises(InvalidLabelError, match="cannot be sorted"):
        LLMClassifier(n_nodes=6).fit(X, [1, "a"] * (len(X) // 2))
    clf = LLMClassifier(n_nodes=6).fit(X, lab.tolist())  # a plain list of ints stays ints
    assert clf.classes_.dtype.kind == "i"


@pytest.mark.parametrize("placement", ["random", "kmeans"])
# k-means rightly warns that 10 distinct points cannot make 15 clusters: that is the case
@pytest.mark.filterwarnings("ignore:Number of distinct clusters")
def test_a_node_no_sample_reaches_gives_finite_outputs(placement):
    """Duplicate prototypes under winner-take-all training: the second copy never wins,
    its local fit had no samples and its w_out was NaN, so a soft recall returned NaN."""
    rng = np.random.default_rng(0)
    X = np.tile(rng.random((10, 2)), (2, 1))  # 10 distinct points, 15 nodes
    Y = smooth_map(X)
    net = LLMRegressor(n_nodes=15, placement=placement, beta_train=math.inf).fit(X, Y)
    assert np.isfinite(net.w_out_).all() and np.isfinite(net.A_).all()
    assert np.isfinite(net.predict(X, beta=1.0)).all()
    assert rmse(net.predict(X), Y) < 0.01  # the winners still reproduce the data


# ---------------------------------------------------------------- few samples per class
@pytest.fixture(scope="module")
def small_classes():
    """12 samples of 3 classes: a stratified 20-node classifier can train only 12 nodes."""
    rng = np.random.default_rng(0)
    X = rng.normal(size=(12, 3)) + np.repeat(np.eye(3) * 4, 4, axis=0)
    return X, np.repeat(np.array(["a", "b", "c"]), 4)


def test_stratified_classifier_on_few_samples_records_its_nodes_and_loads(tmp_path,
                                                                        small_classes):
    """Few views per class (the object-recognition setting): the classifier trains one node
    per sample, says so in n_nodes_, and the file save() writes is one load() reads."""
    X, y = small_classes
    clf = LLMClassifier(n_nodes=20).fit(X, y)
    assert clf.n_nodes == 20 and clf.n_nodes_ == 12 == clf.w_in_.shape[0]
    assert clf.score(X, y) == 1.0
    clf.save(tmp_path / "few.npz")
    back = load(tmp_path / "few.npz")
    assert back.n_nodes == 20 and back.n_nodes_ == 12
    assert np.array_equal(back.decision_function(X), clf.decision_function(X))
    assert LLMRegressor(n_nodes=5).fit(X, X[:, :1]).n_nodes_ == 5


@pytest.mark.parametrize("params, match", [
    ({"n_nodes": 10}, "expected 3 to 10"),  # more nodes than n_nodes
    ({"stratified": False}, "expected 20 "),  # pooled placement trains exactly n_nodes
])
def test_load_refuses_a_classifier_whose_node_count_its_parameters_cannot_give(
        tmp_path, small_classes, params, match):
    X, y = small_classes
    LLMClassifier(n_nodes=20).fit(X, y).save(tmp_path / "few.npz")
    with np.load(tmp_path / "few.npz") as data:
        header = json.loads(str(data["header"]))
    _rewrite(tmp_path / "few.npz", tmp_path / "bad.npz", header=_with_params(header, **params))
    with pytest.raises(ModelFileError, match=match):
        load(tmp_path / "bad.npz")


def test_load_refuses_a_classifier_with_fewer_nodes_than_classes(tmp_path, small_classes):
    X, y = small_classes
    LLMClassifier(n_nodes=20).fit(X, y).save(tmp_path / "few.npz")
    with np.load(tmp_path / "few.npz") as data:
        arrays = {k: data[k][:2] for k in ("w_in", "w_out", "A")}
    _rewrite(tmp_path / "few.npz", tmp_path / "bad.npz", **arrays)
    with pytest.raises(ModelFileError, match="has 2 rows"):
        load(tmp_path / "bad.npz")


# ---------------------------------------------------------------- data far from the origin
def _exact_distances(X, W):
    return np.sqrt(((X[:, None, :] - W[None, :, :]) ** 2).sum(-1))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), exponent=st.integers(0, 9), n_in=st.integers(1, 6))
def test_distances_are_accurate_far_from_the_origin(seed, exponent, n_in):
    """|x|^2 - 2 x.w + |w|^2 about the origin lost every digit at an offset of 1e8."""
    rng = np.random.default_rng(seed)
    offset = rng.normal(size=n_in) * 10.0**exponent
    X = rng.uniform(-1, 1, (30, n_in)) + offset
    W = rng.uniform(-1, 1, (7, n_in)) + offset
    # translation invariance: the distances of the shifted points are those at the origin
    assert np.allclose(network.distances(X, W), _exact_distances(X - offset, W - offset),
                       rtol=0, atol=1e-6)
    assert np.allclose(network.distances(X, W), _exact_distances(X, W), rtol=0, atol=1e-9)


@pytest.mark.parametrize("offset", [1e6, 1e8])
def test_unstandardised_fit_does_not_depend_on_the_origin(offset):
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (200, 2))
    Y = smooth_map(X)
    kw = dict(n_nodes=16, placement="random", standardize=False)
    ref = LLMRegressor(**kw).fit(X, Y)
    far = LLMRegressor(**kw).fit(X + offset, Y)
    assert np.allclose(far.predict(X + offset), ref.predict(X), atol=1e-5)
    assert far.score(X + offset, Y) == pytest.approx(ref.score(X, Y), abs=1e-6)


# ---------------------------------------------------------------- one output as a 1-D target
def test_a_one_d_target_gives_one_d_predictions_also_after_load(tmp_path, rand_data):
    """predict gave (n, 1) for a 1-D y, so y - predict(X) broadcast to (n, n)."""
    X, Y, _ = rand_data
    y = Y[:, 0]
    net = LLMRegressor(n_nodes=6).fit(X, y)
    column = LLMRegressor(n_nodes=6).fit(X, y[:, None])
    assert net.predict(X).shape == (len(X),) and column.predict(X).shape == (len(X), 1)
    assert np.array_equal(net.predict(X), column.predict(X)[:, 0])
    assert net.score(X, y) == column.score(X, y[:, None])
    net.save(tmp_path / "one.npz")
    column.save(tmp_path / "column.npz")
    assert load(tmp_path / "one.npz").predict(X).shape == (len(X),)
    assert load(tmp_path / "column.npz").predict(X).shape == (len(X), 1)
    net.fit(X, Y)  # a refit on (n, M) targets answers (n, M) again
    assert net.predict(X).shape == (len(X), 2)


def test_a_file_without_target_ndim_loads_with_two_d_outputs(tmp_path, saved_model):
    path, header = saved_model
    out = _rewrite(path, tmp_path / "old.npz",
                   header={k: v for k, v in header.items() if k != "target_ndim"})
    assert load(out).predict(np.zeros((3, 2))).shape == (3, 2)


@pytest.mark.parametrize("value", [1, 3, True, "1"])
def test_load_refuses_a_target_ndim_the_model_cannot_have(tmp_path, saved_model, value):
    path, header = saved_model  # two outputs: not a 1-D target
    out = _rewrite(path, tmp_path / "bad.npz", header={**header, "target_ndim": value})
    with pytest.raises(ModelFileError, match="target_ndim"):
        load(out)


# ---------------------------------------------------------------- scikit-learn's protocol
def _constructor_args(cls) -> list[str]:
    """The regressor's constructor arguments; the classifier takes them and stratified."""
    names = [p for p in inspect.signature(LLMRegressor.__init__).parameters if p != "self"]
    return names + (["stratified"] if cls is LLMClassifier else [])


@pytest.mark.parametrize("cls", [LLMRegressor, LLMClassifier])
def test_get_params_gives_every_constructor_argument_as_given(cls):
    sched = AdaptiveSchedule(n_epochs=3)
    gen = np.random.default_rng(1)
    net = cls(n_nodes=8, schedule=sched, som_topology=(2, 4), random_state=gen, progress=True)
    for deep in (True, False):
        params = net.get_params(deep=deep)
        assert list(params) == _constructor_args(cls)
        assert params["schedule"] is sched and params["random_state"] is gen
        assert params["som_topology"] == (2, 4) and params["progress"] is True
    assert cls(**cls(random_state=7).get_params()).random_state == 7


def test_the_classifier_takes_the_regressors_parameters_with_its_own_n_nodes():
    reg, clf = LLMRegressor().get_params(), LLMClassifier().get_params()
    assert list(clf) == [*reg, "stratified"]
    assert clf == {**reg, "n_nodes": 20, "stratified": True}
    assert repr(LLMClassifier()) == "LLMClassifier()"
    assert repr(LLMClassifier(n_nodes=10, ridge=0.5)) == "LLMClassifier(n_nodes=10, ridge=0.5)"


def test_set_params_sets_known_names_and_refuses_unknown_ones():
    net = LLMClassifier()
    assert net.set_params(n_nodes=5, stratified=False) is net
    assert net.n_nodes == 5 and net.stratified is False
    with pytest.raises(InvalidParameterError, match="'colour'.*valid parameters"):
        net.set_params(n_nodes=6, colour="red")
    assert net.n_nodes == 5  # nothing is set when a name is unknown


def test_save_load_keeps_an_integer_seed_and_the_progress_flag(tmp_path, rand_data):
    X, Y, _ = rand_data
    net = LLMRegressor(n_nodes=4, random_state=7, progress=True).fit(X, Y)
    net.save(tmp_path / "seed.npz")
    back = load(tmp_path / "seed.npz")
    assert back.random_state == 7 and back.progress is True
    assert back.get_params() == net.get_params()


def test_sklearn_clone_cross_validation_and_grid_search_accept_the_networks(rand_data):
    base = pytest.importorskip("sklearn.base")
    model_selection = pytest.importorskip("sklearn.model_selection")
    X, Y, lab = rand_data
    reg = LLMRegressor(n_nodes=4, random_state=7).fit(X, Y[:, 0])
    twin = base.clone(reg)
    assert twin.get_params() == reg.get_params() and not hasattr(twin, "w_in_")
    assert base.is_regressor(reg) and base.is_classifier(LLMClassifier())
    scores = model_selection.cross_val_score(LLMRegressor(n_nodes=4), X, Y[:, 0], cv=3)
    assert scores.shape == (3,) and np.all(np.isfinite(scores))
    acc = model_selection.cross_val_score(LLMClassifier(n_nodes=4), X, lab, cv=3)
    assert np.all(acc > 0.8)
    search = model_selection.GridSearchCV(LLMClassifier(), {"n_nodes": [2, 4]}, cv=2)
    assert search.fit(X, lab).best_params_["n_nodes"] in (2, 4)


def test_repr_shows_the_arguments_that_differ_from_their_defaults():
    assert repr(LLMRegressor()) == "LLMRegressor()"
    assert repr(LLMClassifier(n_nodes=20, beta_train=2)) == "LLMClassifier()"
    assert repr(LLMRegressor(n_nodes=8, random_state=7)) == \
        "LLMRegressor(n_nodes=8, random_state=7)"
    assert repr(LLMClassifier(10, stratified=False, beta_recall=math.inf)) == \
        "LLMClassifier(n_nodes=10, beta_recall=inf, stratified=False)"


# ---------------------------------------------------------------- pinned by mutation testing
def test_an_unknown_lstsq_mode_is_refused():
    rng = np.random.default_rng(0)
    with pytest.raises(InvalidParameterError, match="lstsq_mode"):
        LLMRegressor(lstsq_mode="dense").fit(rng.normal(size=(20, 2)), np.zeros(20))


@pytest.mark.parametrize("standardize", [False, True])
def test_the_distance_scale_is_the_mean_quantisation_distance(standardize):
    """scale_ (which makes beta dimensionless) is the mean distance of a training sample to
    its nearest prototype, in the internal coordinates."""
    rng = np.random.default_rng(3)
    X = rng.normal(size=(300, 2)) * [1.0, 4.0]
    net = LLMRegressor(n_nodes=7, standardize=standardize).fit(X, X[:, 0])
    Z = (X - net.x_mean_) / net.x_std_
    d = np.linalg.norm(Z[:, None, :] - net.w_in_[None, :, :], axis=2)
    assert net.scale_ == pytest.approx(d.min(axis=1).mean(), rel=1e-9)
    assert LLMRegressor(n_nodes=7, normalize_distance=False).fit(X, X[:, 0]).scale_ == 1.0


def test_both_ends_with_the_lstsq_optimum_for_the_moved_prototypes():
    """fit_method="both": lstsq start, adaptive epochs that move the prototypes, then an lstsq
    polish for the moved prototypes; "adaptive" keeps what the rules learnt."""
    rng = np.random.default_rng(2)
    X = rng.uniform(-1, 1, (400, 2))
    Y = np.c_[np.sin(2 * X[:, 0]) * X[:, 1], X[:, 0] ** 2]
    kw = dict(n_nodes=6, schedule=AdaptiveSchedule(n_epochs=3), random_state=1)
    for method, polished in (("both", True), ("adaptive", False)):
        net = LLMRegressor(fit_method=method, **kw).fit(X, Y)
        Z = (X - net.x_mean_) / net.x_std_
        g = network.activities(network.distances(Z, net.w_in_) / net.scale_, net.beta_train)
        w_out, A = lstsq.fit_outputs(Z, Y, g, net.w_in_, net.ridge, net.lstsq_mode)
        same = np.allclose(net.w_out_, w_out, atol=1e-9) and np.allclose(net.A_, A, atol=1e-9)
        assert same == polished, method


def test_a_subclass_without_its_own_init_keeps_the_estimator_protocol():
    class Tuned(LLMRegressor):
        pass

    net = Tuned(n_nodes=3, ridge=0.5)
    assert net.get_params()["n_nodes"] == 3 and net.get_params()["ridge"] == 0.5
    assert repr(net) == "Tuned(n_nodes=3, ridge=0.5)"
    assert Tuned(**net.get_params()).get_params() == net.get_params()


def test_auto_lstsq_mode_solves_node_by_node_beyond_the_joint_size_limit():
    """"auto" takes the joint fit only up to JOINT_MAX_PARAMS unknowns N (L + 1): beyond, its
    normal matrix would be too large, and the per-node fit is used."""
    rng = np.random.default_rng(0)
    n_in = 3
    n_nodes = lstsq.JOINT_MAX_PARAMS // (n_in + 1) + 1  # N (L + 1) just above the limit
    X, w_in = rng.normal(size=(40, n_in)), rng.normal(size=(n_nodes, n_in))
    Y = rng.normal(size=(40, 2))
    g = network.activities(network.distances(X, w_in), 1.0)  # dense: no winner-take-all
    auto = lstsq.fit_outputs(X, Y, g, w_in, 1e-3, "auto")
    local = lstsq.fit_local(X, Y, g, w_in, 1e-3)
    np.testing.assert_array_equal(auto[0], local[0])
    np.testing.assert_array_equal(auto[1], local[1])


def test_load_refuses_a_header_that_is_not_a_json_string(tmp_path, saved_model):
    path, _ = saved_model
    for header, match in ((None, "no JSON header"), (np.array(5.0), "no JSON header"),
                          (np.array("{not json"), "not valid JSON")):
        with np.load(path) as data:
            content = {k: data[k] for k in data.files if k != "header"}
        if header is not None:
            content["header"] = header
        with open(tmp_path / "bad.npz", "wb") as fh:
            np.savez(fh, **content)
        with pytest.raises(ModelFileError, match=match):
            load(tmp_path / "bad.npz")


def test_predict_proba_is_uniform_where_no_output_is_positive():
    """Rows without a positive output get 1/C for each of the C classes (documented), so every
    row is a distribution whatever the number of queried samples."""
    rng = np.random.default_rng(0)
    X = rng.normal(size=(60, 2))
    labels = np.array(["a", "b", "c"])[np.arange(60) % 3]
    clf = LLMClassifier(n_nodes=6).fit(X, labels)
    clf.w_out_ = -np.abs(clf.w_out_) - 1.0  # every output negative everywhere
    clf.A_ = np.zeros_like(clf.A_)
    for n in (1, 2, 5):
        proba = clf.predict_proba(X[:n])
        np.testing.assert_allclose(proba, np.full((n, 3), 1.0 / 3.0))
