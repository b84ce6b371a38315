"""Configuration of the zoom cascade: stages, features and training augmentation.

The paper's configuration (section 4), :func:`paper_config`: three stages, a coarse view
of the whole 80 x 80 image, then 40 x 40 and 20 x 20 windows; per stage 36 Gabor
wavelets (a 3 x 3 lattice over the central half of the window, 4 orientations 45 deg
apart) whose wavelength shrinks with the window.

The default :class:`ZoomConfig` deviates from it in five ways, each measured on
validation images of seeds disjoint from the experiment's: a second, twice as long
wavelength at every lattice point, 8 orientations instead of 4 (144 features per stage),
rotations up to 10 deg in the placement augmentation, 60 sharper LLM nodes in the
40 x 40 and 20 x 20 stages (:data:`FINE_LLM`), and histograms of oriented gradients
(:class:`HogConfig`, 576 features) beside the jets of the 40 x 40 stage. The figures behind
each choice, and the ~60 variants tried and not adopted, are in ``docs/zoom-validation.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from sensorimotor.checks import is_integer, is_real
from sensorimotor.zoom.errors import ZoomConfigError

FEATURE_MODES = ("magnitude", "real")


@dataclass(frozen=True)
class FeatureConfig:
    """Gabor-jet features of one window.

    Attributes
    ----------
    wavelength : wavelength (px) of the wavelets in a window of ``reference_size``; a
        window of size ``s`` uses ``wavelength * s / reference_size``.
    reference_size : the window size at which ``wavelength`` applies (the image size).
    n_orientations : orientations ``k * 180 / n`` deg (4: 45 deg apart).
    lattice : (rows, columns) of jet points.
    lattice_fraction : spacing of the lattice points as a fraction of the window size
        (0.25: the 3 x 3 lattice spans the central half of the window).
    mode : ``"magnitude"`` (one value per wavelet) or ``"real"`` (even and odd parts).
    sigma_per_wavelength : Gabor envelope sigma / wavelength.
    extra_wavelengths : further wavelengths (px at ``reference_size``, scaled like
        ``wavelength``) whose jets are appended at the same lattice points: ``(32.0,)``
        doubles the 36 features to 72 (two scales). ``()`` is the paper's single scale.
    """

    wavelength: float = 16.0
    reference_size: int = 80
    n_orientations: int = 4
    lattice: tuple[int, int] = (3, 3)
    lattice_fraction: float = 0.25
    mode: str = "magnitude"
    sigma_per_wavelength: float = 0.56
    extra_wavelengths: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        # JSON round trips give lists; the feature caches need hashable tuples.
        try:
            object.__setattr__(self, "lattice", tuple(int(v) for v in self.lattice))
            object.__setattr__(self, "extra_wavelengths",
                               tuple(float(v) for v in self.extra_wavelengths))
        except (TypeError, ValueError) as exc:
            raise ZoomConfigError(f"features: lattice must be (rows, columns) of integers and "
                                  f"extra_wavelengths a list of numbers ({exc})") from None

    @property
    def wavelengths(self) -> tuple[float, ...]:
        """All wavelengths, the main one first."""
        return (self.wavelength, *self.extra_wavelengths)

    @property
    def n_features(self) -> int:
        per = self.n_orientations * (2 if self.mode == "real" else 1)
        return self.lattice[0] * self.lattice[1] * per * len(self.wavelengths)

    def validate(self) -> None:
        if not (all(np.isfinite(w) and w > 0 for w in self.wavelengths)
                and is_integer(self.reference_size) and self.reference_size >= 1):
            raise ZoomConfigError("features: wavelengths must be finite and positive, "
                                  "reference_size a positive integer")
        if len(self.lattice) != 2:
            raise ZoomConfigError(f"features: lattice must be (rows, columns), got {self.lattice}")
        if not (is_integer(self.n_orientations) and self.n_orientations >= 1
                and min(self.lattice) >= 1):
            raise ZoomConfigError("features: n_orientations and lattice sizes must be integers "
                                  ">= 1")
        if not self.lattice_fraction >= 0:
            raise ZoomConfigError("features: lattice_fraction must be >= 0")
        if self.mode not in FEATURE_MODES:
            raise ZoomConfigError(f"features: mode must be one of {FEATURE_MODES}")


@dataclass(frozen=True)
class HogConfig:
    """Histograms of oriented gradients appended to a stage's Gabor features
    (:mod:`sensorimotor.zoom.hog`).

    Attributes
    ----------
    cells : cells per window side (the window is cut into cells x cells; 5 cells of 8 px in
        a 40 x 40 window); blocks of 2 x 2 cells, one cell apart.
    bins : unsigned orientation bins over 0-180 deg.
    """

    cells: int = 5
    bins: int = 9

    @property
    def n_features(self) -> int:
        return (self.cells - 1) ** 2 * 4 * self.bins

    def validate(self, size: int) -> None:
        """Raise :class:`ZoomConfigError` unless usable in windows of ``size`` px."""
        if not (is_integer(self.cells) and is_integer(self.bins) and self.cells >= 2
                and self.bins >= 1):
            raise ZoomConfigError(f"hog: cells must be an integer >= 2 and bins one >= 1, got "
                                  f"cells {self.cells!r}, bins {self.bins!r}")
        if self.cells > size:
            raise ZoomConfigError(f"hog: {self.cells} cells do not fit a {size} px window")


@dataclass(frozen=True)
class StageConfig:
    """One stage: its window and its LLM.

    Attributes
    ----------
    size : window side (px); the first stage's window is the whole image.
    n_nodes, beta_train, beta_recall, ridge : the stage's
        :class:`~sensorimotor.llm.LLMRegressor`.
    jitter : training windows are centred up to ``jitter * size`` px (uniform, per
        axis) off their nominal centre, so the stage learns to correct its
        predecessor's errors (ignored for the first stage).
    interpolation : this stage's training target is ``c0 + interpolation *
        (landmark - c0)``, ``c0`` the image centre (paper: intermediate targets by
        interpolation between the final target and the image centre); the last stage
        must use 1.
    features : this stage's own :class:`FeatureConfig`, or ``None`` for the cascade's
        shared ``ZoomConfig.features``.
    hog : a :class:`HogConfig` to append histograms of oriented gradients of the window
        to its Gabor features, or ``None`` for none (the default 40 x 40 stage has them).
    """

    size: int
    n_nodes: int = 20
    beta_train: float = 2.0
    beta_recall: float | None = None
    ridge: float = 1.0
    jitter: float = 0.15
    interpolation: float = 1.0
    features: FeatureConfig | None = None
    hog: HogConfig | None = None

    def __post_init__(self) -> None:
        # JSON round trips give plain dicts for the nested configs.
        if isinstance(self.features, dict):
            object.__setattr__(self, "features", FeatureConfig(**self.features))
        if isinstance(self.hog, dict):
            object.__setattr__(self, "hog", HogConfig(**self.hog))


@dataclass(frozen=True)
class AugmentConfig:
    """Placement augmentation of the training images.

    The hand data vary in image position and size anyway (the placement parameters),
    so shifted and scaled copies of a training image (``cv2.warpAffine`` about the image
    centre, landmarks mapped exactly) are new samples of nearly the same distribution.

    Attributes
    ----------
    target_images : augment to about this many images (``ceil(target / n)`` copies per
        image, the original first); 0 or fewer than ``n`` switches augmentation off.
    shift : maximal shift (px) per axis, uniform.
    log_scale : scale factor ``exp(u)``, ``u`` uniform in ``[-log_scale, log_scale]``.
    rotation_deg : maximal in-plane rotation (deg), uniform.
    """

    target_images: int = 2000
    shift: float = 6.0
    log_scale: float = 0.1
    rotation_deg: float = 10.0

    def validate(self) -> None:
        if not (is_integer(self.target_images) and self.target_images >= 0):
            raise ZoomConfigError("augment: target_images must be an integer >= 0")
        for name, largest in (("shift", 1e4), ("log_scale", 1.0), ("rotation_deg", 180.0)):
            value = getattr(self, name)
            if not (_finite(value) and 0 <= value <= largest):
                raise ZoomConfigError(f"augment: {name} must be in [0, {largest:g}], got {value}")


SECOND_SCALE = 32.0
"""Default extra wavelength (px at the 80 px reference): twice the paper's 16 px."""


