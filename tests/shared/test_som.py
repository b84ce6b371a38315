"""Tests of the Kohonen SOM (sensorimotor.som)."""

from __future__ import annotations

import numpy as np
import pytest

from sensorimotor.errors import InvalidInputError
from sensorimotor.som import SOM, SOMError, grid_lattice, near_square_shape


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
    with pytest.raises(SOMError):
        SOM((2,)).predict(np.zeros((1, 2)))
