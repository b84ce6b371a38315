"""The recognition pipeline: frame -> blobs -> Gabor-jet features -> LLM classifier -> detections.

Paper section 3: figure-ground segmentation, one ROI per blob with its fixation point at
the intensity centroid, optional log intensity and Laplacian, a jet of Gabor filters at
the fixation point, and an LLM network classifying the jets.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from threadpoolctl import ThreadpoolController

from sensorimotor.llm import LLMClassifier
from sensorimotor.llm import load as load_llm
from sensorimotor.vision.errors import ClassifierNotTrainedError, ImageFormatError
from sensorimotor.vision.features import JetFeatureConfig, blob_features
from sensorimotor.vision.gabor import GaborBank, GaborBankConfig
from sensorimotor.vision.preprocess import preprocess, to_grey
from sensorimotor.vision.segmentation import Blob, SegmentationConfig, find_blobs

_THREADS: list[ThreadpoolController] = []


def single_blas_thread():
    """Context limiting BLAS to one thread (10 us; kept controller).

    A frame's matrix products are small; BLAS threads only add overhead there and
    oversubscribe a busy machine (measured 3x slower at load 6 on two cores).
    """
    if not _THREADS:
        _THREADS.append(ThreadpoolController())
    return _THREADS[0].limit(limits=1, user_api="blas")


def default_features() -> JetFeatureConfig:
    """Jets at the fixation and on rings of radius 5 and 10 px, rotation invariant."""
    return JetFeatureConfig(rings=(5.0, 10.0))


@dataclass(frozen=True)
class PipelineConfig:
    """Configuration of :class:`RecognitionPipeline`.

    use_colour : append colour features when the frame is RGB (``features.colour``
        is then switched on); False treats every frame as grey.
    log_transform, laplacian : the optional preprocessing of the grey image before the
        jets (segmentation always sees the raw frame).
    """

    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    features: JetFeatureConfig = field(default_factory=default_features)
    use_colour: bool = True
    log_transform: bool = False
    laplacian: bool = False

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> PipelineConfig:
        feat = dict(d["features"])
        bank = dict(feat.pop("bank"))
        bank["wavelengths"] = tuple(bank["wavelengths"])
        feat["lattice"] = tuple(feat["lattice"])
        feat["rings"] = tuple(feat["rings"])
        return cls(segmentation=SegmentationConfig(**d["segmentation"]),
                   features=JetFeatureConfig(bank=GaborBankConfig(**bank), **feat),
                   use_colour=d["use_colour"], log_transform=d["log_transform"],
                   laplacian=d["laplacian"])


@dataclass
class Detection:
    """One recognised object: label, confidence in [0, 1], fixation (x, y), bbox, area."""

    class_name: str
    confidence: float
    fixation: tuple[float, float]
    bbox: tuple[int, int, int, int]
    area: int

    def to_dict(self) -> dict:
        return asdict(self)


def match_blobs(blobs: Sequence[Blob], masks: Sequence[np.ndarray]) -> list[int]:
    """For each blob the index of the mask it overlaps most (-1 if none)."""
    out = []
    for b in blobs:
        overlap = [int(np.count_nonzero(b.mask & m)) for m in masks]
        k = int(np.argmax(overlap)) if overlap else -1
        out.append(k if k >= 0 and overlap[k] > 0 else -1)
    return out


class RecognitionPipeline:
    """Segmentation, Gabor jets and an LLM classifier.

    Parameters
    ----------
    config : :class:`PipelineConfig`.
    classifier : an unfitted classifier with ``fit(X, labels)``, ``predict_proba(X)`` and
        ``classes_`` (default :func:`default_classifier`).
    """

    def __init__(self, config: PipelineConfig | None = None, classifier=None) -> None:
        self.config = config or PipelineConfig()
        self.classifier = classifier if classifier is not None else default_classifier()
        self._bank = GaborBank(self.config.features.bank)
        self._fitted = False

    def _colour(self, image: np.ndarray) -> bool:
        return bool(self.config.use_colour and image.ndim == 3)

    def blobs(self, image, grey=None) -> list[Blob]:
        """Blobs of ``image`` (H, W) grey or (H, W, 3) RGB (``grey``: its luminance, if known)."""
        img = _check_image(image)
        seg = self.config.segmentation
        if grey is None:
            grey = to_grey(img)
        return find_blobs(img if seg.method == "colour" else grey, seg, grey=grey)

    def features(self, image, blobs: Sequence[Blob], grey=None) -> np.ndarray:
        """Feature vectors of ``blobs``, shape (len(blobs), D)."""
        img = _check_image(image)
        cfg = self.config
        if grey is None or cfg.log_transform or cfg.laplacian:
            grey = preprocess(img, cfg.log_transform, cfg.laplacian)
        colour = self._colour(img)
        # replace, not JetFeatureConfig(**asdict(...)): asdict deep-copies the nested bank
        # config on every frame (profiled: 31 us per frame; replace: 4 us)
        feat_cfg = replace(cfg.features, colour=colour)
        return blob_features(grey, list(blobs), feat_cfg, self._bank,
                             rgb=img if colour else None)

    def training_set(self, images: Iterable, annotations: Iterable) -> tuple[np.ndarray, list]:
        """Features and labels of the blobs that overlap an annotated mask.

        ``annotations[i]`` is a list of ``(mask (H, W) bool, label)`` for ``images[i]``.
        """
        with single_blas_thread():
            return self._training_set(images, annotations)

    def _training_set(self, images, annotations):
        X, y = [], []
        for image, ann in zip(images, annotations, strict=True):
            blobs = self.blobs(image)
            idx = match_blobs(blobs, [m for m, _ in ann])
            keep = [b for b, k in zip(blobs, idx, strict=True) if k >= 0]
            if keep:
                X.append(self.features(image, keep))
                y.extend(ann[k][1] for k in idx if k >= 0)
        if not X:
            raise ImageFormatError("no annotated object was found by the segmentation")
        return np.vstack(X), y

    def fit(self, images: Iterable, annotations: Iterable) -> RecognitionPipeline:
        """Train the classifier on annotated images (see :meth:`training_set`)."""
        X, y = self.training_set(images, annotations)
        self.classifier.fit(X, np.asarray(y))
        self._fitted = True
        return self

    def fit_features(self, X: np.ndarray, labels) -> RecognitionPipeline:
        """Train the classifier on precomputed features."""
        self.classifier.fit(X, np.asarray(labels))
        self._fitted = True
        return self

    def detect(self, image) -> list[Detection]:
        """Detections of every blob in ``image``, largest blob first."""
        if not self._fitted:
            raise ClassifierNotTrainedError("train the pipeline (fit) or load one first")
        img = _check_image(image)
        with single_blas_thread():
            grey = to_grey(img)
            blobs = self.blobs(img, grey)
            if not blobs:
                return []
            proba = self.classifier.predict_proba(self.features(img, blobs, grey))
        classes = self.classifier.classes_
        best = np.argmax(proba, axis=1)
        return [Detection(str(classes[k]), float(proba[i, k]),
                          (float(b.fixation[0]), float(b.fixation[1])), b.bbox, b.area)
                for i, (b, k) in enumerate(zip(blobs, best, strict=True))]

    __call__ = detect

    def save(self, directory) -> None:
        """Write ``config.json`` and ``classifier.npz`` (an LLM classifier) to ``directory``."""
        if not self._fitted or not isinstance(self.classifier, LLMClassifier):
            raise ClassifierNotTrainedError("only a trained pipeline with an LLM can be saved")
        path = Path(directory)
        path.mkdir(parents=True, exist_ok=True)
        (path / "config.json").write_text(json.dumps(self.config.to_dict(), indent=1))
        self.classifier.save(path / "classifier.npz")

    @classmethod
    def load(cls, directory) -> RecognitionPipeline:
        """Read a pipeline written by :meth:`save`."""
        path = Path(directory)
        config = PipelineConfig.from_dict(json.loads((path / "config.json").read_text()))
        pipe = cls(config, load_llm(path / "classifier.npz"))
        pipe._fitted = True
        return pipe


def default_classifier() -> LLMClassifier:
    """The LLM classifier used by default: 4 nodes per class of 10, soft-max, ridge fit."""
    return LLMClassifier(n_nodes=40, beta_train=2.0, ridge=1.0, fit_method="lstsq")


def _check_image(image) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype.kind not in "uif":
        raise ImageFormatError(f"image dtype {img.dtype} is not numeric")
    if not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] in (3, 4))) or img.size == 0:
        raise ImageFormatError(f"image must be (H, W) or (H, W, 3), got shape {img.shape}")
    return img