DEFAULT_ORIENTATIONS = 8
"""Default orientations per wavelength (22.5 deg apart; the paper's 4 in :func:`paper_config`)."""


def _default_features() -> FeatureConfig:
    return FeatureConfig(n_orientations=DEFAULT_ORIENTATIONS, extra_wavelengths=(SECOND_SCALE,))


def _paper_stages() -> tuple[StageConfig, ...]:
    return (StageConfig(80, n_nodes=10, jitter=0.0), StageConfig(40), StageConfig(20))


FINE_LLM = MappingProxyType({"n_nodes": 60, "beta_train": 12.0, "ridge": 1.0})
"""The default LLM of the 40 x 40 and 20 x 20 stages: more, sharper local maps (see the
module docstring; the paper's configuration keeps 20 nodes at beta 2)."""


def _default_stages() -> tuple[StageConfig, ...]:
    return (StageConfig(80, n_nodes=10, jitter=0.0), StageConfig(40, **FINE_LLM, hog=HogConfig()),
            StageConfig(20, **FINE_LLM))


@dataclass(frozen=True)
class ZoomConfig:
    """The whole cascade.

    Attributes
    ----------
    stages : the stages, coarse to fine (at least one).
    features : :class:`FeatureConfig` shared by all stages (scaled per window); the
        default adds a second scale and 8 orientations (144 features), see the module
        docstring.
    augment : :class:`AugmentConfig`, or ``None`` for none.
    jitter_copies : windows per training image and stage (the first unjittered).
    share_first_stage : with several landmarks, one first-stage LLM predicts all of
        them (its input, the whole image, is the same); otherwise one per landmark.
    refine_iterations : at recall, re-centre the last window on its own estimate and
        apply the last stage again, at most this many times (0: the paper's single pass).
    refine_tolerance : stop refining an estimate once it moves less than this (px).
    """

    stages: tuple[StageConfig, ...] = field(default_factory=_default_stages)
    features: FeatureConfig = field(default_factory=_default_features)
    augment: AugmentConfig | None = field(default_factory=AugmentConfig)
    jitter_copies: int = 3
    share_first_stage: bool = True
    refine_iterations: int = 0
    refine_tolerance: float = 0.5

    def __post_init__(self) -> None:
        # JSON round trips give plain dicts and lists for the nested configurations.
        stages = tuple(StageConfig(**st) if isinstance(st, dict) else st for st in self.stages)
        object.__setattr__(self, "stages", stages)
        if isinstance(self.features, dict):
            object.__setattr__(self, "features", FeatureConfig(**self.features))
        if isinstance(self.augment, dict):
            object.__setattr__(self, "augment", AugmentConfig(**self.augment))

    def stage_features(self, k: int) -> FeatureConfig:
        """The feature configuration of stage ``k`` (its own, else the shared one)."""
        own = self.stages[k].features
        return self.features if own is None else own

    def validate(self, image_shape: tuple[int, int] | None = None) -> None:
        """Raise :class:`ZoomConfigError` unless the configuration is usable."""
        if not self.stages:
            raise ZoomConfigError("the cascade needs at least one stage")
        self._validate_kinds()
        for i, stage in enumerate(self.stages):
            if not (is_integer(stage.size) and stage.size >= 2):
                raise ZoomConfigError(f"stage {i}: window size must be an integer >= 2, got "
                                      f"{stage.size!r}")
            if image_shape is not None and stage.size > max(image_shape):
                raise ZoomConfigError(f"stage {i}: the window ({stage.size} px) is larger than "
                                      f"the image {image_shape}")
            if not (is_integer(stage.n_nodes) and stage.n_nodes >= 1 and is_real(stage.ridge)
                    and stage.ridge >= 0 and _finite(stage.jitter) and stage.jitter >= 0):
                raise ZoomConfigError(f"stage {i}: need an integer n_nodes >= 1, ridge >= 0 and "
                                      "a finite jitter >= 0")
            if not _finite(stage.interpolation):
                raise ZoomConfigError(f"stage {i}: interpolation must be finite")
        if self.stages[-1].interpolation != 1.0:
            raise ZoomConfigError("the last stage must predict the landmark (interpolation 1)")
        if not (is_integer(self.refine_iterations) and self.refine_iterations >= 0
                and is_real(self.refine_tolerance) and self.refine_tolerance >= 0):
            raise ZoomConfigError("refine_iterations must be an integer >= 0 and "
                                  "refine_tolerance a number >= 0")
        if not (is_integer(self.jitter_copies) and self.jitter_copies >= 1):
            raise ZoomConfigError(f"jitter_copies must be an integer >= 1, got "
                                  f"{self.jitter_copies!r}")
        self.features.validate()
        if self.augment is not None:
            self.augment.validate()
        for stage in self.stages:
            if stage.features is not None:
                stage.features.validate()
            if stage.hog is not None:
                stage.hog.validate(stage.size)

    def _validate_kinds(self) -> None:
        """Raise :class:`ZoomConfigError` unless every part is of its configuration class."""
        for i, stage in enumerate(self.stages):
            if not isinstance(stage, StageConfig):
                raise ZoomConfigError(f"stage {i} must be a StageConfig, got {stage!r}")
            if not isinstance(stage.features, FeatureConfig | None):
                raise ZoomConfigError(f"stage {i}: features must be a FeatureConfig or None")
            if not isinstance(stage.hog, HogConfig | None):
                raise ZoomConfigError(f"stage {i}: hog must be a HogConfig or None")
        if not isinstance(self.features, FeatureConfig):
            raise ZoomConfigError(f"features must be a FeatureConfig, got {self.features!r}")
        if not isinstance(self.augment, AugmentConfig | None):
            raise ZoomConfigError(f"augment must be an AugmentConfig or None, got "
                                  f"{self.augment!r}")


def _finite(value) -> bool:
    """Whether ``value`` is a finite real number (not a bool)."""
    return is_real(value) and bool(np.isfinite(value))


def paper_config() -> ZoomConfig:
    """The paper's cascade: 36 single-scale Gabor features per stage, placement-only
    augmentation to 1000 images (as before the measured deviations of the default)."""
    return ZoomConfig(stages=_paper_stages(), features=FeatureConfig(),
                      augment=AugmentConfig(target_images=1000, rotation_deg=0.0))
