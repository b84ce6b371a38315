"""Banks of Gabor wavelets (OpenCV kernels) and jets evaluated at arbitrary image points.

A *jet* is the vector of responses of every wavelet in the bank, centred on one image
point.  The bank has ``len(wavelengths) * n_orientations`` complex wavelets; each is an
even (cosine, psi = 0) and an odd (sine, psi = pi/2) kernel from ``cv2.getGaborKernel``,
the even one made zero-mean so that flat image regions answer 0 (DC suppression), both
normalised to unit L2 norm so that responses are comparable across scales.

The jet is evaluated only where it is needed: image patches around the P points are
gathered with one fancy-indexing step and contracted with the kernel stack of each
wavelength, so the cost is O(P F K^2) instead of a full-image convolution.  The per-call
``scale`` multiplies every wavelength, sigma and kernel size, so a zoom cascade can shrink
the wavelets with its window; kernels are cached per scale.  Coarse wavelets are
evaluated on a reduced image (``pyramid_wavelength``) to keep their kernels small, which
approximates full-resolution filtering (a few per cent low, on a coarser grid of points).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from sensorimotor.checks import as_real_array, is_integer, is_real
from sensorimotor.vision.errors import GaborConfigError, PointsShapeError
from sensorimotor.vision.preprocess import to_grey

JET_MODES = ("magnitude", "complex", "real")
BORDERS = {"constant": cv2.BORDER_CONSTANT, "reflect": cv2.BORDER_REFLECT_101}
"""Outside pixels count as 0 or as the mirrored image."""


@dataclass(frozen=True)
class GaborBankConfig:
    """Parameters of a Gabor bank, all lengths in pixels at ``scale = 1``.

    wavelengths : the wavelengths lambda of the scales.
    n_orientations : orientations theta = k pi / n_orientations, k = 0..n-1.
    sigma_per_wavelength : envelope sigma / lambda (0.56 gives about one octave bandwidth).
    gamma : spatial aspect ratio of the envelope.
    support : kernel half-size in units of sigma.
    pyramid_wavelength : evaluate a wavelet on the image halved L times (cv2.pyrDown),
        the largest L that keeps its wavelength there >= this value (0 disables).  A
        coarse wavelet then costs a quarter per octave.  Its responses are multiplied by
        2^L (the kernels' unit L2 norm on a grid of 4^L times fewer pixels), which only
        approximates full-resolution filtering: pyrDown's blur makes them lower (on a
        grating of the wavelet's own wavelength, measured with the default 8: 0.92 to
        0.98 of the full-resolution magnitude, lowest when the reduced wavelength equals
        this value, e.g. 0.935 for 16 px and 0.923 for 32 px), and a point is rounded to
        the level-L grid, so its coarse responses are those at the nearest multiple of
        2^L px (points 1 px apart can share them, phase included).
    """

    wavelengths: tuple[float, ...] = (4.0, 8.0, 16.0)
    n_orientations: int = 4
    sigma_per_wavelength: float = 0.56
    gamma: float = 1.0
    support: float = 2.5
    pyramid_wavelength: float = 8.0

    def __post_init__(self) -> None:
        # a list (e.g. from JSON) becomes a tuple: the kernel cache needs a hashable config
        if not isinstance(self.wavelengths, tuple | list):
            raise GaborConfigError(f"wavelengths must be a list of numbers, got "
                                   f"{self.wavelengths!r}")
        object.__setattr__(self, "wavelengths", tuple(self.wavelengths))

    def validate(self) -> None:
        if len(self.wavelengths) == 0 or not all(_finite_above(w, 0) for w in self.wavelengths):
            raise GaborConfigError(f"wavelengths must be finite and positive, got "
                                   f"{self.wavelengths}")
        n = self.n_orientations
        if not is_integer(n) or n < 1:
            raise GaborConfigError(f"n_orientations must be an integer >= 1, got {n!r}")
        if not all(_finite_above(v, 0) for v in (self.sigma_per_wavelength, self.gamma,
                                                   self.support)):
            raise GaborConfigError("sigma_per_wavelength, gamma and support must be finite "
                                   "and > 0")
        if not _finite_above(self.pyramid_wavelength, 0, inclusive=True):
            raise GaborConfigError(f"pyramid_wavelength must be finite and >= 0, got "
                                   f"{self.pyramid_wavelength!r}")

    @property
    def n_filters(self) -> int:
        """Number of complex wavelets F."""
        return len(self.wavelengths) * self.n_orientations


def _finite_above(value, low: float, inclusive: bool = False) -> bool:
    if not is_real(value):
        return False
    return math.isfinite(value) and (value >= low if inclusive else value > low)


MAX_KERNEL_HALF = 256
"""Largest kernel half size (px): a 513 x 513 kernel per wavelet and point already costs
~1 MB; larger ones come from a huge scale without the pyramid (pyramid_wavelength)."""


def gabor_pair(wavelength: float, theta: float, sigma: float, gamma: float, half: int):
    """Even and odd kernels of one wavelet, shape (2 half + 1, 2 half + 1) each."""
    size = (2 * half + 1, 2 * half + 1)
    even = cv2.getGaborKernel(size, sigma, theta, wavelength, gamma, 0.0, ktype=cv2.CV_64F)
    odd = cv2.getGaborKernel(size, sigma, theta, wavelength, gamma, math.pi / 2, ktype=cv2.CV_64F)
    env = cv2.getGaborKernel(size, sigma, theta, 1e9, gamma, 0.0, ktype=cv2.CV_64F)
    even = even - env * (even.sum() / env.sum())  # zero DC, keeping the envelope's shape
    norms = np.linalg.norm(even), np.linalg.norm(odd)
    if not all(math.isfinite(v) and v > 0 for v in norms):
        raise GaborConfigError(f"a wavelength of {wavelength:.3g} px gives no usable wavelet "
                               "(below the 2 px a pixel grid can carry): use longer wavelengths "
                               "or a larger scale")
    return even / norms[0], odd / norms[1]


def pyramid_level(wavelength: float, min_wavelength: float) -> int:
    """Octave L at which ``wavelength`` / 2^L stays >= ``min_wavelength`` (0 if disabled)."""
    if min_wavelength <= 0 or wavelength < 2 * min_wavelength:
        return 0
    return int(math.floor(math.log2(wavelength / min_wavelength)))


@lru_cache(maxsize=64)
def _kernel_groups(config: GaborBankConfig, scale: float):
    """Per wavelength: (level, half size, float32 stack (2 n_or, K, K)) at ``scale``; cached.

    The stack holds the even and odd kernels interleaved, built for the image reduced
    ``level`` octaves.
    """
    groups = []
    for lam in config.wavelengths:
        lam_s = lam * scale
        level = pyramid_level(lam_s, config.pyramid_wavelength)
        lam_l = lam_s / 2**level
        sigma = config.sigma_per_wavelength * lam_l
        half = max(1, int(math.ceil(config.support * sigma)))
        if half > MAX_KERNEL_HALF:
            raise GaborConfigError(
                f"a wavelength of {lam_s:.3g} px needs a {2 * half + 1} px kernel (at most "
                f"{2 * MAX_KERNEL_HALF + 1}): use a smaller scale or pyramid_wavelength > 0")
        stack = []
        for k in range(config.n_orientations):
            theta = k * math.pi / config.n_orientations
            stack.extend(gabor_pair(lam_l, theta, sigma, config.gamma, half))
        arr = (np.stack(stack) * 2.0**level).astype(np.float32)  # (2 n_or, K, K)
        arr.setflags(write=False)
        groups.append((level, half, arr))
    return tuple(groups)


def _as_points(points) -> np.ndarray:
    pts = as_real_array(points, PointsShapeError, "points must be real (x, y) positions")
    if pts.ndim == 1 and pts.shape == (2,):
        pts = pts[None]
    if pts.ndim != 2 or pts.shape[1] != 2 or not np.all(np.isfinite(pts)):
        raise PointsShapeError(f"points must be a finite (P, 2) array of (x, y), got {pts.shape}")
    return pts


class GaborBank:
    """A bank of complex Gabor wavelets.

    Parameters
    ----------
    config : :class:`GaborBankConfig`.
    """

    def __init__(self, config: GaborBankConfig | None = None) -> None:
        self.config = config or GaborBankConfig()
        self.config.validate()

    @property
    def n_filters(self) -> int:
        return self.config.n_filters

    def kernels(self, scale: float = 1.0) -> list[np.ndarray]:
        """The complex kernels at ``scale``, ordered (wavelength, orientation); list of F arrays."""
        out = []
        for level, _, stack in _kernel_groups(self.config, _check_scale(scale)):
            if level:
                raise GaborConfigError("kernels() needs pyramid_wavelength=0 (full resolution)")
            out.extend(stack[0::2].astype(np.float64) + 1j * stack[1::2])
        return out

    def jet(self, image, points, scale: float = 1.0, mode: str = "magnitude",
            border: str = "constant") -> np.ndarray:
        """Jets at ``points``.

        Parameters
        ----------
        image : shape (H, W) grey or (H, W, 3) RGB (converted to grey), any numeric dtype
            and intensity scale (the jets are linear in the image).
        points : shape (P, 2), (x, y) = (column, row) pixel coordinates, rounded to the
            nearest pixel (for a wavelet on pyramid level L, to the nearest multiple of
            2^L px: see ``pyramid_wavelength``); points may lie anywhere, outside pixels
            count as 0 (``border="constant"``: a point whose kernels all lie outside the
            image gets exactly 0) or as the mirrored image (``"reflect"``; a point
            beyond the mirrored band, as wide as the largest kernel's half size, is
            moved onto its outer edge).
        scale : multiplies the wavelengths, sigmas and kernel sizes.
        mode : ``"magnitude"`` (|response|, shape (P, F)), ``"complex"`` (shape (P, F),
            complex) or ``"real"`` (even and odd parts, shape (P, 2F)).

        Returns
        -------
        The jets, ordered wavelength-major (index = i_wavelength * n_orientations + k).
        """
        if mode not in JET_MODES:
            raise GaborConfigError(f"mode must be one of {JET_MODES}, got {mode!r}")
        if border not in BORDERS:
            raise GaborConfigError(f"border must be one of {tuple(BORDERS)}, got {border!r}")
        img = to_grey(image)
        pts = _as_points(points)
        groups = _kernel_groups(self.config, _check_scale(scale))
        if len(pts) == 0:
            width = 2 * self.n_filters if mode == "real" else self.n_filters
            return np.empty((0, width), complex if mode == "complex" else float)
        cv_border = BORDERS[border]
        levels = [img]
        for _ in range(max(g[0] for g in groups)):
            levels.append(cv2.pyrDown(levels[-1], borderType=cv2.BORDER_REPLICATE))
        padded = {}
        parts = []
        for level, half, stack in groups:
            lev_img = levels[level]
            pad = max(h for lv, h, _ in groups if lv == level)
            if level not in padded:
                padded[level] = cv2.copyMakeBorder(lev_img, pad, pad, pad, pad, cv_border, value=0)
            pimg = padded[level]
            h, w = lev_img.shape
            lp = pts / 2**level
            constant = cv_border == cv2.BORDER_CONSTANT
            col = _padded_index(lp[:, 0], w, pad, constant)
            row = _padded_index(lp[:, 1], h, pad, constant)
            patches = _patches(pimg, row, col, half)  # (P, K, K)
            resp = patches.reshape(len(pts), -1) @ stack.reshape(stack.shape[0], -1).T
            parts.append(resp.astype(np.float64))  # (P, 2 n_or)
        real = np.concatenate(parts, axis=1)  # even/odd interleaved
        even, odd = real[:, 0::2], real[:, 1::2]
        if mode == "magnitude":
            return np.hypot(even, odd)
        if mode == "complex":
            return even + 1j * odd
        return np.concatenate([even, odd], axis=1)


def _padded_index(coord: np.ndarray, size: int, pad: int, constant: bool) -> np.ndarray:
    """Index in the image padded by ``pad`` of the pixel nearest each ``coord``, shape (P,).

    Coordinates beyond the padding are clamped (in float, before the cast, so that huge
    ones cannot wrap around to the other side). With the constant (zero) border a point
    is clamped one pixel beyond the padding, where even a kernel of half size ``pad``
    covers only padding and the edge rows it repeats (:func:`_patches`): a point whose
    every kernel lies outside the image gets exactly 0. With the mirrored border it stays
    on the outermost padded pixel, as before.
    """
    lo, hi = (-pad - 1, size + pad) if constant else (-pad, size - 1 + pad)
    return np.clip(np.rint(coord), lo, hi).astype(int) + pad


def _patches(pimg: np.ndarray, row: np.ndarray, col: np.ndarray, half: int) -> np.ndarray:
    """The (2 half + 1)^2 patches of ``pimg`` centred on (``row``, ``col``), shape (P, K, K);
    rows and columns beyond ``pimg`` repeat its edge.

    Patches inside ``pimg`` (all of them for the recognition pipeline's mosaic) are block
    copies from a sliding-window view. Profiled on a 160 x 120 table frame (5 blobs, 165
    points, 4 wavelengths): the per-pixel fancy index took 1.8 ms of the frame's ~3.5 ms
    of features (the largest item of a detect); the view takes 0.22 ms.
    """
    k = 2 * half + 1
    top, left = row - half, col - half
    if top.min() >= 0 and left.min() >= 0 and top.max() + k <= pimg.shape[0] \
            and left.max() + k <= pimg.shape[1]:
        return sliding_window_view(pimg, (k, k))[top, left]
    off = np.arange(-half, half + 1)
    rr = np.clip(row[:, None] + off[None, :], 0, pimg.shape[0] - 1)
    cc = np.clip(col[:, None] + off[None, :], 0, pimg.shape[1] - 1)
    return pimg[rr[:, :, None], cc[:, None, :]]


def _check_scale(scale: float) -> float:
    """``scale`` rounded for the kernel cache (6 decimals), if it is usable."""
    if not _finite_above(scale, 0) or round(float(scale), 6) == 0:
        raise GaborConfigError(f"scale must be a finite number of at least 1e-6, got {scale!r}")
    return round(float(scale), 6)


def lattice_points(centers, shape: tuple[int, int] = (3, 3), spacing: float = 8.0) -> np.ndarray:
    """Points of a ``shape`` lattice of ``spacing`` pixels around each centre.

    Parameters
    ----------
    centers : shape (P, 2) or (2,), (x, y).

    Returns
    -------
    shape (P * shape[0] * shape[1], 2), the lattice of centre 0 first (row-major).
    """
    c = _as_points(centers)
    if not (isinstance(shape, tuple | list) and len(shape) == 2
            and all(isinstance(v, int | np.integer) and v >= 1 for v in shape)):
        raise GaborConfigError(f"shape must be (rows, columns) of integers >= 1, got {shape!r}")
    if not _finite_above(spacing, 0):
        raise GaborConfigError(f"spacing must be a finite number > 0, got {spacing!r}")
    gy = (np.arange(shape[0]) - (shape[0] - 1) / 2.0) * spacing
    gx = (np.arange(shape[1]) - (shape[1] - 1) / 2.0) * spacing
    off = np.stack(np.meshgrid(gx, gy, indexing="xy"), axis=-1).reshape(-1, 2)
    return (c[:, None, :] + off[None, :, :]).reshape(-1, 2)


def orientation_invariant(jets: np.ndarray, n_orientations: int) -> np.ndarray:
    """Make magnitude jets invariant to in-plane rotation by steps of pi / n_orientations.

    A rotation of the image shifts each scale's orientation profile cyclically; the
    modulus of its discrete Fourier transform over orientations is unchanged by that
    shift.  Returns shape (P, n_scales * (n_orientations // 2 + 1)).
    """
    if not is_integer(n_orientations) \
            or n_orientations < 1:
        raise GaborConfigError(f"n_orientations must be an integer >= 1, got {n_orientations!r}")
    jets = np.asarray(jets, dtype=float)
    if jets.ndim != 2:
        raise PointsShapeError(f"jets must be (P, F), got shape {jets.shape}")
    p, f = jets.shape
    if f % n_orientations:
        raise GaborConfigError(f"jet length {f} is not a multiple of {n_orientations}")
    prof = jets.reshape(p, f // n_orientations, n_orientations)
    return np.abs(np.fft.rfft(prof, axis=2)).reshape(p, -1)


def ring_points(centre, radius: float, n_points: int) -> np.ndarray:
    """``n_points`` points on a circle of ``radius`` pixels around ``centre`` (x, y).

    Point k lies at angle 2 pi k / n_points from the +x axis (towards +y, i.e. clockwise on
    screen).  Returns shape (n_points, 2).
    """
    ang = 2.0 * np.pi * np.arange(n_points) / n_points
    return _as_points(centre)[0] + radius * np.c_[np.cos(ang), np.sin(ang)]


def ring_invariant(jets: np.ndarray, n_orientations: int) -> np.ndarray:
    """Rotation-invariant descriptor of magnitude jets taken on a ring (:func:`ring_points`).

    Turning the image by one ring step (2 pi / n) moves every jet one place along the
    ring and turns its orientation profile by s = 2 n_orientations / n steps.  Expressing
    each jet's orientations relative to its radial direction (rolling point k's profile
    by -s k) leaves a pure cyclic shift along the ring, whose DFT modulus is invariant.

    Parameters
    ----------
    jets : shape (n, n_scales * n_orientations), the ring's jets in order, or
        (B, n, n_scales * n_orientations) for B rings at once.

    Returns
    -------
    shape ((n // 2 + 1) * n_scales * n_orientations,), or (B, that) for batched input.
    """
    batched = jets.ndim == 3
    j = jets if batched else jets[None]
    b, n, f = j.shape
    if f % n_orientations or (2 * n_orientations) % n:
        raise GaborConfigError(
            f"ring of {n} points needs 2 * n_orientations ({2 * n_orientations}) divisible by "
            f"it and a jet length ({f}) divisible by n_orientations")
    step = 2 * n_orientations // n
    prof = j.reshape(b, n, f // n_orientations, n_orientations)
    k = np.arange(n)[:, None]
    idx = (np.arange(n_orientations)[None, :] + step * k) % n_orientations  # (n, n_or)
    rel = np.take_along_axis(prof, idx[None, :, None, :], axis=3)
    out = np.abs(np.fft.rfft(rel, axis=1)).reshape(b, -1)
    return out if batched else out[0]
