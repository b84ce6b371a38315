"""Figure-ground segmentation into blobs, one region of interest and fixation point per blob.

Paper section 3: a colour- or intensity-based figure-ground split; for non-overlapping
objects the connected components ("blobs") become the regions of interest; the
fixation point of a blob is the centroid of its intensity.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sensorimotor.vision.errors import ImageFormatError
from sensorimotor.vision.preprocess import check_255_scale, to_grey

SEGMENTATION_METHODS = ("intensity", "colour", "otsu")


@dataclass(frozen=True)
class SegmentationConfig:
    """How to split figure from a dark ground.

    method : ``"intensity"`` (grey > threshold), ``"colour"`` (chroma max-min of RGB
        > threshold, or grey > 2 threshold: coloured or bright pixels) or ``"otsu"``
        (grey threshold chosen per image by Otsu's method, on the image's own values:
        any intensity scale works).
    threshold : grey levels of a frame on the 0..255 scale (``"intensity"``,
        ``"colour"``; unused by ``"otsu"``).
    min_area : smallest blob kept (pixels).
    open_px : radius of a morphological opening that removes speckle (0: none).
    roi_margin : pixels added around a blob's bounding box for its ROI.
    """

    method: str = "intensity"
    threshold: float = 30.0
    min_area: int = 25
    open_px: int = 1
    roi_margin: int = 4

    def validate(self) -> None:
        if self.method not in SEGMENTATION_METHODS:
            raise ImageFormatError(f"method must be one of {SEGMENTATION_METHODS}")


@dataclass
class Blob:
    """One connected foreground component.

    mask : shape (H, W) bool; bbox, roi : (x0, y0, x1, y1) inclusive, roi padded and
    clipped to the image; centroid : shape (2,) (x, y) of the mask; fixation : shape (2,)
    intensity-weighted centroid.
    """

    mask: np.ndarray
    area: int
    bbox: tuple[int, int, int, int]
    roi: tuple[int, int, int, int]
    centroid: np.ndarray
    fixation: np.ndarray


def foreground_mask(image, config: SegmentationConfig | None = None) -> np.ndarray:
    """Boolean figure mask.

    Parameters
    ----------
    image : shape (H, W) grey or (H, W, 3) RGB (``"colour"`` needs RGB), any numeric
        dtype, on the 0..255 scale of 8-bit frames for the fixed thresholds of
        ``"intensity"`` and ``"colour"``: there a float frame that looks like a 0..1
        image is refused (:class:`~sensorimotor.vision.errors.ImageScaleError`, see
        :func:`~sensorimotor.vision.preprocess.check_255_scale`). ``"otsu"`` takes any
        scale.
    config : :class:`SegmentationConfig` (default: its defaults).

    Returns
    -------
    shape (H, W) bool.
    """
    cfg = config or SegmentationConfig()
    cfg.validate()
    img = np.asarray(image)
    grey = to_grey(img)
    if cfg.method == "otsu":
        mask = _otsu_mask(grey)
    else:
        check_255_scale(img)
        mask = _threshold_mask(img, grey, cfg)
    if cfg.open_px > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * cfg.open_px + 1,) * 2)
        mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, k).astype(bool)
    return mask


def _threshold_mask(img: np.ndarray, grey: np.ndarray, cfg: SegmentationConfig) -> np.ndarray:
    """The fixed-threshold mask of ``"intensity"`` or ``"colour"``, shape (H, W) bool."""
    if cfg.method != "colour":
        return grey > cfg.threshold
    if img.ndim != 3:
        raise ImageFormatError("colour segmentation needs an (H, W, 3) RGB image")
    rgb = img[..., :3].astype(np.int16)
    chroma = rgb.max(axis=2) - rgb.min(axis=2)
    return (chroma > cfg.threshold) | (grey > 2 * cfg.threshold)


def _otsu_mask(grey: np.ndarray) -> np.ndarray:
    """Otsu's split of ``grey`` (H, W) float32 on a 256-level histogram, shape (H, W) bool.

    Grey values that are already 8-bit levels (whole numbers in 0..255: every uint8
    frame) are thresholded as they are, as before. Any other image is first mapped
    linearly from its own [min, max] onto 0..255, so Otsu's threshold does not depend
    on the intensity scale (a 0..1 frame works) and values beyond 255 no longer clip.
    A flat image of that kind has no contrast to split and gives no figure.
    """
    g8 = np.clip(grey, 0, 255).astype(np.uint8)
    if not np.array_equal(g8, grey):
        lo, hi = float(grey.min()), float(grey.max())
        if hi <= lo:
            return np.zeros(grey.shape, bool)
        levels = (grey.astype(np.float64) - lo) * (255.0 / (hi - lo))
        g8 = np.clip(np.rint(levels), 0, 255).astype(np.uint8)
    _, m = cv2.threshold(g8, 0, 1, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return m.astype(bool)


def find_blobs(image, config: SegmentationConfig | None = None, mask=None,
               grey=None) -> list[Blob]:
    """Blobs of the figure mask (computed from ``image`` unless given), largest first.

    Parameters
    ----------
    image : shape (H, W) grey or (H, W, 3) RGB, on the 0..255 scale of 8-bit frames
        unless the method is ``"otsu"`` (see :func:`foreground_mask`).
    config : :class:`SegmentationConfig` (default: its defaults).
    mask : shape (H, W) bool, the figure mask if already known.
    grey : shape (H, W), the intensity used for the fixation points (default the
        luminance of ``image``).

    Returns
    -------
    list of :class:`Blob`, largest area first.
    """
    cfg = config or SegmentationConfig()
    grey = to_grey(image) if grey is None else grey
    if mask is None:
        mask = foreground_mask(image, cfg)
    n, labels, stats, cents = cv2.connectedComponentsWithStats(mask.astype(np.uint8), 8)
    h, w = mask.shape
    blobs = []
    for k in range(1, n):
        area = int(stats[k, cv2.CC_STAT_AREA])
        if area < cfg.min_area:
            continue
        x0, y0 = int(stats[k, cv2.CC_STAT_LEFT]), int(stats[k, cv2.CC_STAT_TOP])
        x1 = x0 + int(stats[k, cv2.CC_STAT_WIDTH]) - 1
        y1 = y0 + int(stats[k, cv2.CC_STAT_HEIGHT]) - 1
        m = cfg.roi_margin
        roi = (max(x0 - m, 0), max(y0 - m, 0), min(x1 + m, w - 1), min(y1 + m, h - 1))
        sub = labels[y0:y1 + 1, x0:x1 + 1] == k
        wts = grey[y0:y1 + 1, x0:x1 + 1] * sub
        # broadcast coordinates, not np.mgrid: the same products without two ROI-sized
        # arrays (profiled: find_blobs 0.36 -> 0.28 ms per table frame of 5 blobs)
        ys, xs = np.arange(y0, y1 + 1)[:, None], np.arange(x0, x1 + 1)[None, :]
        tot = float(wts.sum())
        fix = (np.array([(wts * xs).sum() / tot, (wts * ys).sum() / tot]) if tot > 0
               else cents[k].copy())
        blob_mask = np.zeros((h, w), bool)
        blob_mask[y0:y1 + 1, x0:x1 + 1] = sub
        blobs.append(Blob(blob_mask, area, (x0, y0, x1, y1), roi, cents[k].copy(), fix))
    blobs.sort(key=lambda b: -b.area)
    return blobs
