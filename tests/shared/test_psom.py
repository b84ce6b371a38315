"""Tests of the PSOM (paper eq. 7-12): basis, manifold, completion, errors, persistence."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import least_squares

from sensorimotor import strict_json
from sensorimotor.checks import MAX_ABS
from sensorimotor.errors import SensorimotorError
from sensorimotor.psom import (
    PSOM,
    GridError,
    ModelFormatError,
    NotFittedError,
    PrototypeError,
    QueryError,
    chebyshev_nodes,
    equidistant_nodes,
    grid_points,
)
from sensorimotor.psom.basis import LagrangeBasis
from sensorimotor.psom.contraction import axis_factors, manifold
from sensorimotor.psom.model import PARALLEL_MIN_QUERIES


def random_nodes(rng: np.random.Generator, d: int, max_n: int = 4) -> list[np.ndarray]:
    """Random distinct, unevenly spaced node positions per axis."""
    nodes = []
    for _ in range(d):
        n = int(rng.integers(2, max_n + 1))
        gaps = rng.uniform(0.3, 1.0, n)
        nodes.append(rng.uniform(-2, 2) + np.cumsum(gaps))
    return nodes


def smooth_psom(rng: np.random.Generator, d: int = 3, D: int = 7, n: int = 4) -> PSOM:
    """A PSOM through a smooth random map whose first d components are s itself."""
    nodes = [equidistant_nodes(-1, 1, n) for _ in range(d)]
    G = grid_points(nodes)
    M = rng.normal(size=(d, D - d))
    W = np.c_[G, np.sin(G @ M * 0.7)]
    return PSOM(nodes).fit(W)


# -- basis: eq. (8), (9), Jacobian --------------------------------------------------------------
@pytest.mark.parametrize("seed", range(5))
def test_basis_is_kronecker_delta_at_nodes(seed):
    rng = np.random.default_rng(seed)
    nodes = random_nodes(rng, d=int(rng.integers(1, 5)))
    H, _ = LagrangeBasis(nodes).evaluate(grid_points(nodes))
    np.testing.assert_allclose(H, np.eye(H.shape[0]), atol=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_basis_sums_to_one_everywhere(seed):
    rng = np.random.default_rng(seed)
    nodes = random_nodes(rng, d=int(rng.integers(1, 5)))
    s = np.stack([rng.uniform(t.min() - 0.5, t.max() + 0.5, 200) for t in nodes], axis=1)
    basis = LagrangeBasis(nodes)
    for B in (1, 200):  # both the gathered (few points) and the outer-product path
        H, dH = basis.evaluate(s[:B])
        np.testing.assert_allclose(H.sum(axis=1), 1.0, atol=1e-11)
        np.testing.assert_allclose(dH.sum(axis=2), 0.0, atol=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_jacobian_matches_finite_differences(seed):
    rng = np.random.default_rng(seed)
    nodes = random_nodes(rng, d=3)
    W = rng.normal(size=(grid_points(nodes).shape[0], 5))
    psom = PSOM(nodes).fit(W)
    s = np.stack([rng.uniform(t.min(), t.max(), 50) for t in nodes], axis=1)
    J = psom.jacobian(s)
    h = 1e-6
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        fd = (psom.value(s + e) - psom.value(s - e)) / (2 * h)
        np.testing.assert_allclose(J[:, :, i], fd, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(psom.jacobian(s[0]), J[0], atol=1e-12)


def test_chebyshev_nodes_move_border_inward():
    t = chebyshev_nodes(0.0, 1.0, 3)
    assert 0 < t[0] < 0.1 and 0.9 < t[-1] < 1 and abs(t[1] - 0.5) < 1e-12


# -- completion ---------------------------------------------------------------------------------
def test_completion_returns_each_prototype_at_its_node():
    rng = np.random.default_rng(1)
    psom = smooth_psom(rng, d=2, D=5, n=3)
    W = psom.prototypes_
    X = W.copy()
    X[:, 2:] = np.nan  # give the grid coordinates, complete the rest
    out = psom.complete_batch(X)
    np.testing.assert_allclose(out.x, W, atol=1e-10)
    np.testing.assert_allclose(out.s, grid_points(psom.nodes), atol=1e-10)


def test_inverse_completion_recovers_the_manifold_point():
    rng = np.random.default_rng(2)
    psom = smooth_psom(rng, d=3, D=9, n=4)
    s_true = rng.uniform(-0.9, 0.9, (100, 3))
    X = psom.value(s_true)
    X[:, :3] = np.nan  # reverse direction: complete s from the 6 other components
    out = psom.complete_batch(X, n_starts=3)
    assert out.converged.all()
    assert np.median(np.abs(out.s - s_true)) < 1e-8
    assert not out.underdetermined.any()


def test_residual_no_worse_than_scipy_least_squares():
    rng = np.random.default_rng(3)
    psom = smooth_psom(rng, d=3, D=8, n=4)
    X = psom.value(rng.uniform(-1, 1, (40, 3))) + rng.normal(0, 0.05, (40, 8))
    X[:, :3] = np.nan
    C = np.where(np.isnan(X), 0.0, 1.0)
    ours = psom.complete_batch(X)
    for i in range(len(X)):
        c, x = np.sqrt(C[i]), np.nan_to_num(X[i])

        def fun(s, c=c, x=x):
            return c * (x - psom.value(s))

        def jac(s, c=c):
            return -c[:, None] * psom.jacobian(s)

        ref = least_squares(fun, ours.s[i] * 0 + psom.node_positions(
            psom.best_nodes(X[i:i + 1], C[i:i + 1])[0, 0]), jac=jac, method="lm")
        assert ours.residual[i] <= 2 * ref.cost + 1e-12  # scipy's cost is half the sum


@settings(max_examples=25, deadline=None)
@given(shift=st.lists(st.floats(-50, 50), min_size=6, max_size=6), seed=st.integers(0, 1000))
def test_completion_invariant_under_global_translation(shift, seed):
    rng = np.random.default_rng(seed)
    psom = smooth_psom(rng, d=2, D=6, n=3)
    t = np.array(shift)
    moved = PSOM(psom.nodes).fit(psom.prototypes_ + t)
    x = psom.value(rng.uniform(-0.8, 0.8, 2))
    x[:2] = np.nan
    a, b = psom.complete(x), moved.complete(x + t)
    np.testing.assert_allclose(a.s, b.s, atol=1e-6)
    np.testing.assert_allclose(a.x + t, b.x, atol=1e-6)


@settings(max_examples=25, deadline=None)
@given(log_scale=st.floats(-20, 20), seed=st.integers(0, 1000))
def test_completion_invariant_under_the_scale_of_the_weights(log_scale, seed):
    # Weights of 1e-15 once stopped the search at its start node, "converged": the
    # search's tolerances are absolute, so the weights are normalised before it.
    rng = np.random.default_rng(seed)
    psom = smooth_psom(rng, d=2, D=6, n=3)
    x = psom.value(rng.uniform(-0.8, 0.8, 2))
    x[:2] = np.nan
    c = np.where(np.isnan(x), 0.0, rng.uniform(0.1, 1.0, x.size))
    a, b = psom.complete(x, c), psom.complete(x, c * 10.0 ** log_scale)
    np.testing.assert_allclose(a.s, b.s, atol=1e-9)
    np.testing.assert_allclose(a.x, b.x, atol=1e-9)
    assert a.iterations == b.iterations and a.converged == b.converged
    # the scaled weights differ from the unscaled ones in the last bit: a residual at
    # round-off level (~1e-28) may differ relatively, so it is compared absolutely too
    lam = 10.0 ** log_scale
    assert np.isclose(b.residual, a.residual * lam, rtol=1e-6, atol=1e-20 * lam)


def test_tiny_weights_still_find_the_manifold_point():
    rng = np.random.default_rng(3)
    psom = smooth_psom(rng, d=2, D=6, n=4)
    s_true = np.array([0.37, -0.52])
    x = psom.value(s_true)
    x[:2] = np.nan
    out = psom.complete(x, np.where(np.isnan(x), 0.0, 1e-15))
    assert out.iterations > 0
    np.testing.assert_allclose(out.s, s_true, atol=1e-6)


def test_an_empty_batch_gives_an_empty_result():
    psom = smooth_psom(np.random.default_rng(0), d=2, D=6, n=3)
    out = psom.complete_batch(np.empty((0, 6)), np.empty((0, 6)))
    assert out.x.shape == (0, 6) and out.s.shape == (0, 2) and out.residual.shape == (0,)


def test_batch_equals_one_by_one():
    rng = np.random.default_rng(4)
    psom = smooth_psom(rng, d=3, D=7, n=3)
    B = 2 * PARALLEL_MIN_QUERIES  # big enough to be split over threads
    X = psom.value(rng.uniform(-1, 1, (B, 3)))
    mask = rng.random(X.shape) < 0.4
    mask[:, :3] = True  # missing s; other gaps vary per query
    X[mask] = np.nan
    X[np.arange(B), 3 + np.arange(B) % 4] = psom.value(rng.uniform(-1, 1, (B, 3)))[
        np.arange(B), 3 + np.arange(B) % 4]  # at least one given value per row
    batch = psom.complete_batch(X)
    for i in range(len(X)):
        one = psom.complete(X[i])
        # The same compiled search either way; an unweighted dimension adds exact zeros,
        # so even a batch whose queries weigh different dimensions agrees to the bit.
        np.testing.assert_array_equal(one.x, batch.x[i])
        assert one.residual == batch.residual[i]
        assert one.iterations == batch.iterations[i]
        assert one.converged == batch.converged[i]


@pytest.mark.parametrize("seed", range(6))
def test_compiled_manifold_matches_the_basis(seed):
    """The search's compiled axis-by-axis contraction equals H @ W and dH @ W."""
    rng = np.random.default_rng(seed)
    nodes = random_nodes(rng, d=int(rng.integers(1, 5)))
    basis = LagrangeBasis(nodes)
    W = rng.normal(size=(grid_points(nodes).shape[0], int(rng.integers(1, 6))))
    s = np.array([rng.uniform(t.min() - 0.3, t.max() + 0.3) for t in nodes])
    val, der = np.empty((basis.d, basis.n_max)), np.empty((basis.d, basis.n_max))
    axis_factors(s, basis.coef, basis.dcoef, basis.centre, basis.half_span,
                 basis.shape_array, val, der)
    w, jt = np.empty(W.shape[1]), np.empty((basis.d, W.shape[1]))
    manifold(W.ravel(), basis.shape_array, val, der, True, w, jt)
    H, dH = basis.evaluate(s[None])
    np.testing.assert_allclose(w, (H @ W)[0], rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(jt, (dH @ W)[:, 0], rtol=1e-10, atol=1e-10)


def test_weights_select_the_constraint():
    """A weighted extra dimension pulls the completion; weight 0 ignores it."""
    nodes = [equidistant_nodes(-1, 1, 3), equidistant_nodes(-1, 1, 3)]
    G = grid_points(nodes)
    psom = PSOM(nodes).fit(np.c_[G[:, 0] + G[:, 1], G[:, 0], G[:, 1]], dims=["sum", "a", "b"])
    x, c = psom.named_query(given={"sum": 0.5, "a": 0.0}, weights={"a": 1e-3})
    pulled = psom.complete(x, c)
    assert abs(pulled.x[0] - 0.5) < 1e-3 and abs(pulled.x[1]) < 0.01
    free = psom.complete([0.5, None, None])
    assert free.underdetermined and abs(free.x[0] - 0.5) < 1e-9


def test_multistart_keeps_lowest_residual():
    # A curve folding back on itself: x = s^2 has two preimages; only one is near s = 0.8.
    nodes = [equidistant_nodes(-1, 1, 5)]
    G = grid_points(nodes)
    psom = PSOM(nodes).fit(np.c_[G, G**2], dims=["s", "sq"])
    one = psom.complete([0.7, 0.64], c=[1e-4, 1.0], n_starts=1)
    many = psom.complete([0.7, 0.64], c=[1e-4, 1.0], n_starts=5)
    assert many.residual <= one.residual + 1e-15
    assert abs(many.s[0] - 0.8) < 1e-2


def test_search_stays_inside_the_box():
    nodes = [equidistant_nodes(0, 1, 3)]
    psom = PSOM(nodes, margin=0.1).fit(np.c_[grid_points(nodes)])
    out = psom.complete([5.0])
    assert out.s[0] == pytest.approx(1.1)
    bounded = PSOM(nodes, bounds=[(None, 0.5)]).fit(np.c_[grid_points(nodes)])
    assert bounded.complete([5.0]).s[0] == pytest.approx(0.5)


# -- persistence --------------------------------------------------------------------------------
def test_save_load_round_trip(tmp_path):
    rng = np.random.default_rng(5)
    psom = smooth_psom(rng, d=2, D=4, n=3)
    psom.fit(psom.prototypes_, dims=["a", "b", "c", "e"])
    path = tmp_path / "m.json"
    psom.save(path)
    back = PSOM.load(path)
    np.testing.assert_array_equal(back.prototypes_, psom.prototypes_)
    assert back.dims_ == psom.dims_ and back.content_hash() == psom.content_hash()
    x = [0.1, None, 0.2, None]
    np.testing.assert_array_equal(back.complete(x).x, psom.complete(x).x)
    other = PSOM(psom.nodes).fit(psom.prototypes_ + 1e-9)
    assert other.content_hash() != psom.content_hash()


def test_a_pickle_leaves_the_search_cache_behind():
    """The PSOM server pickles a model for its batch processes while its threads complete
    queries: the pickle holds the model, not the cache (derived, growing meanwhile)."""
    import pickle

    rng = np.random.default_rng(5)
    psom = smooth_psom(rng, d=2, D=6, n=3)
    fresh = pickle.dumps(psom)
    for k in range(1, 6):  # five different weightings, five cache entries
        psom.complete([0.1] * k + [None] * (6 - k))
    assert len(psom._restricted_cache) == 5
    assert len(pickle.dumps(psom)) == len(fresh)
    back = pickle.loads(pickle.dumps(psom))
    assert back._restricted_cache == {} and back.content_hash() == psom.content_hash()
    x = [0.1, None, 0.2, None, None, 0.3]
    np.testing.assert_array_equal(back.complete(x).x, psom.complete(x).x)
    unfitted = pickle.loads(pickle.dumps(PSOM(psom.nodes)))
    with pytest.raises(NotFittedError):
        unfitted.complete(x)


@pytest.mark.parametrize("option", [{"margin": 5.0}, {"n_starts": 3}, {"max_iter": 7},
                                    {"bounds": [(0.0, 0.5), (None, None)]}])
def test_content_hash_covers_the_search_options(option):
    """Options change the answers, so a model with other options is another model."""
    rng = np.random.default_rng(5)
    psom = smooth_psom(rng, d=2, D=4, n=3)
    same = PSOM(psom.nodes).fit(psom.prototypes_)
    changed = PSOM(psom.nodes, **option).fit(psom.prototypes_)
    assert same.content_hash() == psom.content_hash()
    assert changed.content_hash() != psom.content_hash()


@pytest.mark.parametrize("doc, match", [
    ([1, 2], "JSON object"),
    ({"format": "other", "nodes": [], "prototypes": []}, "not a sensorimotor.psom"),
    ({"nodes": [[0, 1]]}, "lacks"),
    ({"nodes": [[0, 1]], "prototypes": [[0], [1]], "options": {"speed": 1}}, "options"),
])
def test_bad_documents_are_refused(doc, match):
    with pytest.raises(ModelFormatError, match=match):
        PSOM.from_dict(doc)


def test_load_refuses_non_json(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text("{not json")
    with pytest.raises(ModelFormatError, match="not JSON"):
        PSOM.load(path)


# -- bad input ----------------------------------------------------------------------------------
@pytest.fixture
def psom3():
    nodes = [equidistant_nodes(0, 1, 3), equidistant_nodes(0, 1, 3)]
    G = grid_points(nodes)
    return PSOM(nodes).fit(np.c_[G, G.sum(axis=1)], dims=["a", "b", "s"])


@pytest.mark.parametrize("x, c, match", [
    ([0.1, 0.2], None, "3 components"),
    ([0.1, 0.2, 0.3, 0.4], None, "3 components"),
    ([np.inf, 0.2, None], None, "not finite"),
    ([None, 0.2, None], [1, 1, 0], "missing"),
    ([0.1, 0.2, None], [1, -1, 0], ">= 0"),
    ([0.1, 0.2, None], [1, np.nan, 0], ">= 0"),
    ([0.1, 0.2, None], [0, 0, 0], "all weights are zero"),
    ([None, None, None], None, "all weights are zero"),
    ([0.1, 0.2, None], [1, 1], "3 components"),
    ([True, 0.2, None], None, "numbers or null"),
    (["0.1", 0.2, None], None, "numbers or null"),
])
def test_bad_queries_raise_query_error(psom3, x, c, match):
    with pytest.raises(QueryError, match=match):
        psom3.complete(x, c)


def test_manifold_locations_are_checked(psom3):
    # a location of the wrong length once gave w at a broadcast point, silently
    for s, match in (([0.5], "2 grid coordinates"), ([0.5, 0.5, 0.5], "2 grid coordinates"),
                     (np.zeros((2, 2, 1)), "2 grid coordinates"), (["a", 0.5], "numbers"),
                     ([np.nan, 0.5], "finite")):
        for method in (psom3.value, psom3.jacobian):
            with pytest.raises(QueryError, match=match):
                method(s)
    assert psom3.value([0.5, 0.5]).shape == (3,) and psom3.value(np.zeros((4, 2))).shape == (4, 3)
    line = PSOM([equidistant_nodes(0, 1, 3)]).fit([[0.0, 0.0], [0.5, 0.25], [1.0, 1.0]])
    assert line.value(0.5).shape == (2,)  # d = 1: a plain number is one location


def test_best_nodes_and_node_positions_check_their_input(psom3):
    with pytest.raises(QueryError, match="all weights are zero"):
        psom3.best_nodes(np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(QueryError, match="3 components"):
        psom3.best_nodes(np.zeros((1, 2)), np.ones((1, 2)))
    with pytest.raises(QueryError, match="3 components"):
        psom3.best_nodes(np.array([0.5, 0.2]), np.array([1.0, 0.0]))  # 1-D: not rows
    with pytest.raises(QueryError, match="k must be"):
        psom3.best_nodes(np.zeros((1, 3)), np.ones((1, 3)), k=0)
    with pytest.raises(QueryError, match="node indices"):
        psom3.node_positions(np.array([10_000]))
    with pytest.raises(QueryError, match="n_threads"):
        psom3.complete_batch(np.zeros((2, 3)), n_threads="a")


@pytest.mark.parametrize("options, match", [
    ({"margin": "a"}, "margin"), ({"margin": None}, "margin"), ({"margin": np.inf}, "margin"),
    ({"n_starts": "a"}, "n_starts"), ({"n_starts": [1]}, "n_starts"),
    ({"n_starts": 1.5}, "n_starts"), ({"max_iter": 10**30}, "max_iter must be at most"),
    ({"max_iter": 1e30}, "max_iter"), ({"bounds": 3}, "bounds"),
    ({"bounds": [[0], [1]]}, "bounds of axis 0"), ({"bounds": [["a", 1], [0, 1]]}, "bounds"),
])
def test_bad_options_are_refused(options, match):
    with pytest.raises(SensorimotorError, match=match):
        PSOM([equidistant_nodes(0, 1, 3), equidistant_nodes(0, 1, 3)], **options)


def test_node_counts_must_be_integers():
    for make in (equidistant_nodes, chebyshev_nodes):
        for n in (2.5, "3", 1, True):
            with pytest.raises(GridError, match="integer number of nodes"):
                make(0, 1, n)


def test_model_files_that_cannot_be_read_say_so(tmp_path):
    binary = tmp_path / "m.npy"
    np.save(binary, np.zeros(3))
    for path, match in ((binary, "not JSON"), (tmp_path / "absent.json", "cannot read"),
                        (tmp_path, "cannot read")):
        with pytest.raises(ModelFormatError, match=match):
            PSOM.load(path)
    doc = smooth_psom(np.random.default_rng(0), d=2, D=4, n=3).to_dict()
    with pytest.raises(SensorimotorError, match="dims"):
        PSOM.from_dict({**doc, "dims": 3})


def test_bad_named_queries(psom3):
    with pytest.raises(QueryError, match="unknown dimension"):
        psom3.named_query(given={"zz": 1.0})
    with pytest.raises(QueryError, match="unknown dimension"):
        psom3.named_query(given={"a": 1.0}, weights={"q": 1.0})


def test_bad_start_point(psom3):
    with pytest.raises(QueryError, match="s0"):
        psom3.complete([0.1, 0.2, None], s0=[0.1])


@pytest.mark.parametrize("nodes, match", [
    ([[0.0]], "at least 2 nodes"),
    ([[0.0, 1.0], [0.5, 0.5, 1.0]], "duplicate"),
    ([[0.0, np.nan]], "finite"),
    ([], "at least one axis"),
    (np.array([0.0, 1.0]), "list of per-axis"),
    ([["a", "b"]], "numbers"),
    (None, "list of per-axis"),
    (3, "list of per-axis"),
])
def test_bad_grids_raise_grid_error(nodes, match):
    with pytest.raises(GridError, match=match):
        PSOM(nodes)


@pytest.mark.parametrize("W, dims, match", [
    (np.zeros((4, 2)), None, r"shape \(3, D\)"),
    (np.full((3, 2), np.nan), None, "finite"),
    (np.zeros((3, 2)), ["a"], "unique names"),
    (np.zeros((3, 2)), ["a", "a"], "unique names"),
])
def test_bad_prototypes_raise_prototype_error(W, dims, match):
    with pytest.raises(PrototypeError, match=match):
        PSOM([[0.0, 0.5, 1.0]]).fit(W, dims=dims)


def test_unfitted_psom_says_so():
    with pytest.raises(NotFittedError, match="fit"):
        PSOM([[0.0, 1.0]]).complete([0.5])


def test_all_errors_share_the_library_root():
    for exc in (GridError, PrototypeError, QueryError, NotFittedError, ModelFormatError):
        assert issubclass(exc, SensorimotorError)


@given(st.floats(1e-6, 0.95))
@settings(max_examples=40, deadline=None)
def test_a_start_where_the_gradient_vanishes_but_a_residual_is_left_is_not_the_answer(t):
    """u -> u^2 from nodes 0, 0.5, 1: for a small u^2 the nearest node is u = 0, where the
    slope is 0 and Gauss-Newton sees no curvature. The search must leave it (it answered
    u = 0, "converged", with the residual of a local maximum), for single and batch."""
    psom = PSOM([[0.0, 0.5, 1.0]]).fit([[0.0, 0.0], [0.5, 0.25], [1.0, 1.0]], dims=["u", "u2"])
    single = psom.complete([None, t])
    batch = psom.complete_batch(np.array([[np.nan, t]]))
    for x, residual, converged in ((single.x, single.residual, single.converged),
                                   (batch.x[0], batch.residual[0], batch.converged[0])):
        assert converged and residual < 1e-12
        assert x[0] == pytest.approx(np.sqrt(t), abs=1e-6)


def test_empty_batches_of_locations_and_queries_give_empty_results(psom3):
    """(0, d) locations raised numpy's reshape ValueError; an empty batch of best_nodes a
    ZeroDivisionError from the compiled kernel."""
    assert psom3.value(np.zeros((0, 2))).shape == (0, 3)
    assert psom3.jacobian(np.zeros((0, 2))).shape == (0, 3, 2)
    index = psom3.best_nodes(np.zeros((0, 3)), np.zeros((0, 3)), k=2)
    assert index.shape == (0, 2) and index.dtype.kind == "i"
    assert psom3.node_positions(index).shape == (0, 2, 2)


def test_complex_prototypes_and_nodes_are_refused():
    """numpy dropped the imaginary part with a warning (nodes then looked like duplicates)."""
    with pytest.raises(PrototypeError, match="real numbers"):
        PSOM([[0.0, 0.5, 1.0]]).fit(np.ones((3, 2)) + 1j)
    with pytest.raises(GridError, match="real numbers"):
        PSOM([np.array([0.0, 1j])])


def test_an_overflowing_completion_is_not_called_converged(psom3):
    """A value like 1e200 overflows the residual: it came back inf with converged=True."""
    batch = psom3.complete_batch(np.array([[1e200, 0.5, np.nan], [0.3, 0.3, np.nan]]))
    assert not np.isfinite(batch.residual[0]) and not batch.converged[0]
    assert batch.converged[1] and np.isfinite(batch.residual[1])


def test_fit_takes_a_copy_of_the_prototypes():
    """The model kept the caller's array: reusing it changed the model under the search's
    cached copy, and a query then came back contradicting its own given values."""
    nodes = [equidistant_nodes(0, 1, 3)]
    W = np.c_[grid_points(nodes), grid_points(nodes) ** 2]
    psom = PSOM(nodes).fit(W)
    before = psom.complete([None, 0.25])
    W[:] = 0.0
    after = psom.complete([None, 0.25])
    np.testing.assert_array_equal(after.x, before.x)
    assert not np.shares_memory(psom.prototypes_, W)


@settings(max_examples=25, deadline=None)
@given(log_unit=st.floats(-12, 12), seed=st.integers(0, 1000))
def test_completion_invariant_under_the_unit_of_the_values(log_unit, seed):
    """Values in units of 1e-7 had a gradient below the search's absolute gtol at the start:
    it answered the start node after 0 iterations, "converged"."""
    rng = np.random.default_rng(seed)
    psom = smooth_psom(rng, d=2, D=6, n=3)
    unit = 10.0 ** log_unit
    scaled = PSOM(psom.nodes).fit(psom.prototypes_ * unit)
    x = psom.value(rng.uniform(-0.8, 0.8, 2))
    x[:2] = np.nan
    a, b = psom.complete(x), scaled.complete(x * unit)
    np.testing.assert_allclose(a.s, b.s, atol=1e-7)
    np.testing.assert_allclose(a.x * unit, b.x, rtol=1e-7, atol=1e-7 * unit)
    assert b.converged == a.converged and b.iterations > 0


def test_a_search_that_stalls_on_a_saddle_leaves_it():
    """c = a^2 + b given b and c: from the start node a = 0 (flat along a) the search stopped
    on its step tolerance at a compromise b, "converged" with residual 0.004, although
    a = 0.3 answers exactly."""
    nodes = [equidistant_nodes(0, 1, 3), equidistant_nodes(0, 2, 4)]
    G = grid_points(nodes)
    psom = PSOM(nodes).fit(np.c_[G, G[:, 0] ** 2 + G[:, 1]])
    out = psom.complete([None, 0.7, 0.79])
    assert out.converged and out.residual < 1e-12
    np.testing.assert_allclose(out.s, [0.3, 0.7], atol=1e-6)


@pytest.mark.parametrize("W, match", [
    ([[0.0], [1.0, 2.0], [3.0]], "real numbers"),  # ragged: numpy's own ValueError before
    ([["0"], ["1"], ["2"]], "real numbers"),  # strings were parsed as numbers
    (np.ones((3, 2)) * 1e160, "beyond"),  # every completion overflowed to x = 0
])
def test_prototypes_that_are_not_usable_numbers_are_refused(W, match):
    with pytest.raises(PrototypeError, match=match):
        PSOM([[0.0, 0.5, 1.0]]).fit(W)


def test_a_ragged_node_axis_is_a_grid_error():
    with pytest.raises(GridError, match="real numbers"):
        PSOM([[[0.0, 1.0], [2.0]]])


def test_open_bounds_are_saved_as_strict_json(tmp_path):
    """+-inf bounds (documented as open sides) were written as Infinity: not JSON, and
    refused by the gateway's strict parser when the file was uploaded."""
    nodes = [equidistant_nodes(0, 1, 3)]
    psom = PSOM(nodes, bounds=[(-np.inf, 2.0)]).fit(np.c_[grid_points(nodes)])
    path = tmp_path / "open.json"
    psom.save(path)
    doc = strict_json.loads(path.read_text())
    assert doc["options"]["bounds"] == [[None, 2.0]]
    back = PSOM.load(path)
    assert back.content_hash() == psom.content_hash()
    np.testing.assert_array_equal(back.lower_, psom.lower_)


# -- pinned by mutation testing -----------------------------------------------------------------
def test_bounds_with_an_empty_interval_are_refused():
    nodes = [equidistant_nodes(0, 1, 3)]
    for pair in ((0.5, 0.5), (0.6, 0.4)):
        with pytest.raises(QueryError, match="low must be below high"):
            PSOM(nodes, bounds=[pair])


def test_prototypes_in_grid_shape_fit_as_their_flat_rows():
    """fit takes (n_1, ..., n_d, D) as well as (N, D), in C order of the grid."""
    nodes = [equidistant_nodes(0, 1, 3), equidistant_nodes(-1, 1, 4)]
    G = grid_points(nodes)
    W = np.c_[G, np.sin(G[:, 0] * G[:, 1])]
    flat = PSOM(nodes).fit(W)
    shaped = PSOM(nodes).fit(W.reshape(3, 4, 3))
    np.testing.assert_array_equal(shaped.prototypes_, flat.prototypes_)
    assert shaped.content_hash() == flat.content_hash()


def test_prototypes_up_to_max_abs_are_accepted():
    """Only values *beyond* MAX_ABS are refused."""
    W = np.array([[0.0], [MAX_ABS], [-MAX_ABS]])
    PSOM([[0.0, 0.5, 1.0]]).fit(W)
    with pytest.raises(PrototypeError, match="beyond"):
        PSOM([[0.0, 0.5, 1.0]]).fit(np.nextafter(W, np.inf))


def test_node_positions_cover_every_node_index(psom3):
    n = psom3.prototypes_.shape[0]
    np.testing.assert_array_equal(psom3.node_positions(np.arange(n)), grid_points(psom3.nodes))
    for bad in (np.array([-1]), np.array([n]), np.array([0.0])):
        with pytest.raises(QueryError, match="node indices"):
            psom3.node_positions(bad)


def test_multistart_sums_iterations_over_the_k_best_nodes_and_keeps_the_best():
    """n_starts = k searches from the k best nodes (capped at the node count, however many
    dimensions the model has): iterations add up, the lowest residual wins; a given s0 takes
    the place of the first start."""
    nodes = [equidistant_nodes(-1, 1, 5)]
    G = grid_points(nodes)
    psom = PSOM(nodes).fit(np.c_[G, G**2])  # D = 2 < N = 5
    x, c = [0.7, 0.64], [1e-4, 1.0]
    index = psom.best_nodes(np.array([x]), np.array([c]), k=5)[0]
    single = [psom.complete(x, c, s0=psom.node_positions(i), n_starts=1) for i in index]
    for k in range(1, 8):
        many = psom.complete(x, c, n_starts=k)
        used = single[:k]
        assert many.iterations == sum(o.iterations for o in used)
        assert many.residual == min(o.residual for o in used)
    s0 = [0.05]
    from_s0 = psom.complete(x, c, s0=s0, n_starts=1)
    both = psom.complete(x, c, s0=s0, n_starts=3)
    assert both.iterations == from_s0.iterations + single[1].iterations + single[2].iterations


def test_exactly_d_weights_are_not_underdetermined(psom3):
    assert not psom3.complete([0.2, None, 0.5]).underdetermined  # 2 weights, d = 2
    assert psom3.complete([None, None, 0.5]).underdetermined  # 1 weight
    line = PSOM([equidistant_nodes(0, 1, 3)]).fit([[0.0, 0.0], [0.5, 0.25], [1.0, 1.0]])
    assert not line.complete([None, 0.25]).underdetermined


def test_booleans_are_refused_in_a_float_query_list_too(psom3):
    """[True, 0.2, None] went through the object path; a list without None must as well."""
    with pytest.raises(QueryError, match="numbers or null"):
        psom3.complete([True, 0.2, 0.3])
    with pytest.raises(QueryError, match="numbers or null"):
        psom3.complete([0.1, 0.2, 0.3], c=[True, 1, 1])


def test_a_start_point_must_be_finite(psom3):
    for s0 in ([np.nan, 0.5], [0.5, np.inf]):
        with pytest.raises(QueryError, match="s0 must be finite"):
            psom3.complete([0.1, 0.2, None], s0=s0)


def test_named_queries_need_dimension_names():
    nodes = [equidistant_nodes(0, 1, 3)]
    psom = PSOM(nodes).fit(np.c_[grid_points(nodes), grid_points(nodes) ** 2])
    with pytest.raises(QueryError, match="no dimension names"):
        psom.named_query(given={"a": 1.0})


def test_a_two_dimensional_node_axis_is_a_grid_error():
    with pytest.raises(GridError, match="1-D list"):
        PSOM([[[0.0, 1.0], [2.0, 3.0]]])
    with pytest.raises(GridError, match="1-D list"):
        PSOM([[0.0, 1.0], np.zeros((2, 2))])


def test_best_nodes_break_ties_by_the_lower_index():
    """Nodes at the same weighted distance come in index order (documented), so the start of
    the search does not depend on the order the kernel happens to visit them."""
    psom = PSOM([equidistant_nodes(0, 1, 4)]).fit([[0.0], [1.0], [0.0], [0.0]])
    X, C = np.zeros((1, 1)), np.ones((1, 1))
    np.testing.assert_array_equal(psom.best_nodes(X, C, k=1), [[0]])
    np.testing.assert_array_equal(psom.best_nodes(X, C, k=2), [[0, 2]])
    np.testing.assert_array_equal(psom.best_nodes(X, C, k=4), [[0, 2, 3, 1]])


def test_the_flat_axis_probe_stays_inside_the_bounds():
    """w = u^2 + u^3 from the node u = 0, which is flat, at the lower bound 0: the probe a
    tenth of the span below (u = -0.1, w = 0.009 exactly) is outside the box and must not be
    taken, however well it fits; the answer inside is u ~ 0.0908."""
    u = np.array([-1.0, 0.0, 0.5, 1.0])  # 4 nodes: the cubic is represented exactly
    psom = PSOM([u], bounds=[(0.0, 1.0)]).fit(np.c_[u, u**2 + u**3])
    out = psom.complete([None, 0.009])
    assert 0.0 <= out.s[0] <= 1.0
    assert out.converged and out.residual < 1e-20
    assert out.s[0] ** 2 + out.s[0] ** 3 == pytest.approx(0.009, abs=1e-12)


@pytest.mark.parametrize("bounds, answer", [((-1.0, 0.2), -0.3), ((-0.2, 1.0), 0.3)])
def test_a_symmetric_flank_is_left_towards_the_side_with_room(bounds, answer):
    """u -> u^2 from the flat node u = 0: both probes fit alike, and only the side with room
    to descend holds the answer inside the bounds (the other ends on its bound)."""
    psom = PSOM([[-1.0, 0.0, 1.0]], bounds=[bounds]).fit([[-1.0, 1.0], [0.0, 0.0], [1.0, 1.0]])
    out = psom.complete([None, 0.09])
    assert out.converged and out.residual < 1e-20
    assert out.s[0] == pytest.approx(answer, abs=1e-9)


def test_max_iter_caps_the_iterations_of_each_start():
    """A search cut off by max_iter did exactly max_iter iterations and is not converged."""
    nodes = [equidistant_nodes(-1, 1, 4)] * 2
    G = grid_points(nodes)
    W = np.c_[G, np.sin(1.3 * G[:, 0] + 0.4 * G[:, 1]), np.cos(G[:, 0] - 0.9 * G[:, 1])]
    x = [None, None, 0.35, 0.6]
    free = PSOM(nodes).fit(W).complete(x)
    assert free.converged and free.iterations > 3
    for limit in (1, 2, 3):
        cut = PSOM(nodes, max_iter=limit).fit(W)
        out = cut.complete(x)
        assert out.iterations == limit and not out.converged
        assert cut.complete(x, n_starts=2).iterations <= 2 * limit


@pytest.mark.parametrize("seed", range(3))
def test_answers_on_the_box_are_first_order_optimal(seed):
    """Targets beyond the box are answered on its border: converged, and there the gradient
    of the residual (from the analytic Jacobian) points out of the box on every bound axis
    and vanishes on the free ones (KKT)."""
    rng = np.random.default_rng(seed)
    psom = smooth_psom(rng, d=2, D=6, n=4)
    X = psom.value(rng.uniform(-1.6, 1.6, (200, 2)))  # the box is [-1.2, 1.2]^2
    X[:, :2] = np.nan
    out = psom.complete_batch(X)
    assert out.converged.all()
    lo, hi = psom.lower_, psom.upper_
    assert np.all((out.s >= lo) & (out.s <= hi))
    on_lo, on_hi = out.s <= lo + 1e-12, out.s >= hi - 1e-12
    assert on_lo.any() and on_hi.any()
    r = np.nan_to_num(X - out.x)[:, 2:]  # (B, 4) residual of the weighted components
    J = psom.jacobian(out.s)[:, 2:, :]  # (B, 4, 2)
    descent = np.einsum("bmi,bm->bi", J, r)  # minus half the gradient of the residual
    scale = np.abs(J).max() * (np.abs(r).max() + 1e-3)
    free = ~(on_lo | on_hi)
    assert np.all(np.abs(descent[free]) <= 1e-4 * scale)
    assert np.all(descent[on_lo] <= 1e-4 * scale) and np.all(descent[on_hi] >= -1e-4 * scale)


@pytest.mark.parametrize("t", [1e-3, 1e-4, 1e-6])
def test_a_flat_start_is_left_for_small_targets_too(t):
    """The parabola of the property test of a vanishing gradient, at u^2 = t below
    0.00125 = h^2 / 2 (h = 0.05), where hypothesis may not look: the first probe overshoots,
    and the start node's local maximum used to be answered as converged."""
    psom = PSOM([[0.0, 0.5, 1.0]]).fit([[0.0, 0.0], [0.5, 0.25], [1.0, 1.0]])
    out = psom.complete([None, t])
    assert out.residual < 1e-12 and out.s[0] == pytest.approx(np.sqrt(t), abs=1e-6)


def test_a_flat_start_on_a_bound_is_left_for_a_small_target():
    """The parabola bounded to [0, 1]: its vertex, the start node, is on the bound, so only
    one side can be probed."""
    u = np.array([0.0, 0.5, 1.0])
    psom = PSOM([u], bounds=[(0.0, 1.0)]).fit(np.c_[u, u**2])
    out = psom.complete([None, 1e-4])
    assert out.residual < 1e-12 and out.s[0] == pytest.approx(0.01, abs=1e-6)


def test_multistart_answers_the_best_of_its_starts():
    """n_starts = k: k searches from the k best nodes; the completion is the one with the
    lowest residual (not the first), and iterations add up over the starts."""
    nodes = [equidistant_nodes(-1, 1, 6)]
    G = grid_points(nodes)[:, 0]
    psom = PSOM(nodes).fit(np.c_[G, np.sin(4.0 * G) + 0.3 * G])  # a wiggly curve
    rng = np.random.default_rng(0)
    X = np.c_[rng.uniform(-1, 1, 200), rng.uniform(-1.2, 1.4, 200)]
    C = np.c_[np.full(200, 0.05), np.ones(200)]
    k = 3
    index = psom.best_nodes(X, C, k=k)
    single = [psom.complete_batch(X, C, S0=psom.node_positions(index[:, j]), n_starts=1)
              for j in range(k)]
    R = np.stack([o.residual for o in single], axis=1)
    many = psom.complete_batch(X, C, n_starts=k)
    np.testing.assert_array_equal(many.residual, R.min(axis=1))
    np.testing.assert_array_equal(many.iterations, sum(o.iterations for o in single))
    best = R.argmin(axis=1)
    np.testing.assert_array_equal(many.s, np.stack([single[j].s[b] for b, j in enumerate(best)]))
    assert (best > 0).sum() >= 10  # the nearest node is often not where the best answer is


def test_a_query_on_a_constant_dimension_only_is_answered():
    """The values' scale of the weighted dimensions is 0 when they are constant over the
    nodes: the search then keeps the weights as they are (no scale to divide by)."""
    nodes = [equidistant_nodes(0, 1, 3)]
    psom = PSOM(nodes).fit(np.c_[grid_points(nodes), np.full(3, 2.0)])
    out = psom.complete([None, 3.0])
    assert out.converged and out.residual == pytest.approx(1.0)
    assert out.x[1] == pytest.approx(2.0) and 0.0 <= out.s[0] <= 1.0
