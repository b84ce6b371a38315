"""Histograms of oriented gradients of windows (sensorimotor.zoom.hog) and their place in a
stage's features."""

from __future__ import annotations

from dataclasses import asdict, replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from threadpoolctl import threadpool_limits

from sensorimotor.zoom import (
    AugmentConfig,
    HogConfig,
    StageConfig,
    ZoomCascade,
    ZoomConfig,
    ZoomConfigError,
    crop_windows,
    hog_features,
    paper_config,
    window_features,
    window_hog,
)
from sensorimotor.zoom.hog import EPS


def reference_hog(window: np.ndarray, cells: int, bins: int) -> np.ndarray:
    """The descriptor pixel by pixel and block by block, as the module docstring says."""
    h, w = window.shape
    gy, gx = np.gradient(window.astype(np.float64))
    hist = np.zeros((cells, cells, bins))
    for y in range(h):
        for x in range(w):
            angle = np.arctan2(gy[y, x], gx[y, x]) % np.pi
            b = min(int(angle / np.pi * bins), bins - 1)
            cy, cx = min(y // (h // cells), cells - 1), min(x // (w // cells), cells - 1)
            hist[cy, cx, b] += np.hypot(gx[y, x], gy[y, x])
    out = []
    for i in range(cells - 1):
        for j in range(cells - 1):
            block = np.concatenate([hist[i, j], hist[i, j + 1], hist[i + 1, j],
                                    hist[i + 1, j + 1]])
            out.append(block / np.sqrt((block ** 2).sum() + EPS))
    return np.concatenate(out)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(2, 5), st.integers(1, 9), st.integers(5, 17))
def test_hog_features_equal_the_descriptor_computed_pixel_by_pixel(seed, cells, bins, size):
    rng = np.random.default_rng(seed)
    windows = rng.uniform(0, 1, (3, size, size)).astype(np.float32)
    windows[1] = 0.0  # an empty window: all zero, not NaN
    got = hog_features(windows, HogConfig(cells, bins))
    assert got.shape == (3, HogConfig(cells, bins).n_features)
    for window, row in zip(windows, got, strict=True):
        np.testing.assert_allclose(row, reference_hog(window, cells, bins), atol=1e-12)
    assert np.all(got[1] == 0.0)


def test_an_edge_votes_in_the_bin_of_its_gradient_and_blocks_have_unit_length():
    window = np.zeros((1, 20, 20))
    window[0, :, 10:] = 1.0  # a vertical edge: the gradient points along x, angle 0
    features = hog_features(window, HogConfig(cells=4, bins=6)).reshape(9, 4, 6)
    assert np.all(features[..., 1:] == 0.0) and features[..., 0].max() > 0.0
    touched = features[..., 0].sum(axis=1) > 0  # the blocks over the edge's column
    np.testing.assert_allclose(np.linalg.norm(features[touched], axis=(1, 2)), 1.0,
                               rtol=1e-6)
    turned = hog_features(window.transpose(0, 2, 1), HogConfig(cells=4, bins=6))
    assert np.all(turned.reshape(9, 4, 6)[..., [0, 1, 2, 4, 5]] == 0.0)  # 90 deg: bin 3 of 6


def test_hog_does_not_change_with_the_brightness_of_the_window():
    rng = np.random.default_rng(1)
    windows = rng.uniform(0, 1, (4, 40, 40))
    base = hog_features(windows, HogConfig())
    np.testing.assert_allclose(hog_features(3.0 * windows, HogConfig()), base, atol=1e-5)


def test_window_hog_is_the_hog_of_the_cropped_window_with_zeros_outside_the_image():
    rng = np.random.default_rng(2)
    images = rng.uniform(0, 1, (3, 30, 30)).astype(np.float32)
    centres = np.array([[15, 15], [2, 28], [40, -5]])  # inside, over a corner, outside
    got = window_hog(images, centres, 12, HogConfig(cells=3))
    np.testing.assert_allclose(got, hog_features(crop_windows(images, centres, 12),
                                                 HogConfig(cells=3)))
    assert np.all(got[2] == 0.0)
    by_index = window_hog(images, centres[[1, 1]], 12, HogConfig(cells=3),
                          index=np.array([1, 1]))
    np.testing.assert_allclose(by_index, np.stack([got[1], got[1]]))


@pytest.mark.parametrize("hog, size, match", [
    (HogConfig(cells=1), 40, "cells must be an integer >= 2"),
    (HogConfig(bins=0), 40, "bins one >= 1"),
    (HogConfig(cells=2.5), 40, "cells must be an integer"),
    (HogConfig(cells=6), 5, "6 cells do not fit a 5 px window"),
])
def test_bad_hog_configurations_say_what_is_wrong(hog, size, match):
    with pytest.raises(ZoomConfigError, match=match):
        replace(ZoomConfig(), stages=(StageConfig(80), StageConfig(size, hog=hog))).validate()
    with pytest.raises(ZoomConfigError, match=match):
        window_hog(np.zeros((1, 40, 40)), np.array([[20, 20]]), size, hog)


def test_a_stage_hog_must_be_a_hog_config():
    with pytest.raises(ZoomConfigError, match="stage 1: hog must be a HogConfig"):
        ZoomConfig(stages=(StageConfig(80), StageConfig(40, hog=5))).validate()


def test_the_default_40_px_stage_alone_has_hog_and_the_papers_none():
    default = ZoomConfig()
    assert [s.hog for s in default.stages] == [None, HogConfig(cells=5, bins=9), None]
    assert HogConfig().n_features == 576  # 4 x 4 blocks of 2 x 2 cells of 9 bins
    assert all(s.hog is None for s in paper_config().stages)


def test_a_stage_hog_survives_a_dict_round_trip():
    stage = StageConfig(40, hog=HogConfig(cells=4, bins=6))
    assert StageConfig(**asdict(stage)) == stage
    assert ZoomConfig(**asdict(ZoomConfig())) == ZoomConfig()


def test_a_stage_with_hog_learns_from_its_jets_and_its_hog():
    rng = np.random.default_rng(3)
    yy, xx = np.mgrid[:40, :40]
    pts = rng.uniform(10, 30, (30, 2))
    images = np.exp(-((xx - pts[:, 0, None, None]) ** 2 + (yy - pts[:, 1, None, None]) ** 2)
                    / 18.0).astype(np.float32)
    hog = HogConfig(cells=4, bins=6)
    config = ZoomConfig(stages=(StageConfig(40, n_nodes=4, jitter=0.0),
                                StageConfig(20, n_nodes=4, hog=hog)),
                        augment=AugmentConfig(target_images=0))
    with threadpool_limits(limits=1):
        cascade = ZoomCascade(config, random_state=0).fit(images, pts)
    jets = config.features.n_features
    assert cascade.regressors_[0][0].w_in_.shape[1] == jets
    assert cascade.regressors_[1][0].w_in_.shape[1] == jets + hog.n_features
    centres = np.rint(pts[:5])
    expected = np.hstack([window_features(images[:5], centres, 20, config.features),
                          window_hog(images[:5], centres, 20, hog)])
    np.testing.assert_allclose(cascade._features(1, images[:5], centres), expected)
