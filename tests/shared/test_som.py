"""Tests of the Kohonen SOM (sensorimotor.som)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sensorimotor.errors import InvalidInputError
from sensorimotor.som import (
    SOM,
    SOMError,
    SOMNotFittedError,
    SOMSchedule,
    grid_lattice,
    near_square_shape,
)


def test_chain_on_a_line_becomes_ordered():
    rng = np.random.default_rng(0)
    t = rng.uniform(0, 1, 500)
    X = np.c_[t, 0.01 * rng.normal(size=500)]
    som = SOM((10,), random_state=0).fit(X)
    x = som.prototypes_[:, 0]
    d = np.diff(x)
    assert np.all(d > 0) or np.all(d < 0)
    assert x.min() < 0.1 and x.max() > 0.9


def test_grid_unfolds_on_a_square_preserving_neighbourhoods():
    rng = np.random.default_rng(1)
    X = rng.uniform(0, 1, (2000, 2))
    som = SOM((5, 5), random_state=1).fit(X)
    assert som.quantization_error(X) < 0.12
    lat = som.lattice_
    w = som.prototypes_
    lat_d = np.linalg.norm(lat[:, None] - lat[None], axis=2)
    in_d = np.linalg.norm(w[:, None] - w[None], axis=2)
    neighbours = in_d[lat_d == 1].mean()
    far = in_d[lat_d >= 3].mean()
    assert neighbours < 0.35 * far


def test_caller_chosen_topology_as_coordinates():
    ring = np.c_[np.cos(np.linspace(0, 2 * np.pi, 12, endpoint=False)),
                 np.sin(np.linspace(0, 2 * np.pi, 12, endpoint=False))] * 2.0
    rng = np.random.default_rng(2)
    ang = rng.uniform(0, 2 * np.pi, 1000)
    X = np.c_[np.cos(ang), np.sin(ang)] * (1 + 0.02 * rng.normal(size=(1000, 1)))
    som = SOM(ring, random_state=2).fit(X)
    assert som.prototypes_.shape == (12, 2)
    radii = np.linalg.norm(som.prototypes_, axis=1)
    assert np.all(np.abs(radii - 1) < 0.15)
    # ring neighbours stay neighbours on the circle
    gaps = np.linalg.norm(som.prototypes_ - np.roll(som.prototypes_, 1, axis=0), axis=1)
    assert gaps.max() < 1.0


def test_lattice_helpers():
    assert grid_lattice((2, 3)).shape == (6, 2)
    assert near_square_shape(12) == (3, 4)
    assert near_square_shape(7) == (1, 7)


def test_som_errors():
    with pytest.raises(SOMError):
        SOM((0, 3)).fit(np.zeros((10, 2)))
    with pytest.raises(SOMError):
        SOM((5,)).fit(np.zeros((3, 2)))
    with pytest.raises(InvalidInputError):
        SOM((2,)).fit(np.full((5, 2), np.nan))
    with pytest.raises(SOMNotFittedError, match="fit"):  # not an input error: a RuntimeError
        SOM((2,)).predict(np.zeros((1, 2)))


# ---------------------------------------------------------------- input validation
@pytest.mark.parametrize("X", [
    [["a", "b"]] * 10,
    [[1.0, 2.0], [1.0]] * 5,
    np.array([[1.0, "x"]] * 10, dtype=object),
    np.zeros((10, 0)),
    np.ones((10, 2)) * 1e300,
    np.ones((10, 2)) * 1j,
])
def test_fit_refuses_bad_data(X):
    with pytest.raises(SOMError):
        SOM((2,)).fit(X)


@pytest.mark.parametrize("topology", [("a",), ((2, 3),), (2.5,), (True,), [["a", "b"]],
                                      [[0.0, 1.0], [2.0]]])
def test_fit_refuses_bad_topology(topology):
    with pytest.raises(SOMError):
        SOM(topology).fit(np.random.default_rng(0).normal(size=(20, 2)))


@pytest.mark.parametrize("kwargs", [{"sigma_start": 0}, {"sigma_start": float("nan")},
                                    {"sigma_end": -1}, {"sigma_end": 0.0}, {"n_epochs": 0},
                                    {"n_epochs": 1.5}, {"sigma_start": "1"}])
def test_schedule_refuses_bad_values(kwargs):
    with pytest.raises(SOMError):
        SOMSchedule(**kwargs)


def test_fit_refuses_a_non_schedule():
    with pytest.raises(SOMError, match="SOMSchedule"):
        SOM((2,), schedule={}).fit(np.zeros((5, 2)))


def test_predict_refuses_nan_and_overflow():
    som = SOM((3,)).fit(np.random.default_rng(0).normal(size=(30, 2)))
    for X in ([[np.nan, 0.0]], [[1e155, 0.0]], [["a", "b"]]):
        with pytest.raises(SOMError):
            som.predict(X)
    with pytest.raises(SOMError):
        som.quantization_error([[np.inf, 0.0]])


@pytest.mark.parametrize("n", [0, -4, 2.0, "4"])
def test_near_square_shape_refuses_non_positive_ints(n):
    with pytest.raises(SOMError):
        near_square_shape(n)


@pytest.mark.parametrize("random_state", [-1, 1.5, "a"])
def test_fit_refuses_bad_random_state(random_state):
    with pytest.raises(SOMError, match="random_state"):
        SOM((2,), random_state=random_state).fit(np.zeros((5, 2)))


def test_random_state_accepts_none_int_and_generator():
    X = np.random.default_rng(0).normal(size=(30, 3))
    lattice = np.zeros((2, 5)) + np.arange(2)[:, None]  # q > L: a random-subset start
    for rs in (None, 0, np.int64(2), np.random.default_rng(1)):
        assert SOM(lattice, random_state=rs).fit(X).prototypes_.shape == (2, 3)


@settings(max_examples=15, deadline=None)
@given(exponent=st.integers(-100, 140))
def test_fit_is_scale_equivariant_below_the_overflow_limit(exponent):
    X = np.random.default_rng(0).uniform(0, 1, (200, 2))
    s = 10.0**exponent
    ref = SOM((3, 3), random_state=0).fit(X).prototypes_
    assert np.allclose(SOM((3, 3), random_state=0).fit(X * s).prototypes_ / s, ref, atol=1e-9)


@pytest.mark.parametrize("topology, n", [((1, 1), 1), ((1, 1, 1), 2), ((2, 1, 1), 2)])
def test_fewer_samples_than_lattice_axes_still_fit(topology, n):
    """The PCA start took q principal axes of n samples that have fewer: numpy's matmul
    ValueError."""
    X = np.random.default_rng(0).normal(size=(n, 3))
    som = SOM(topology).fit(X)
    assert som.prototypes_.shape == (int(np.prod(topology)), 3)
    assert np.isfinite(som.prototypes_).all()


def test_lattice_coordinates_that_overflow_are_refused():
    """Coordinates of 1e200 raised Python's OverflowError from sigma ** 2."""
    with pytest.raises(SOMError, match="overflow"):
        SOM(np.array([[0.0], [1e200]])).fit(np.random.default_rng(0).normal(size=(5, 2)))


