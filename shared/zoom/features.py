"""Windows and their features (Gabor jets, HOG), batched over many windows of one size.

A window of size ``s`` centred on the integer pixel ``c`` covers the pixels
``c - s // 2 .. c - s // 2 + s - 1`` per axis; pixels outside the image are 0 (the
background is black). The features of a window are the jets of a
:class:`~sensorimotor.vision.GaborBank` at a lattice of points around the window's
centre, computed on the window alone (pixels outside it are 0), with the wavelets scaled
to the window. :func:`window_features` gives the same numbers as calling
``GaborBank.jet(window, points, scale)`` for each window, but gathers the patches of all
windows in one step (``tests/shared/test_zoom.py`` checks the equality). A stage may also
read the histograms of oriented gradients of its windows, :func:`window_hog`
(:mod:`sensorimotor.zoom.hog`).
"""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from sensorimotor.checks import as_real_array, is_integer
from sensorimotor.vision import GaborBank, GaborBankConfig
from sensorimotor.zoom.config import FeatureConfig, HogConfig
from sensorimotor.zoom.errors import ImageBatchError, LandmarkShapeError, ZoomConfigError
from sensorimotor.zoom.hog import hog_features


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
    images : array, shape (n, H, W), any dtype (a nested list becomes a numpy array).
    centres : array, shape (n, 2), (x, y) window centres, rounded to pixels.
    size : window side.

    Returns
    -------
    windows : array of the images' dtype (not scaled: uint8 stays uint8, unlike
        :func:`as_image_batch`), shape (n, size, size), 0 outside the image.
    """
    images = np.asarray(images)
    centres = _pixel_centres(images, centres, size)
    return _crop(images, np.arange(len(images)), centres, size, 0)


def _crop(images: np.ndarray, index: np.ndarray, centres: np.ndarray, size: int,
          margin: int) -> np.ndarray:
    """Window ``i`` of ``size`` around ``centres[i]`` (n, 2) in image ``index[i]``, inside a
    zero border of ``margin`` px: shape (n, size + 2 margin, size + 2 margin).

    Each window copies only its overlap with its image (one slice per window): no padded
    copy of the images (np.pad) and no per-pixel fancy index.
    """
    n, (h, w) = len(centres), images.shape[1:]
    out = np.zeros((n, size + 2 * margin, size + 2 * margin), images.dtype)
    for i, (x0, y0) in enumerate((centres - size // 2).tolist()):
        sx0, sy0, sx1, sy1 = max(x0, 0), max(y0, 0), min(x0 + size, w), min(y0 + size, h)
        if sx1 > sx0 and sy1 > sy0:
            out[i, margin + sy0 - y0:margin + sy1 - y0, margin + sx0 - x0:margin + sx1 - x0] = \
                images[index[i], sy0:sy1, sx0:sx1]
    return out


def _pixel_centres(images: np.ndarray, centres, size: int, n: int | None = None) -> np.ndarray:
    """``centres`` (n, 2) rounded to pixels, after checking them against ``images``
    (``n``: how many centres, default one per image)."""
    if np.ndim(images) != 3:
        raise ImageBatchError(f"images must be a batch (n, H, W), got shape {np.shape(images)}")
    if not is_integer(size) or size < 1:
        raise ZoomConfigError(f"window size must be an integer >= 1, got {size!r}")
    n = len(images) if n is None else n
    c = as_real_array(centres, LandmarkShapeError, "centres must be real pixel positions")
    if c.shape != (n, 2) or not np.all(np.isfinite(c)):
        raise LandmarkShapeError(f"centres must be finite, one (x, y) per window: "
                                 f"({n}, 2), got shape {c.shape}")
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


@lru_cache(maxsize=32)
def _feature_plan(config: FeatureConfig, size: int):
    """What :func:`window_features` needs for windows of ``size``, built once (cached):
    the lattice points (P, 2), the zero margin around a window that holds every point's
    patch, and per wavelength (half size, kernel matrix (K K, 2 F)).

    Profiled (one 80 x 80 hand, 5 fingertips, 11 calls per predict): np.pad of images
    and windows, per-pixel fancy indices and rebuilding the lattice and per-wavelength
    configs on every call made the features ~3.5 ms of a 4.1 ms predict; with this plan,
    :func:`_crop` and the view of :func:`_single_scale` the same 11 calls take ~1.1 ms.
    """
    pts = lattice_offsets(config, size)
    scales = []
    for wl in config.wavelengths:
        half, stack = _kernel_stack(replace(config, wavelength=wl, extra_wavelengths=()), size)
        scales.append((half, stack.reshape(stack.shape[0], -1).T))
    # patches reaching beyond the window see 0 (the window is cut out of its image)
    margin = max(h for h, _ in scales) + max(0, -int(pts.min()), int(pts.max()) - size + 1)
    pts.setflags(write=False)
    return pts, margin, tuple(scales)


def window_features(images: np.ndarray, centres: np.ndarray, size: int,
                    config: FeatureConfig, index: np.ndarray | None = None) -> np.ndarray:
    """Gabor-jet features of one window per image (or per ``index`` entry).

    Parameters
    ----------
    images : float array, shape (n, H, W) (see :func:`as_image_batch`).
    centres : array, shape (n, 2), window centres (x, y), rounded to pixels; with
        ``index``, shape (m, 2).
    size : window side (px).
    config : FeatureConfig.
    index : optional int array, shape (m,): the image of each centre (several windows
        of one image, e.g. one per landmark, without copying the image).

    Returns
    -------
    features : array, shape (n, config.n_features) (or (m, ...)), ordered point-major
        (point p, then wavelength, then orientation; for ``mode="real"`` even parts, then
        odd parts, per wavelength).
    """
    images = np.asarray(images)
    index = _as_index(images, index)
    centres = _pixel_centres(images, centres, size, len(index))
    pts, margin, scales = _feature_plan(config, size)
    windows = _crop(images, index, centres, size, margin)
    blocks = [_single_scale(windows, pts + margin, half, kernels, config.mode)
              for half, kernels in scales]
    out = blocks[0] if len(blocks) == 1 else np.concatenate(blocks, axis=2)
    return out.reshape(len(windows), -1).astype(np.float64)


def window_hog(images: np.ndarray, centres: np.ndarray, size: int, config: HogConfig,
               index: np.ndarray | None = None) -> np.ndarray:
    """Histograms of oriented gradients of one window per image (or per ``index`` entry),
    pixels outside the image 0; arguments as for :func:`window_features`.

    Returns
    -------
    features : array, shape (n, config.n_features) (or (m, ...)), see
        :func:`sensorimotor.zoom.hog.hog_features`.
    """
    images = np.asarray(images)
    index = _as_index(images, index)
    centres = _pixel_centres(images, centres, size, len(index))
    config.validate(size)
    return hog_features(_crop(images, index, centres, size, 0), config)


def _as_index(images: np.ndarray, index: np.ndarray | None) -> np.ndarray:
    """The image of each window: ``index`` checked, or one window per image."""
    if index is None:
        return np.arange(len(images))
    index = np.asarray(index)
    if index.ndim != 1 or index.dtype.kind not in "iu" or (
            index.size and (index.min() < 0 or index.max() >= len(images))):
        raise LandmarkShapeError(f"index must be image numbers in 0..{len(images) - 1}, "
                                 f"one per centre")
    return index


def _single_scale(windows: np.ndarray, pts: np.ndarray, half: int, kernels: np.ndarray,
                  mode: str) -> np.ndarray:
    """Jets of one wavelength at the points ``pts`` (P, 2) of every window (in a zero
    margin of at least ``half``), shape (n, P, F').

    The (K, K) patches come from a sliding-window view indexed by the points: a block
    copy per patch instead of a fancy index per pixel (4-9x faster gathers, measured).
    """
    k = 2 * half + 1
    view = sliding_window_view(windows, (k, k), axis=(1, 2))
    patches = view[:, pts[:, 1] - half, pts[:, 0] - half]  # (n, P, K, K)
    n, p = patches.shape[:2]
    resp = patches.reshape(n * p, -1) @ kernels  # (n P, 2 F)
    f = kernels.shape[1] // 2
    even, odd = resp[:, :f], resp[:, f:]
    if mode == "magnitude":
        out = np.hypot(even, odd)
    else:
        out = np.concatenate([even, odd], axis=1)
    return out.reshape(n, p, -1)
