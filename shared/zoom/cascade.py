"""The neural-zooming cascade (paper section 4, Fig. 5): LLM stages on shrinking windows.

Stage 0 sees the whole image and predicts the centre of the next window; each further
stage sees a smaller window around its predecessor's estimate, at a finer scale, and
predicts the centre of the next; the last stage predicts the landmark itself. Each stage
predicts the *offset* of its target from its own window centre, in units of its window
size, so it learns one local correction.

Training follows the paper: every stage is trained on windows centred on the nominal
intermediate points ``c0 + t (landmark - c0)`` (``t`` the previous stage's
``interpolation``, ``c0`` the image centre), with two additions measured on validation
data: training windows are jittered around those points (so a stage learns to correct
its predecessor's errors), and the training images are augmented with random
placements (see :mod:`sensorimotor.zoom.augment`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from tqdm import tqdm

from sensorimotor import checks
from sensorimotor.llm import LLMRegressor
from sensorimotor.zoom.augment import augment
from sensorimotor.zoom.config import StageConfig, ZoomConfig
from sensorimotor.zoom.errors import (
    CascadeNotFittedError,
    ImageBatchError,
    LandmarkShapeError,
    ZoomConfigError,
)
from sensorimotor.zoom.features import as_image_batch, is_uint8, window_features, window_hog

FOREGROUND_LEVEL = 0.1
"""A pixel is foreground above this fraction of the brightest training pixel."""
FOREGROUND_MARGIN = 2.0
"""Accepted foreground fractions reach this factor beyond the training images' extremes."""

RegressorFactory = Callable[[StageConfig, int], Any]
"""Makes a stage's regressor (``fit(X, Y)``, ``predict(X)``) from its config and a seed."""


def llm_regressor(stage: StageConfig, seed: int) -> LLMRegressor:
    """The default stage regressor: an :class:`~sensorimotor.llm.LLMRegressor`."""
    return LLMRegressor(n_nodes=stage.n_nodes, beta_train=stage.beta_train,
                        beta_recall=stage.beta_recall, ridge=stage.ridge, random_state=seed)