@pytest.mark.parametrize("shape", [3, None, "ab"])
def test_grid_lattice_refuses_a_non_sequence(shape):
    with pytest.raises(SOMError, match="grid shape"):
        grid_lattice(shape)


def test_a_list_of_ints_is_a_grid_shape_like_a_tuple():
    X = np.random.default_rng(0).uniform(size=(100, 2))
    som = SOM([4, 6]).fit(X)
    assert som.lattice_.shape == (24, 2)
    assert np.array_equal(som.prototypes_, SOM((4, 6)).fit(X).prototypes_)
    with pytest.raises(SOMError, match="grid shape"):
        SOM([0, 3]).fit(X)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), exponent=st.integers(0, 9), n_in=st.integers(1, 5))
def test_best_match_is_the_nearest_prototype_far_from_the_origin(seed, exponent, n_in):
    """|x|^2 - 2 x.w + |w|^2 about the origin picked the wrong node at an offset of 5e6."""
    rng = np.random.default_rng(seed)
    offset = rng.normal(size=n_in) * 10.0**exponent
    X = rng.uniform(0, 1, (200, n_in)) + offset
    W = rng.uniform(0, 1, (9, n_in)) + offset
    nearest = np.argmin(((X[:, None, :] - W[None, :, :]) ** 2).sum(-1), axis=1)
    assert np.array_equal(SOM._best_match(X, W), nearest)


@pytest.mark.parametrize("offset", [5e6, 1e8])
def test_fit_does_not_depend_on_the_origin(offset):
    X = np.random.default_rng(0).uniform(0, 1, (500, 2))
    ref = SOM((5, 5)).fit(X)
    far = SOM((5, 5)).fit(X + offset)
    assert np.allclose(far.prototypes_ - offset, ref.prototypes_, atol=1e-6)
    assert np.array_equal(far.predict(X + offset), ref.predict(X))


