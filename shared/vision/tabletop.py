"""Recognising *and locating* toys on a table from one calibrated camera.

The recognition is the pipeline of :mod:`sensorimotor.vision.pipeline` (Gabor jets at
the fixation point, LLM classifier), with two changes for the table camera:

- figure-ground by colour (chroma, or brightness) on the dark table, then a small
  morphological closing, so that dark lettering (jenga) or patches (the soccer ball)
  do not split an object into several blobs;
- each detection gets a 3-D position: the viewing ray through the blob's mask
  centroid meets the plane ``z = table + h_c``, and the point is dropped onto the
  table. ``h_c`` is a per-class height, fitted by least squares on the training views:
  a toy seen off the image centre shows its side, so its silhouette centroid lies
  outward of its footprint by about ``h_c / camera height`` times its distance from
  the image centre (measured: 2-3 cm for the tall toys, under 1 cm for flat ones).

Positions are compared with the footprint centroid of each toy
(:func:`sensorimotor.scenes.footprint.label_centre`), which is what the mask centroid
of an ideal top view measures.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from sensorimotor.checks import is_integer, is_real
from sensorimotor.scenes.footprint import label_centre
from sensorimotor.scenes.projection import backproject_to_plane, camera_pose, plane_slopes
from sensorimotor.scenes.toys import Frame
from sensorimotor.vision.config_io import read_json
from sensorimotor.vision.errors import (
    ClassifierNotTrainedError,
    ImageFormatError,
    PipelineFileError,
)
from sensorimotor.vision.pipeline import (
    PipelineConfig,
    RecognitionPipeline,
    default_features,
    match_blobs,
    single_blas_thread,
)
from sensorimotor.vision.preprocess import to_grey
from sensorimotor.vision.segmentation import Blob, SegmentationConfig, find_blobs, foreground_mask

STATE_FILE = "tabletop.json"


def tabletop_pipeline_config() -> PipelineConfig:
    """Colour figure-ground (no opening: it erases the mug's 1-px handle), default jets."""
    return PipelineConfig(segmentation=SegmentationConfig(method="colour", threshold=30.0,
                                                          min_area=25, open_px=0),
                          features=default_features(), use_colour=True)


@dataclass
class TabletopDetection:
    """One object: class, confidence, ROI and fixation (pixels), position on the table (m).

    roi : (x0, y0, x1, y1) inclusive; fixation, centroid : (x, y) pixels; position :
    (x, y, z) in the world, z the table height; height : the class height h_c used.
    """

    class_name: str
    confidence: float
    roi: tuple[int, int, int, int]
    fixation: tuple[float, float]
    centroid: tuple[float, float]
    area: int
    position: tuple[float, float, float]
    height: float


@dataclass
class CalibrationSample:
    """One training blob for the height fit: its class, ray slope (2,), residual (2,)."""

    class_name: str
    slope: np.ndarray = field(repr=False)
    residual: np.ndarray = field(repr=False)


class TabletopVision:
    """Table-camera recognition and localisation (see the module documentation).

    Parameters
    ----------
    config : :class:`PipelineConfig` (default :func:`tabletop_pipeline_config`).
    close_px : radius of the closing applied to the figure mask (0: none).
    classifier : an unfitted classifier (default the pipeline's LLM).

    Attributes
    ----------
    heights_ : dict class name -> h_c (m), after :meth:`fit`.
    """

    def __init__(self, config: PipelineConfig | None = None, close_px: int = 2,
                 classifier=None) -> None:
        self.pipeline = RecognitionPipeline(config or tabletop_pipeline_config(), classifier)
        self.close_px = int(close_px)
        self.heights_: dict[str, float] = {}

    @property
    def config(self) -> PipelineConfig:
        return self.pipeline.config

    @property
    def classes(self) -> list[str]:
        return [str(c) for c in self.pipeline.classifier.classes_]

    # -- segmentation ----------------------------------------------------------------------
    def mask(self, image: np.ndarray, grey: np.ndarray | None = None) -> np.ndarray:
        """The figure mask (H, W) bool, before closing, of a frame on the 0..255 scale.

        For the colour method (the default) it is :func:`foreground_mask`'s, computed with
        OpenCV channel minima and maxima: 0.2 ms instead of 3 ms per 160 x 120 frame
        (numpy reduces over a last axis of 3 slowly).
        """
        seg = self.config.segmentation
        img = np.asarray(image)
        if seg.method != "colour" or seg.open_px > 0 or img.dtype != np.uint8:
            return foreground_mask(image, seg)
        r, g, b = cv2.split(np.ascontiguousarray(img[..., :3]))
        chroma = cv2.subtract(cv2.max(cv2.max(r, g), b), cv2.min(cv2.min(r, g), b))
        grey = to_grey(img) if grey is None else grey
        return (chroma > seg.threshold) | (grey > 2 * seg.threshold)

    def blobs(self, image: np.ndarray, grey: np.ndarray | None = None) -> list[Blob]:
        """Blobs of an RGB frame (H, W, 3) on the 0..255 scale, largest first (colour mask,
        then closing)."""
        seg = self.config.segmentation
        grey = to_grey(image) if grey is None else grey
        mask = self.mask(image, grey)
        if self.close_px > 0:
            k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * self.close_px + 1,) * 2)
            mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, k).astype(bool)
        return find_blobs(image, seg, mask=mask, grey=grey)

    # -- training --------------------------------------------------------------------------
    def fit(self, frames: Iterable[Frame]) -> TabletopVision:
        """Train the classifier and the class heights on rendered table frames.

        Each frame's labels give the classes and poses; its camera, the rays. The table
        height is the z of the labels' positions (the toys rest on it).
        """
        X, labels, samples = [], [], []
        with single_blas_thread():
            for frame in frames:
                blobs = self.blobs(frame.rgb)
                idx = match_blobs(blobs, [o.mask for o in frame.objects])
                keep = [(b, frame.objects[k]) for b, k in zip(blobs, idx, strict=True) if k >= 0]
                if not keep:
                    continue
                X.append(self.pipeline.features(frame.rgb, [b for b, _ in keep]))
                labels += [o.class_name for _, o in keep]
                samples += _calibration_samples(frame, keep)
        if not X:
            raise ImageFormatError("no labelled toy was found by the segmentation")
        self.pipeline.fit_features(np.vstack(X), np.asarray(labels))
        self.heights_ = fit_heights(samples)
        return self

    # -- recall ----------------------------------------------------------------------------
    def detect(self, image: np.ndarray, intrinsics: np.ndarray, rotation: np.ndarray,
               position: np.ndarray, plane_z: float) -> list[TabletopDetection]:
        """Detections of one RGB frame (H, W, 3) of a camera with intrinsics ``K`` (3, 3)
        and pose (``rotation`` (3, 3), ``position`` (3,)) over the table ``z = plane_z``."""
        if not self.heights_:
            raise ClassifierNotTrainedError("train the tabletop vision (fit) or load one first")
        img = np.asarray(image)
        if img.ndim != 3 or img.shape[2] not in (3, 4) or img.dtype != np.uint8:
            raise ImageFormatError(f"the table camera gives (H, W, 3) uint8 frames, got "
                                   f"{img.shape} {img.dtype}")
        with single_blas_thread():
            grey = to_grey(img)
            blobs = self.blobs(img, grey)
            if not blobs:
                return []
            proba = self.pipeline.classifier.predict_proba(
                self.pipeline.features(img, blobs, grey))
        names = self.classes
        best = np.argmax(proba, axis=1)
        heights = np.array([self.heights_.get(names[k], 0.0) for k in best])
        centroids = np.array([b.centroid for b in blobs])
        points = backproject_to_plane(intrinsics, rotation, position, centroids,
                                      plane_z + heights)
        points[:, 2] = plane_z
        return [TabletopDetection(names[k], float(proba[i, k]), tuple(map(int, b.roi)),
                                  (float(b.fixation[0]), float(b.fixation[1])),
                                  (float(b.centroid[0]), float(b.centroid[1])), int(b.area),
                                  tuple(float(v) for v in points[i]), float(heights[i]))
                for i, (b, k) in enumerate(zip(blobs, best, strict=True))]

    # -- files -----------------------------------------------------------------------------
    def save(self, directory: str | Path) -> None:
        """Write the pipeline (``config.json``, ``classifier.npz``) and ``tabletop.json``."""
        if not self.heights_:
            raise ClassifierNotTrainedError("only a trained tabletop vision can be saved")
        path = Path(directory)
        self.pipeline.save(path)
        (path / STATE_FILE).write_text(json.dumps(
            {"close_px": self.close_px, "heights": self.heights_}, indent=1))

    @classmethod
    def load(cls, directory: str | Path) -> TabletopVision:
        """Read what :meth:`save` wrote.

        Raises
        ------
        PipelineFileError
            if ``tabletop.json`` or ``config.json`` is missing, unreadable, not JSON or not
            what :meth:`save` writes; the message names the file and the fault.
        """
        path = Path(directory)
        close_px, heights = _read_state(path / STATE_FILE)
        vision = cls.__new__(cls)
        vision.pipeline = RecognitionPipeline.load(path)
        vision.close_px = close_px
        vision.heights_ = heights
        return vision


