"""The recognition pipeline: frame -> blobs -> Gabor-jet features -> LLM classifier -> detections.

Paper section 3: figure-ground segmentation, one ROI per blob with its fixation point at
the intensity centroid, optional log intensity and Laplacian, a jet of Gabor filters at
the fixation point, and an LLM network classifying the jets.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from threadpoolctl import OpenBLASController, ThreadpoolController

from sensorimotor.llm import LLMClassifier
from sensorimotor.llm import load as load_llm
from sensorimotor.vision.config_io import config_fields, read_json
from sensorimotor.vision.errors import (
    ClassifierNotTrainedError,
    ImageFormatError,
    PipelineConfigError,
    PipelineFileError,
    VisionError,
)
from sensorimotor.vision.features import JetFeatureConfig, blob_features, feature_length
from sensorimotor.vision.gabor import GaborBank, GaborBankConfig, lattice_points
from sensorimotor.vision.preprocess import check_255_scale, preprocess, to_grey
from sensorimotor.vision.segmentation import Blob, SegmentationConfig, find_blobs

_BLAS_LOCK = threading.Lock()
_BLAS: dict = {"controller": None, "users": 0}  # under _BLAS_LOCK; see single_blas_thread
CONFIG_FILE, CLASSIFIER_FILE = "config.json", "classifier.npz"
_FLAGS = ("use_colour", "log_transform", "laplacian")


@contextmanager
def single_blas_thread() -> Iterator[None]:
    """Context limiting BLAS to one thread (10 us; kept controller).

    A frame's matrix products are small; BLAS threads only add overhead there and
    oversubscribe a busy machine (measured 3x slower at load 6 on two cores).

    The limit is process-wide, so overlapping contexts (detections on several threads) share
    it: the first one in sets it, the last one out restores what was there before, whichever
    threads they are. (threadpoolctl 3.8 lets only one "controlling" thread change a pthreads
    OpenBLAS and silently ignores the others; under our lock we take that role.)
    """
    with _BLAS_LOCK:
        if _BLAS["users"] == 0:
            if _BLAS["controller"] is None:
                _BLAS["controller"] = ThreadpoolController()
            _take_blas_control()
            _BLAS["limiter"] = _BLAS["controller"].limit(limits=1, user_api="blas")
        _BLAS["users"] += 1
    try:
        yield
    finally:
        with _BLAS_LOCK:
            _BLAS["users"] -= 1
            if _BLAS["users"] == 0:
                _take_blas_control()
                _BLAS.pop("limiter").restore_original_limits()


def _take_blas_control() -> None:
    """Let this thread set OpenBLAS's thread count (a no-op where threadpoolctl has no
    controlling thread)."""
    clear = getattr(OpenBLASController, "clear_controlling_thread", None)
    if clear is not None:
        clear(force=True)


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

    def validate(self) -> None:
        """Check the segmentation method, the Gabor bank and the jet lattice.

        Raises
        ------
        VisionError
            (:class:`~sensorimotor.vision.errors.ImageFormatError` for the method,
            :class:`~sensorimotor.vision.errors.GaborConfigError` for the rest).
        """
        self.segmentation.validate()
        self.features.bank.validate()
        lattice_points(np.zeros(2), self.features.lattice, self.features.spacing)

    @classmethod
    def from_dict(cls, d: dict) -> PipelineConfig:
        """The configuration :meth:`to_dict` gave (e.g. read back from JSON).

        Fields missing inside ``segmentation`` and ``features`` take their defaults,
        except ``features.bank``, ``features.lattice``, ``features.rings`` and
        ``features.bank.wavelengths``.

        Raises
        ------
        PipelineConfigError
            naming the field that is missing, unknown, of the wrong kind or invalid.
        """
        top = config_fields(d, cls, "",
                            required=("segmentation", "features", *_FLAGS),
                            nested=("segmentation", "features"))
        feat = config_fields(top["features"], JetFeatureConfig, "features",
                             required=("bank", "lattice", "rings"), nested=("bank",))
        bank = config_fields(feat.pop("bank"), GaborBankConfig, "features.bank",
                             required=("wavelengths",))
        seg = config_fields(top["segmentation"], SegmentationConfig, "segmentation")
        config = cls(segmentation=SegmentationConfig(**seg),
                     features=JetFeatureConfig(bank=GaborBankConfig(**bank), **feat),
                     **{k: top[k] for k in _FLAGS})
        try:
            config.validate()
        except VisionError as exc:
            raise PipelineConfigError(f"invalid value: {exc}") from exc
        return config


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

    def _feature_width(self, colour: bool) -> int:
        """Length of the feature vectors of a frame with (True) or without colour."""
        return feature_length(replace(self.config.features, colour=colour), colour)

    def _check_frame_kind(self, image: np.ndarray) -> None:
        """Refuse a grey frame if the classifier was trained on RGB frames' colour
        features, or an RGB frame if it was trained on grey frames (use_colour=True).

        Without this the classifier refused the features with a column count ("X has
        597 columns but the network expects 600") that does not say what to pass.
        """
        n_in = getattr(self.classifier, "n_features_in_", None)
        colour = self._colour(image)
        if n_in is None or n_in == self._feature_width(colour) \
                or n_in != self._feature_width(not colour):
            return  # matches, or a classifier of another width: it says so itself
        if colour:
            raise ImageFormatError(f"this pipeline was trained on grey frames (H, W); got an "
                                   f"RGB frame of shape {image.shape}: pass its grey image "
                                   "(sensorimotor.vision.preprocess.to_grey)")
        raise ImageFormatError(f"this pipeline was trained on RGB frames (H, W, 3) and uses "
                               f"their colour; got shape {image.shape}: pass the RGB frame")

    def blobs(self, image, grey=None) -> list[Blob]:
        """Blobs of ``image`` (H, W) grey or (H, W, 3) RGB on the 0..255 scale (``grey``:
        its luminance, if known), largest first."""
        img = _check_image(image)
        seg = self.config.segmentation
        if grey is None:
            grey = to_grey(img)
        return find_blobs(img if seg.method == "colour" else grey, seg, grey=grey)

    def features(self, image, blobs: Sequence[Blob], grey=None) -> np.ndarray:
        """Feature vectors of ``blobs`` of ``image`` (H, W) or (H, W, 3) on the 0..255
        scale, shape (len(blobs), D); colour features only for an RGB image."""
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

        ``images[i]`` is (H, W) grey or (H, W, 3) RGB on the 0..255 scale of 8-bit frames
        (all of one kind when ``use_colour``); ``annotations[i]`` is a list of ``(mask
        (H, W) bool, label)`` for ``images[i]``.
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
        if len({x.shape[1] for x in X}) > 1:
            raise ImageFormatError("the training images mix grey (H, W) and RGB (H, W, 3) "
                                   "frames, whose features differ in length (colour): pass "
                                   "one kind, or use_colour=False")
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
        """Detections of every blob in ``image``, largest blob first.

        Parameters
        ----------
        image : shape (H, W) grey or (H, W, 3) RGB, the kind the pipeline was trained
            on when it uses colour, on the 0..255 scale of 8-bit frames (a float frame
            that looks like a 0..1 image is refused: multiply it by 255).

        Returns
        -------
        list of :class:`Detection`.
        """
        if not self._fitted:
            raise ClassifierNotTrainedError("train the pipeline (fit) or load one first")
        img = _check_image(image)
        self._check_frame_kind(img)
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
        (path / CONFIG_FILE).write_text(json.dumps(self.config.to_dict(), indent=1))
        self.classifier.save(path / CLASSIFIER_FILE)

    @classmethod
    def load(cls, directory) -> RecognitionPipeline:
        """Read a pipeline written by :meth:`save`.

        Raises
        ------
        PipelineFileError
            if ``config.json`` is missing, unreadable, not JSON or not a valid
            configuration; the message names the file and the fault.
        sensorimotor.llm.ModelFileError
            if ``classifier.npz`` is missing or damaged.
        """
        pipe = cls(read_config(Path(directory) / CONFIG_FILE),
                   load_llm(Path(directory) / CLASSIFIER_FILE))
        pipe._fitted = True
        return pipe


def read_config(file) -> PipelineConfig:
    """The :class:`PipelineConfig` in the JSON file ``file`` (a ``config.json``).

    Raises
    ------
    PipelineFileError
        naming ``file`` and what is wrong with it.
    """
    d = read_json(file, "the pipeline configuration")
    try:
        return PipelineConfig.from_dict(d)
    except PipelineConfigError as exc:
        raise PipelineFileError(f"{file} is not a valid pipeline configuration: {exc}") from exc


def default_classifier() -> LLMClassifier:
    """The LLM classifier used by default: 4 nodes per class of 10, soft-max, ridge fit."""
    return LLMClassifier(n_nodes=40, beta_train=2.0, ridge=1.0, fit_method="lstsq")


def _check_image(image) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype.kind not in "uif":
        raise ImageFormatError(f"image dtype {img.dtype} is not numeric")
    if not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] in (3, 4))) or img.size == 0:
        raise ImageFormatError(f"image must be (H, W) or (H, W, 3), got shape {img.shape}")
    # every method: the features (the jet's log norm, the log transform) and the trained
    # classifier assume 0..255 intensities even where Otsu's segmentation would not
    check_255_scale(img)
    return img