def test_random_state_matters_only_when_the_lattice_has_more_axes_than_the_data():
    """As documented: the PCA start is deterministic; a random start only for q > L."""
    X = np.random.default_rng(0).uniform(size=(60, 2))
    a, b = (SOM((3, 4), random_state=s).fit(X).prototypes_ for s in (0, 1))
    assert np.array_equal(a, b)
    a, b = (SOM((2, 2, 2), random_state=s).fit(X).prototypes_ for s in (0, 1))
    assert not np.allclose(a, b)


# ---------------------------------------------------------------- pinned by mutation testing
def test_a_single_node_map_is_the_data_mean():
    """One node (a (1, q) coordinate array): its neighbourhood is itself, so the batch update
    puts it on the mean of all the data."""
    X = np.random.default_rng(0).normal(size=(50, 3))
    for topology in (np.zeros((1, 2)), (1,)):
        som = SOM(topology).fit(X)
        np.testing.assert_allclose(som.prototypes_, X.mean(axis=0, keepdims=True), atol=1e-12)


def test_a_lattice_with_a_flat_axis_fits_like_the_chain():
    """near_square_shape gives (1, n) for a prime n (the LLM's default SOM placement): the
    flat lattice axis must neither divide by its zero span nor change the map."""
    rng = np.random.default_rng(1)
    t = rng.uniform(0, 1, 400)
    X = np.c_[t, 0.01 * rng.normal(size=400)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no 0/0 on the way (a NaN start once washed out)
        flat = SOM((1, 7)).fit(X)
    chain = SOM((7,)).fit(X)
    assert np.all(np.isfinite(flat.prototypes_))
    # the same chain, possibly run the other way round
    order = np.argsort(flat.prototypes_[:, 0]), np.argsort(chain.prototypes_[:, 0])
    np.testing.assert_allclose(flat.prototypes_[order[0]], chain.prototypes_[order[1]],
                               atol=1e-9)
    assert flat.quantization_error(X) == pytest.approx(chain.quantization_error(X), rel=1e-9)


def test_the_default_neighbourhood_starts_at_half_the_lattice_extent_but_at_least_one():
    rng = np.random.default_rng(2)
    X = rng.uniform(0, 1, (300, 2))
    for shape, sigma_start in (((10,), 4.5), ((3, 9), 4.0), ((2,), 1.0), ((2, 3), 1.0)):
        for n_epochs in (1, 30):  # one epoch: the map at sigma_start alone
            default = SOM(shape, SOMSchedule(n_epochs=n_epochs)).fit(X).prototypes_
            given = SOM(shape, SOMSchedule(n_epochs=n_epochs, sigma_start=sigma_start)).fit(X)
            np.testing.assert_array_equal(default, given.prototypes_)


@pytest.mark.parametrize("n_epochs", [1, 2])
def test_a_neighbourhood_wider_than_the_lattice_pulls_every_node_to_the_mean(n_epochs):
    """sigma decays geometrically from sigma_start to sigma_end; with both huge, every node's
    neighbourhood weighs all the data alike from the first epoch on."""
    X = np.random.default_rng(3).normal(size=(100, 2))
    sched = SOMSchedule(n_epochs=n_epochs, sigma_start=1e6, sigma_end=1e6)
    som = SOM((3, 4), sched).fit(X)
    np.testing.assert_allclose(som.prototypes_, np.tile(X.mean(axis=0), (12, 1)), atol=1e-6)


def test_the_start_spreads_the_lattice_over_one_std_of_the_principal_plane():
    """White-box: _pca_init centres the lattice on the data mean and maps each lattice axis's
    extent onto +-1 standard deviation along the matching principal axis."""
    from sensorimotor.som import _pca_init

    rng = np.random.default_rng(4)
    X = rng.normal(size=(500, 3)) * [3.0, 1.0, 0.1] + [5.0, -2.0, 1.0]
    lat = grid_lattice((4, 6))
    w = _pca_init(X, lat)
    np.testing.assert_allclose(w.mean(axis=0), X.mean(axis=0), atol=1e-12)
    _, s, vt = np.linalg.svd(X - X.mean(axis=0), full_matrices=False)
    std = s / np.sqrt(len(X) - 1)
    proj = (w - X.mean(axis=0)) @ vt[:2].T  # coordinates along the two principal axes
    np.testing.assert_allclose(np.abs(proj).max(axis=0), std[:2], rtol=1e-12)


def test_data_of_the_wrong_width_is_refused_with_the_expected_shape():
    som = SOM((2, 2)).fit(np.random.default_rng(5).normal(size=(20, 2)))
    with pytest.raises(SOMError, match=r"\(n, 2\)"):
        som.predict(np.zeros((3, 5)))
    with pytest.raises(SOMError, match=r"\(n, L\)"):
        SOM((2, 2)).fit(np.zeros(5))
