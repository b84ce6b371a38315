"""Placement augmentation: shifted, scaled (and optionally rotated) copies of training images."""

from __future__ import annotations

import math

import cv2
import numpy as np

from sensorimotor.zoom.config import AugmentConfig


def copies_for(n: int, config: AugmentConfig | None) -> int:
    """Copies per image (original included) to reach about ``config.target_images``."""
    if config is None or n == 0 or config.target_images <= n:
        return 1
    return int(math.ceil(config.target_images / n))


def random_affines(count: int, shape: tuple[int, int], config: AugmentConfig,
                   rng: np.random.Generator) -> np.ndarray:
    """``count`` random similarity transforms about the image centre, shape (count, 2, 3)."""
    h, w = shape
    centre = ((w - 1) / 2.0, (h - 1) / 2.0)
    out = np.empty((count, 2, 3))
    for i in range(count):
        scale = math.exp(rng.uniform(-config.log_scale, config.log_scale))
        angle = rng.uniform(-config.rotation_deg, config.rotation_deg)
        m = cv2.getRotationMatrix2D(centre, angle, scale)
        m[:, 2] += rng.uniform(-config.shift, config.shift, 2)
        out[i] = m
    return out


def augment(images: np.ndarray, points: np.ndarray, config: AugmentConfig | None,
            rng: np.random.Generator, mask: np.ndarray | None = None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Augment a training set with random placements.

    Parameters
    ----------
    images : float array, shape (n, H, W).
    points : array, shape (n, K, 2), landmark pixels (x, y).
    config : AugmentConfig or None (no augmentation).
    rng : generator.
    mask : optional bool array (n, K), carried along.

    Returns
    -------
    images : shape (n * c, H, W), the originals first, then c - 1 copies of each.
    points : shape (n * c, K, 2), mapped with the same transforms.
    mask : shape (n * c, K) or None.
    """
    c = copies_for(len(images), config)
    if c == 1:
        return images, points, mask
    n, h, w = images.shape
    mats = random_affines(n * (c - 1), (h, w), config, rng)
    src = np.repeat(np.arange(n), c - 1)
    extra = np.empty((n * (c - 1), h, w), dtype=images.dtype)
    for j, (i, m) in enumerate(zip(src, mats, strict=True)):
        extra[j] = cv2.warpAffine(images[i], m, (w, h), flags=cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    moved = np.einsum("nij,nkj->nki", mats[:, :, :2], points[src]) + mats[:, None, :, 2]
    out_mask = None if mask is None else np.concatenate([mask, mask[src]])
    return np.concatenate([images, extra]), np.concatenate([points, moved]), out_mask
