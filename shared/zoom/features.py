"""Windows and their Gabor-jet features, batched over many windows of one size.

A window of size ``s`` centred on the integer pixel ``c`` covers the pixels
``c - s // 2 .. c - s // 2 + s - 1`` per axis; pixels outside the image are 0 (the
background is black). The features of a window are the jets of a
:class:`~sensorimotor.vision.GaborBank` at a lattice of points around the window's
centre, computed on the window alone (pixels outside it are 0), with the wavelets scaled
to the window. :func:`window_features` gives the same numbers as calling
``GaborBank.jet(window, points, scale)`` for each window, but gathers the patches of all
windows in one step (``tests/shared/test_zoom.py`` checks the equality).
"""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

import numpy as np

from sensorimotor.checks import as_real_array, is_integer
from sensorimotor.vision import GaborBank, GaborBankConfig
from sensorimotor.zoom.config import FeatureConfig
from sensorimotor.zoom.errors import ImageBatchError, LandmarkShapeError, ZoomConfigError


def is_uint8(images) -> bool:
    """Whether ``images`` are uint8, which :func:`as_image_batch` scales by 1/255."""
    return np.asarray(images).dtype == np.uint8


def as_image_batch(images: np.ndarray) -> np.ndarray:
    """Check a grey batch (n, H, W) (or one image (H, W)) and return it as float32."""
    arr = np.asarray(images)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1] < 1 or arr.shape[2] < 1:
        raise ImageBatchError(f"images must be a grey batch (n, H, W), got shape {arr.shape}")
    if arr.dtype == np.uint8:
        return arr.astype(np.float32) / 255.0
    arr = as_real_array(arr, ImageBatchError, "images must hold real numbers", np.float32)
    if not np.all(np.isfinite(arr)):
        raise ImageBatchError("images must be finite")
    return arr


def crop_windows(images: np.ndarray, centres: np.ndarray, size: int) -> np.ndarray:
    """Windows of ``size`` px around integer ``centres``.

    Parameters
    ----------
    images : float array, shape (n, H, W).
    centres : int array, shape (n, 2), (x, y) window centres.
    size : window side.

    Returns
    -------
    windows : float32 array, shape (n, size, size), 0 outside the image.
    """
    images = np.asarray(images)
    centres = _pixel_centres(images, centres, size)
    n, h, w = images.shape
    padded = np.pad(images, ((0, 0), (size, size), (size, size)))
    top_left = centres - size // 2 + size  # in padded coordinates
    top_left = np.clip(top_left, 0, [w + size, h + size])
    offs = np.arange(size)
    rows = top_left[:, 1, None] + offs[None, :]
    cols = top_left[:, 0, None] + offs[None, :]
    return padded[np.arange(n)[:, None, None], rows[:, :, None], cols[:, None, :]]


def _pixel_centres(images: np.ndarray, centres, size: int) -> np.ndarray:
    """``centres`` (n, 2) rounded to pixels, after checking them against ``images``."""
    if np.ndim(images) != 3:
        raise ImageBatchError(f"images must be a batch (n, H, W), got shape {np.shape(images)}")
    if not is_integer(size) or size < 1:
        raise ZoomConfigError(f"window size must be an integer >= 1, got {size!r}")
    c = as_real_array(centres, LandmarkShapeError, "centres must be real pixel positions")
    if c.shape != (len(images), 2) or not np.all(np.isfinite(c)):
        raise LandmarkShapeError(f"centres must be finite, one (x, y) per image: "
                                 f"({len(images)}, 2), got shape {c.shape}")
    return np.rint(c).astype(int)


def lattice_offsets(config: FeatureConfig, size: int) -> np.ndarray:
    """Integer jet points of a window of ``size`` relative to its top-left pixel, (P, 2)."""
    spacing = config.lattice_fraction * size
    gy = (np.arange(config.lattice[0]) - (config.lattice[0] - 1) / 2) * spacing
    gx = (np.arange(config.lattice[1]) - (config.lattice[1] - 1) / 2) * spacing
    pts = np.stack(np.meshgrid(gx, gy, indexing="xy"), -1).reshape(-1, 2)
    return np.rint(pts).astype(int) + size // 2


@lru_cache(maxsize=32)
def _bank(config: FeatureConfig) -> GaborBank:
    return GaborBank(GaborBankConfig(wavelengths=(config.wavelength,),
                                     n_orientations=config.n_orientations,
                                     sigma_per_wavelength=config.sigma_per_wavelength,
                                     pyramid_wavelength=0.0))


def gabor_scale(config: FeatureConfig, size: int) -> float:
    """The bank's ``scale`` for a window of ``size``: wavelets shrink with the window."""
    return size / config.reference_size


@lru_cache(maxsize=32)
def _kernel_stack(config: FeatureConfig, size: int) -> tuple[int, np.ndarray]:
    """(half size, real kernel stack (2 F, K, K): even parts then odd parts)."""
    kernels = _bank(config).kernels(gabor_scale(config, size))
    stack = np.concatenate([np.real(kernels), np.imag(kernels)]).astype(np.float32)
    stack.setflags(write=False)
    return stack.shape[-1] // 2, stack


def window_features(images: np.ndarray, centres: np.ndarray, size: int,
                    config: FeatureConfig) -> np.ndarray:
    """Gabor-jet features of one window per image.

    Parameters
    ----------
    images : float array, shape (n, H, W) (see :func:`as_image_batch`).
    centres : array, shape (n, 2), window centres (x, y), rounded to pixels.
    size : window side (px).
    config : FeatureConfig.

    Returns
    -------
    features : array, shape (n, config.n_features), ordered point-major (point p, then
        wavelength, then orientation; for ``mode="real"`` even parts, then odd parts,
        per wavelength).
    """
    windows = crop_windows(images, centres, size)
    blocks = [_single_scale(windows, size, replace(config, wavelength=wl, extra_wavelengths=()))
              for wl in config.wavelengths]
    out = blocks[0] if len(blocks) == 1 else np.concatenate(blocks, axis=2)
    return out.reshape(len(windows), -1).astype(np.float64)


def _single_scale(windows: np.ndarray, size: int, config: FeatureConfig) -> np.ndarray:
    """Jets of one wavelength at the lattice points of every window, shape (n, P, F')."""
    half, stack = _kernel_stack(config, size)
    padded = np.pad(windows, ((0, 0), (half, half), (half, half)))
    pts = lattice_offsets(config, size) + half
    k = np.arange(-half, half + 1)
    rows = pts[:, 1, None] + k[None, :]  # (P, K)
    cols = pts[:, 0, None] + k[None, :]
    rows = np.clip(rows, 0, padded.shape[1] - 1)
    cols = np.clip(cols, 0, padded.shape[2] - 1)
    patches = padded[:, rows[:, :, None], cols[:, None, :]]  # (n, P, K, K)
    n, p = patches.shape[:2]
    resp = patches.reshape(n * p, -1) @ stack.reshape(stack.shape[0], -1).T  # (n P, 2 F)
    f = stack.shape[0] // 2
    even, odd = resp[:, :f], resp[:, f:]
    if config.mode == "magnitude":
        out = np.hypot(even, odd)
    else:
        out = np.concatenate([even, odd], axis=1)
    return out.reshape(n, p, -1)
