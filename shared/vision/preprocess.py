"""Optional intensity preprocessing of paper section 3: log transform and Laplacian."""

from __future__ import annotations

import cv2
import numpy as np

from sensorimotor.vision.errors import ImageFormatError, ImageScaleError


def to_grey(image) -> np.ndarray:
    """Luminance of an (H, W, 3) RGB image, or a 2-D image unchanged; float32 (H, W)."""
    img = np.asarray(image)
    if img.dtype.kind not in "biuf":
        raise ImageFormatError(f"image must hold numbers, got dtype {img.dtype}")
    if img.ndim == 3 and img.shape[2] in (3, 4):
        rgb = img[..., :3]
        if rgb.dtype not in (np.uint8, np.uint16, np.float32):  # what cvtColor takes
            rgb = rgb.astype(np.float32)
        img = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
    if img.ndim != 2 or img.size == 0:
        raise ImageFormatError(f"image must be (H, W) or (H, W, 3), got shape {img.shape}")
    with np.errstate(over="ignore"):  # beyond float32's range: inf, refused below
        grey = img.astype(np.float32, copy=False)
    if img.dtype.kind == "f" and not np.isfinite(grey).all():
        raise ImageFormatError("image values must be finite (and within float32's range)")
    return grey


def check_255_scale(image) -> None:
    """Refuse an image that looks like a 0..1 image where frames are on the 0..255 scale.

    Parameters
    ----------
    image : array, shape (H, W) or (H, W, 3), any numeric dtype.

    Raises
    ------
    ImageScaleError
        when every value is <= 1 and some lie strictly between 0 and 1.

    Refusing beats guessing: a 0..1 image (skimage's and matplotlib's convention) falls
    below every fixed 0..255 threshold silently (no blobs), and multiplying a frame by 255 on
    a guess would turn a dark 0..255 frame's noise into blobs. The rule cannot fire on
    8-bit data, whole numbers, a black frame or any frame brighter than 1 grey level;
    the only 0..255 frames it refuses are darker than one grey level everywhere, where
    a threshold of a grey level or more (the default is 30) finds nothing anyway.
    """
    img = np.asarray(image)
    if img.dtype.kind != "f" or img.size == 0:
        return
    hi = float(img.max())
    if hi <= 1.0 and np.any((img > 0) & (img < 1)):
        raise ImageScaleError(f"the frame's values all lie in [0, 1] (max {hi:.3g}): frames "
                              "are on the 0..255 scale of 8-bit images; multiply a 0..1 "
                              "image by 255")


def log_intensity(grey: np.ndarray, max_value: float = 255.0) -> np.ndarray:
    """Logarithmic intensity transform onto [0, max_value]: log(1 + I) / log(1 + max) * max.

    Compresses bright regions and stretches dark ones, roughly equalising the histogram
    of a scene on a dark background.
    """
    g = np.asarray(grey, dtype=np.float32)
    return np.log1p(np.maximum(g, 0.0)) * (max_value / np.log1p(max_value))


def laplacian(grey: np.ndarray, ksize: int = 3) -> np.ndarray:
    """Laplacian of the image (suppresses its DC component); float32 (H, W)."""
    return cv2.Laplacian(np.asarray(grey, dtype=np.float32), cv2.CV_32F, ksize=ksize)


def preprocess(image, log: bool = False, use_laplacian: bool = False) -> np.ndarray:
    """Grey image, then optionally the log transform, then optionally the Laplacian.

    ``image`` is (H, W) or (H, W, 3) on the 0..255 scale (the log transform maps
    0..255 onto 0..255); returns float32 (H, W).
    """
    g = to_grey(image)
    if log:
        g = log_intensity(g)
    if use_laplacian:
        g = laplacian(g)
    return g
