"""Feature vectors of blobs: Gabor jets at the fixation point (plus optional colour).

Each blob is isolated before filtering (pixels of other blobs set to 0), so a neighbour
inside the support of the coarse wavelets does not leak into the jet.  The jet is taken
at the fixation point, optionally also on a small lattice around it, and may be made
invariant to in-plane rotation (:func:`~sensorimotor.vision.gabor.orientation_invariant`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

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


def _isolated_patch(grey: np.ndarray, blob: Blob, centre: np.ndarray, half: int):
    """Window of ``grey`` (2 half + 1 square) around ``centre`` holding only ``blob``."""
    h, w = grey.shape
    cx, cy = int(round(centre[0])), int(round(centre[1]))
    x0, y0 = cx - half, cy - half
    out = np.zeros((2 * half + 1, 2 * half + 1), np.float32)
    sx0, sy0 = max(x0, 0), max(y0, 0)
    sx1, sy1 = min(x0 + 2 * half + 1, w), min(y0 + 2 * half + 1, h)
    if sx1 > sx0 and sy1 > sy0:
        win = grey[sy0:sy1, sx0:sx1] * blob.mask[sy0:sy1, sx0:sx1]
        out[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0] = win
    return out, np.array([x0, y0], float)


def blob_features(grey: np.ndarray, blobs: list[Blob], config: JetFeatureConfig,
                  bank: GaborBank | None = None, rgb: np.ndarray | None = None,
                  scale: float = 1.0) -> np.ndarray:
    """Feature vectors of ``blobs`` in the grey image ``grey`` (H, W).

    Returns
    -------
    shape (len(blobs), D) float64; D from :func:`feature_length`.
    """
    bank = bank or GaborBank(config.bank)
    n_or = config.bank.n_orientations
    groups = _kernel_groups(config.bank, round(float(scale), 6))
    extent = max([config.spacing * max(config.lattice), *config.rings]) * scale
    reach = max(h * 2**lv for lv, h, _ in groups) + int(np.ceil(extent)) + 2
    rows = []
    for blob in blobs:
        n_lat = config.lattice[0] * config.lattice[1]
        pts = [lattice_points(blob.fixation, config.lattice, config.spacing * scale)]
        pts += [ring_points(blob.fixation, r * scale, config.ring_size) for r in config.rings]
        pts = np.vstack(pts)
        if config.isolate:
            patch, origin = _isolated_patch(grey, blob, blob.fixation, reach)
            jets = bank.jet(patch, pts - origin, scale=scale)
        else:
            jets = bank.jet(grey, pts, scale=scale)
        centre = jets[:n_lat]
        if config.rotation_invariant:
            centre = orientation_invariant(centre, n_or)
        parts = [centre.ravel()]
        for i in range(len(config.rings)):
            ring = jets[n_lat + i * config.ring_size: n_lat + (i + 1) * config.ring_size]
            parts.append(ring_invariant(ring, n_or))
        vec = np.concatenate(parts)
        if config.normalize:
            norm = float(np.linalg.norm(vec))
            vec = np.r_[vec / norm if norm > 0 else vec, np.log1p(norm)]
        if config.colour and rgb is not None:
            pix = rgb[blob.mask].astype(np.float64)
            mean = pix.mean(axis=0) if len(pix) else np.zeros(3)
            vec = np.r_[vec, mean / max(mean.sum(), 1e-9)]
        rows.append(vec)
    if not rows:
        return np.zeros((0, feature_length(config, colour=rgb is not None)))
    return np.asarray(rows)


def feature_length(config: JetFeatureConfig, colour: bool) -> int:
    """Length D of a feature vector under ``config``."""
    n_sc = len(config.bank.wavelengths)
    n_or = config.bank.n_orientations
    per_point = n_sc * (n_or // 2 + 1) if config.rotation_invariant else n_sc * n_or
    d = per_point * config.lattice[0] * config.lattice[1] + (1 if config.normalize else 0)
    d += len(config.rings) * (config.ring_size // 2 + 1) * n_sc * n_or
    return d + (3 if config.colour and colour else 0)