def _read_state(file: Path) -> tuple[int, dict[str, float]]:
    """``close_px`` and the class heights (m) in ``tabletop.json``; KeyError, TypeError or
    ValueError of a damaged file became builtin exceptions before."""
    state = read_json(file, "the tabletop vision state")
    close_px = state.get("close_px") if isinstance(state, dict) else None
    heights = state.get("heights") if isinstance(state, dict) else None
    if not (is_integer(close_px) and close_px >= 0):
        raise PipelineFileError(f"{file}: 'close_px' must be an integer >= 0, got {close_px!r}")
    if not (isinstance(heights, dict) and all(is_real(v) and math.isfinite(v)
                                              for v in heights.values())):
        raise PipelineFileError(f"{file}: 'heights' must map class names to heights in "
                                f"metres, got {heights!r}")
    return int(close_px), {str(k): float(v) for k, v in heights.items()}


def _calibration_samples(frame: Frame, matched: Sequence[tuple[Blob, object]]
                         ) -> list[CalibrationSample]:
    rotation, position = camera_pose(frame.camera)
    K = frame.camera.intrinsics
    out = []
    for blob, label in matched:
        truth = label_centre(label)
        base = backproject_to_plane(K, rotation, position, blob.centroid, truth[2])[0]
        slope = plane_slopes(rotation, K, blob.centroid)[0]
        out.append(CalibrationSample(label.class_name, slope, truth[:2] - base[:2]))
    return out


def fit_heights(samples: Sequence[CalibrationSample], max_height: float = 0.2
                ) -> dict[str, float]:
    """Per-class height ``h`` minimising ``sum |residual - h slope|^2``, clipped to
    ``[0, max_height]`` (closed form: ``h = sum slope.residual / sum slope.slope``)."""
    heights = {}
    for name in sorted({s.class_name for s in samples}):
        rows = [s for s in samples if s.class_name == name]
        A = np.concatenate([s.slope for s in rows])
        b = np.concatenate([s.residual for s in rows])
        denom = float(A @ A)
        heights[name] = float(np.clip(A @ b / denom, 0.0, max_height)) if denom > 0 else 0.0
    return heights