def _as_landmarks(landmarks: np.ndarray, n: int) -> tuple[np.ndarray, bool]:
    """``landmarks`` as finite pixel positions (n, K, 2) and whether they were (n, 2)."""
    pts = checks.as_real_array(landmarks, LandmarkShapeError,
                               "landmarks must be real pixel positions")
    single = pts.ndim == 2
    if single:
        pts = pts[:, None, :]
    if pts.ndim != 3 or pts.shape[0] != n or pts.shape[2] != 2:
        raise LandmarkShapeError(
            f"landmarks must be (n, 2) or (n, K, 2) with n = {n} images, got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise LandmarkShapeError("landmarks must be finite")
    return pts, single


def _as_mask(mask) -> np.ndarray:
    """``mask`` as a bool array; only booleans (or the integers 0 and 1) are masks."""
    arr = np.asarray(mask)
    if arr.dtype.kind == "b":
        return arr
    if arr.dtype.kind in "iu" and np.isin(arr, (0, 1)).all():
        return arr.astype(bool)
    raise LandmarkShapeError(f"mask must hold booleans (which landmarks to train on), got "
                             f"dtype {arr.dtype}")


class ZoomCascade:
    """Locates K landmarks in grey images with a cascade of regressors on shrinking windows.

    Parameters
    ----------
    config : :class:`ZoomConfig` (default: three stages 80 / 40 / 20).
    regressor : a :data:`RegressorFactory` (default :func:`llm_regressor`); e.g. a
        k-nearest-neighbours factory for a peer on the same features.
    random_state : None, an int >= 0 or a Generator: the seed of the jitter, the
        augmentation and the regressors.
    progress : show a progress bar (stderr) while fitting.

    Attributes
    ----------
    image_shape_ : (H, W) of the training images.
    n_landmarks_ : K.
    uint8_input_ : whether the training images were uint8 (read as 0..255); predict takes
        images of the same kind.
    regressors_ : list over stages of lists over landmarks (a single shared regressor
        in stage 0 when ``config.share_first_stage``).
    foreground_level_ : grey value above which a pixel counts as foreground:
        ``FOREGROUND_LEVEL`` times the brightest training pixel.
    foreground_range_ : (lo, hi), the foreground fractions :meth:`foreground` accepts:
        half the smallest to twice the largest fraction of the training images (capped at
        1). An image outside it (blank, all bright, noise) is not like the training images,
        and the cascade's estimates on it mean nothing.
    """

    def __init__(self, config: ZoomConfig | None = None, regressor: RegressorFactory | None = None,
                 random_state: int | np.random.Generator | None = 0,
                 progress: bool = False) -> None:
        self.config = config or ZoomConfig()
        self.regressor = regressor or llm_regressor
        self.random_state = random_state
        self.progress = progress

    # ------------------------------------------------------------------ geometry
    def _centre(self) -> np.ndarray:
        h, w = self.image_shape_
        return np.array([w // 2, h // 2], dtype=float)

    def _nominal(self, k: int, landmarks: np.ndarray) -> np.ndarray:
        """Target of stage ``k`` (its next window centre), shape like ``landmarks``."""
        c0 = self._centre()
        return c0 + self.config.stages[k].interpolation * (landmarks - c0)

    def _window_centres(self, k: int, landmarks: np.ndarray, rng: np.random.Generator
                        ) -> tuple[np.ndarray, np.ndarray]:
        """Training window centres of stage ``k`` (m, 2) and the image index of each (m,)."""
        n = len(landmarks)
        stage = self.config.stages[k]
        nominal = (np.broadcast_to(self._centre(), (n, 2)) if k == 0
                   else self._nominal(k - 1, landmarks))
        copies = self.config.jitter_copies if (k > 0 and stage.jitter > 0) else 1
        centres = np.repeat(nominal[None], copies, axis=0)  # (copies, n, 2)
        if copies > 1:
            centres[1:] += rng.uniform(-1, 1, (copies - 1, n, 2)) * stage.jitter * stage.size
        return np.rint(centres).reshape(-1, 2), np.tile(np.arange(n), copies)

    def _features(self, k: int, imgs: np.ndarray, centres: np.ndarray,
                  index: np.ndarray | None = None) -> np.ndarray:
        """Stage ``k``'s features of windows at ``centres`` (m, 2) in ``imgs[index]``: its
        Gabor jets, then its HOG if it has one, shape (m, F)."""
        stage = self.config.stages[k]
        jets = window_features(imgs, centres, stage.size, self.config.stage_features(k),
                               index=index)
        if stage.hog is None:
            return jets
        return np.hstack([jets, window_hog(imgs, centres, stage.size, stage.hog, index=index)])

    # ------------------------------------------------------------------ fitting
    def fit(self, images: np.ndarray, landmarks: np.ndarray,
            mask: np.ndarray | None = None) -> ZoomCascade:
        """Learn to locate ``landmarks`` in ``images``.

        Parameters
        ----------
        images : shape (n, H, W), grey (uint8 0..255 or float).
        landmarks : shape (n, 2) or (n, K, 2), pixel positions (x, y).
        mask : optional bool, shape (n,) or (n, K): which landmarks to train on (e.g.
            only visible fingertips); a shared first stage uses every image.
        """
        imgs = as_image_batch(images)
        if len(imgs) == 0:
            raise ImageBatchError("fit needs at least one training image")
        pts, single = _as_landmarks(landmarks, len(imgs))
        n, k_land = pts.shape[:2]
        mask = np.ones((n, k_land), bool) if mask is None else _as_mask(mask)
        if mask.ndim == 1:
            mask = mask[:, None]
        if mask.shape != (n, k_land):
            raise LandmarkShapeError(f"mask must be (n, K) = {(n, k_land)}, got {mask.shape}")
        if not isinstance(self.config, ZoomConfig):
            raise ZoomConfigError(f"config must be a ZoomConfig, got {self.config!r}")
        if not callable(self.regressor):
            raise ZoomConfigError("regressor must be a factory (stage config, seed) -> "
                                  f"regressor, got {self.regressor!r}")
        self.config.validate(imgs.shape[1:])
        self.image_shape_ = imgs.shape[1:]
        self.n_landmarks_ = k_land
        self.uint8_input_ = is_uint8(images)
        self._single = single
        self._learn_foreground(imgs)
        rng = _generator(self.random_state)
        imgs, pts, mask = augment(imgs, pts, self.config.augment, rng, mask)
        stages = self.config.stages
        jobs = [(k, j) for k in range(len(stages)) for j in range(k_land)
                if not (k == 0 and self.config.share_first_stage and j > 0)]
        self.regressors_: list[list[Any]] = [[] for _ in stages]
        for k, j in tqdm(jobs, disable=not self.progress, desc="zoom stages", leave=False):
            shared = k == 0 and self.config.share_first_stage
            rows = np.arange(len(imgs)) if shared else np.flatnonzero(mask[:, j])
            if rows.size == 0:
                raise LandmarkShapeError(f"landmark {j} has no training image in the mask")
            lm = pts[rows] if shared else pts[rows, j:j + 1]
            self.regressors_[k].append(self._fit_stage(k, imgs[rows], lm, rng))
        return self

    def _learn_foreground(self, imgs: np.ndarray) -> None:
        """The foreground level and the accepted range of foreground fractions."""
        self.foreground_level_ = FOREGROUND_LEVEL * float(imgs.max())
        fractions = (imgs > self.foreground_level_).mean(axis=(1, 2))
        self.foreground_range_ = (float(fractions.min()) / FOREGROUND_MARGIN,
                                  min(1.0, float(fractions.max()) * FOREGROUND_MARGIN))

    def foreground(self, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The foreground fraction of each image and whether it is in ``foreground_range_``.

        Parameters
        ----------
        images : shape (n, H, W) or (H, W), like the training images.

        Returns
        -------
        fractions : shape (n,), the fraction of pixels above ``foreground_level_``.
        accepted : bool, shape (n,).
        """
        imgs = self._recall_images(images)
        fractions = (imgs > self.foreground_level_).mean(axis=(1, 2))
        lo, hi = self.foreground_range_
        return fractions, (fractions >= lo) & (fractions <= hi)

    def _fit_stage(self, k: int, imgs: np.ndarray, landmarks: np.ndarray,
                   rng: np.random.Generator) -> Any:
        """Fit stage ``k`` for landmarks (m, K', 2) (K' > 1 only for a shared first stage)."""
        stage = self.config.stages[k]
        centres, idx = self._window_centres(k, landmarks[:, 0], rng)
        X = self._features(k, imgs, centres, index=idx)
        targets = self._nominal(k, landmarks[idx])  # (m, K', 2)
        Y = ((targets - centres[:, None, :]) / stage.size).reshape(len(idx), -1)
        seed = int(rng.integers(2**31 - 1))
        stage_cfg = stage if len(X) >= stage.n_nodes else _with_nodes(stage, len(X))
        return self.regressor(stage_cfg, seed).fit(X, Y)

    # ------------------------------------------------------------------ recall
    def predict(self, images: np.ndarray, return_path: bool = False):
        """Locate the landmarks.

        Parameters
        ----------
        images : shape (n, H, W) or (H, W), like the training images.
        return_path : also return the window centres every stage used.

        Returns
        -------
        estimates : shape (n, 2) (one landmark) or (n, K, 2), pixel positions (x, y).
        path : only with ``return_path``, shape (n, K, n_stages, 2), the window centre of
            each stage (stage 0: the image centre).
        """
        imgs = self._recall_images(images)
        n, k_land = len(imgs), self.n_landmarks_
        stages = self.config.stages
        path = np.empty((n, k_land, len(stages), 2))
        if n == 0:
            empty = np.empty((0, 2) if self._single else (0, k_land, 2))
            return (empty, path) if return_path else empty
        c0 = np.broadcast_to(self._centre(), (n, 2))
        path[:, :, 0] = c0[:, None]
        x0 = self._features(0, imgs, c0)
        est = np.empty((n, k_land, 2))
        for j, reg in enumerate(self.regressors_[0]):
            out = reg.predict(x0).reshape(n, -1, 2) * stages[0].size + c0[:, None]
            if len(self.regressors_[0]) == 1:
                est[:] = out
            else:
                est[:, j] = out[:, 0]
        # All landmarks' windows of a stage in one feature call (image-major rows), then
        # each landmark's regressor on its rows. Profiled (80 x 80 hand, 5 fingertips): one
        # call per landmark and stage made 11 feature calls per predict (~1.1 ms), now 3
        # (~0.5 ms); the predict went from 4.1 to ~1.1 ms, most of it now the 11 LLMs.
        image_of = np.repeat(np.arange(n), k_land)
        for k in range(1, len(stages)):
            centre = np.rint(est)  # (n, K, 2)
            path[:, :, k] = centre
            size = stages[k].size
            x = self._features(k, imgs, centre.reshape(-1, 2), index=image_of
                               ).reshape(n, k_land, -1)
            for j in range(k_land):
                est[:, j] = centre[:, j] + self.regressors_[k][j].predict(x[:, j]) * size
        if len(stages) > 1:
            for j in range(k_land):
                est[:, j] = self._refine(imgs, est[:, j], j)
        result = est[:, 0] if self._single else est
        if return_path:
            return result, path
        return result

    def _recall_images(self, images: np.ndarray) -> np.ndarray:
        """``images`` as a float batch, checked against the training images' shape and kind."""
        if not hasattr(self, "regressors_"):
            raise CascadeNotFittedError("the cascade is not fitted; call fit() first")
        imgs = as_image_batch(images)
        if imgs.shape[1:] != tuple(self.image_shape_):
            raise ImageBatchError(
                f"images are {imgs.shape[1:]}, the cascade was trained on {self.image_shape_}")
        if is_uint8(images) != self.uint8_input_:
            # uint8 is read as 0..255 (scaled to 0..1), floats as they are: a mix is off
            # by a factor of 255 and lands the estimates far outside the image
            trained, given = ("uint8 (0..255)", "floats") if self.uint8_input_ else (
                "floats", "uint8 (0..255)")
            raise ImageBatchError(f"the cascade was trained on {trained} images, these are "
                                  f"{given}: pass images of the training kind")
        return imgs

    def _stage_step(self, k: int, j: int, imgs: np.ndarray, centre: np.ndarray) -> np.ndarray:
        """Stage ``k``'s estimate for landmark ``j`` from windows at integer ``centre`` (n, 2)."""
        x = self._features(k, imgs, centre)
        return centre + self.regressors_[k][j].predict(x) * self.config.stages[k].size

    def _refine(self, imgs: np.ndarray, est: np.ndarray, j: int) -> np.ndarray:
        """Re-centre the last window on its own estimate, up to ``refine_iterations`` times.

        Only estimates that moved by at least ``refine_tolerance`` px in the previous
        application are applied again (a fixed-point iteration per image).
        """
        cfg = self.config
        est = est.copy()
        active = np.arange(len(est))
        for _ in range(cfg.refine_iterations):
            if active.size == 0:
                break
            new = self._stage_step(len(cfg.stages) - 1, j, imgs[active], np.rint(est[active]))
            moved = np.linalg.norm(new - est[active], axis=1)
            est[active] = new
            active = active[moved >= cfg.refine_tolerance]
        return est


def _generator(seed) -> np.random.Generator:
    """The generator of ``random_state``: None, an int >= 0 or a Generator."""
    return checks.as_generator(seed, ZoomConfigError)


def _with_nodes(stage: StageConfig, n_nodes: int) -> StageConfig:
    return replace(stage, n_nodes=max(1, n_nodes))
