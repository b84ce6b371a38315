"""Histograms of oriented gradients (HOG) of windows, appended to a stage's Gabor jets.

Dalal and Triggs' descriptor in its plain form: each pixel's gradient (central differences,
``np.gradient``) votes its magnitude into one of ``bins`` unsigned orientation bins (0-180
deg) of its cell, the window being cut into ``cells x cells`` cells (the last row and column
of cells take the remainder when the size does not divide); each block of 2 x 2 cells, one
cell apart, is scaled to unit length. Pixels outside the image are 0, as for the jets.

Written here rather than taken from OpenCV because opencv-python-headless 5 no longer has
``cv2.HOGDescriptor``, and to work on a whole batch of windows at once (one ``bincount``
for every window's histograms). Why a stage has it: ``docs/zoom-validation.md``.
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from sensorimotor.zoom.config import HogConfig

EPS = 1e-6
"""Added to a block's squared length before the square root: an empty block (black
background) stays 0 instead of dividing by 0."""


def hog_features(windows: np.ndarray, config: HogConfig) -> np.ndarray:
    """HOG of every window.

    Parameters
    ----------
    windows : float array, shape (n, s, s), ``s >= config.cells``.
    config : HogConfig.

    Returns
    -------
    features : array, shape (n, config.n_features), block-major (block row, block column,
        then the block's 2 x 2 cells' bins).
    """
    n, h, w = windows.shape
    c, bins = config.cells, config.bins
    gy, gx = np.gradient(windows.astype(np.float64), axis=(1, 2))
    # Profiled (500 windows of 40 x 40, one thread): np.hypot took 14-20 us a window, the
    # plain root 4; arctan2 (about 20 us) is the largest part left, and float32 would not
    # make it cheaper (19 us).
    magnitude = np.sqrt(gx * gx + gy * gy)
    angle = np.mod(np.arctan2(gy, gx), np.pi)
    bin_of = np.minimum((angle * (bins / np.pi)).astype(np.intp), bins - 1)
    cell_y = np.minimum(np.arange(h) // (h // c), c - 1)
    cell_x = np.minimum(np.arange(w) // (w // c), c - 1)
    cell_of = cell_y[:, None] * c + cell_x[None, :]  # (h, w)
    slot = (np.arange(n)[:, None, None] * (c * c) + cell_of) * bins + bin_of
    hist = np.bincount(slot.ravel(), weights=magnitude.ravel(), minlength=n * c * c * bins)
    hist = hist.reshape(n, c, c, bins)
    blocks = sliding_window_view(hist, (2, 2), axis=(1, 2))  # (n, c-1, c-1, bins, 2, 2)
    blocks = blocks.transpose(0, 1, 2, 4, 5, 3).reshape(n, (c - 1) ** 2, 4 * bins)
    blocks = blocks / np.sqrt((blocks ** 2).sum(axis=2, keepdims=True) + EPS)
    return blocks.reshape(n, -1)
