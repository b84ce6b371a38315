"""Feature vectors of blobs: Gabor jets at the fixation point (plus optional colour).

Each blob is isolated before filtering (pixels of other blobs set to 0), so a neighbour
inside the support of the coarse wavelets does not leak into the jet.  The jet is taken
at the fixation point, optionally also on a small lattice around it, and may be made
invariant to in-plane rotation (:func:`~sensorimotor.vision.gabor.orientation_invariant`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from sensorimotor.vision.gabor import (
    GaborBank,
    GaborBankConfig,
    _kernel_groups,
    lattice_points,
    orientation_invariant,
    ring_invariant,
    ring_points,
)
from sensorimotor.vision.segmentation import Blob


@dataclass(frozen=True)
class JetFeatureConfig:
    """How a blob becomes a feature vector.

    bank : the Gabor bank.
    lattice : (rows, cols) of jet points around the fixation, (1, 1) for the fixation only.
    spacing : lattice spacing (pixels).
    rotation_invariant : replace each scale's orientation profile by its DFT modulus.
    normalize : divide the jet by its L2 norm and append the log norm (contrast invariance).
    rings : radii (pixels, at scale 1) of rings of jets around the fixation, each reduced
        to a rotation-invariant descriptor (:func:`~sensorimotor.vision.gabor.ring_invariant`).
    ring_size : points per ring (2 * n_orientations must be a multiple of it).
    colour : append the blob's mean chromaticity (r, g, b over their sum) for RGB input.
    isolate : zero the pixels of other blobs before filtering.
    """

    bank: GaborBankConfig = field(default_factory=lambda: GaborBankConfig(
        wavelengths=(4.0, 8.0, 16.0, 24.0), n_orientations=8))
    lattice: tuple[int, int] = (1, 1)
    spacing: float = 6.0
    rotation_invariant: bool = True
    rings: tuple[float, ...] = ()
    ring_size: int = 16
    normalize: bool = True
    colour: bool = False
    isolate: bool = True


@lru_cache(maxsize=32)
def _point_offsets(config: JetFeatureConfig, scale: float) -> np.ndarray:
    """Jet points relative to the fixation: the lattice, then each ring; shape (Q, 2)."""
    pts = [lattice_points(np.zeros(2), config.lattice, config.spacing * scale)]
    pts += [ring_points(np.zeros(2), r * scale, config.ring_size) for r in config.rings]
    out = np.vstack(pts)
    out.setflags(write=False)
    return out


def _mosaic(grey: np.ndarray, blobs: list[Blob], reach: int, isolate: bool):
    """Stack one window per blob (side 2 reach + 2, even for the pyramid) into one image.

    Returns the mosaic (len(blobs) * S, S) and each blob's fixation in mosaic pixels.
    """
    h, w = grey.shape
    size = 2 * reach + 2
    mosaic = np.zeros((len(blobs) * size, size), np.float32)
    centres = np.empty((len(blobs), 2))
    for i, blob in enumerate(blobs):
        cx, cy = int(round(blob.fixation[0])), int(round(blob.fixation[1]))
        x0, y0 = cx - reach, cy - reach
        sx0, sy0 = max(x0, 0), max(y0, 0)
        sx1, sy1 = min(x0 + size, w), min(y0 + size, h)
        if sx1 > sx0 and sy1 > sy0:
            win = grey[sy0:sy1, sx0:sx1]
            if isolate:
                win = win * blob.mask[sy0:sy1, sx0:sx1]
            mosaic[i * size + sy0 - y0: i * size + sy1 - y0, sx0 - x0:sx1 - x0] = win
        centres[i] = (reach + blob.fixation[0] - cx, i * size + reach + blob.fixation[1] - cy)
    return mosaic, centres


def blob_features(grey: np.ndarray, blobs: list[Blob], config: JetFeatureConfig,
                  bank: GaborBank | None = None, rgb: np.ndarray | None = None,
                  scale: float = 1.0) -> np.ndarray:
    """Feature vectors of ``blobs`` in the grey image ``grey`` (H, W), on the 0..255 scale
    the classifiers are trained on (the appended log norm depends on it).

    All blobs' windows go into one mosaic image, so the whole frame costs one jet call.

    Returns
    -------
    shape (len(blobs), D) float64; D from :func:`feature_length`.
    """
    colour = bool(config.colour and rgb is not None)
    if not blobs:
        return np.zeros((0, feature_length(config, colour=colour)))
    bank = bank or GaborBank(config.bank)
    n_or = config.bank.n_orientations
    scale = round(float(scale), 6)
    groups = _kernel_groups(config.bank, scale)
    offsets = _point_offsets(config, scale)
    reach = int(np.ceil(max(h * 2**lv for lv, h, _ in groups) + np.abs(offsets).max())) + 2
    reach += reach % 2  # even, so every window starts on a pyramid pixel
    mosaic, centres = _mosaic(np.asarray(grey, np.float32), blobs, reach, config.isolate)
    nb, q = len(blobs), len(offsets)
    pts = (centres[:, None, :] + offsets[None, :, :]).reshape(-1, 2)
    jets = bank.jet(mosaic, pts, scale=scale).reshape(nb, q, -1)
    n_lat = config.lattice[0] * config.lattice[1]
    centre = jets[:, :n_lat].reshape(nb * n_lat, -1)
    if config.rotation_invariant:
        centre = orientation_invariant(centre, n_or)
    parts = [centre.reshape(nb, -1)]
    for i in range(len(config.rings)):
        a = n_lat + i * config.ring_size
        parts.append(ring_invariant(jets[:, a:a + config.ring_size], n_or))
    vec = np.concatenate(parts, axis=1)
    if config.normalize:
        norm = np.linalg.norm(vec, axis=1, keepdims=True)
        vec = np.hstack([vec / np.where(norm > 0, norm, 1.0), np.log1p(norm)])
    if colour:
        means = np.array([_mean_colour(rgb, b) for b in blobs])
        vec = np.hstack([vec, means / np.maximum(means.sum(axis=1, keepdims=True), 1e-9)])
    return vec


def _mean_colour(rgb: np.ndarray, blob: Blob) -> np.ndarray:
    x0, y0, x1, y1 = blob.bbox
    pix = rgb[y0:y1 + 1, x0:x1 + 1][blob.mask[y0:y1 + 1, x0:x1 + 1]]
    return pix.astype(np.float64).mean(axis=0) if len(pix) else np.zeros(3)


def feature_length(config: JetFeatureConfig, colour: bool) -> int:
    """Length D of a feature vector under ``config``."""
    n_sc = len(config.bank.wavelengths)
    n_or = config.bank.n_orientations
    per_point = n_sc * (n_or // 2 + 1) if config.rotation_invariant else n_sc * n_or
    d = per_point * config.lattice[0] * config.lattice[1] + (1 if config.normalize else 0)
    d += len(config.rings) * (config.ring_size // 2 + 1) * n_sc * n_or
    return d + (3 if config.colour and colour else 0)
