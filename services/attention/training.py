"""Training the attention service's zoom cascade: all five fingertips of rendered hands.

The hands are rendered like the simulator's hand camera (80 x 80, neutral placement,
postures drawn from the hand model's box); the cascade (paper sec. 4: 80, 40, 20 px
stages) learns each fingertip where it is visible, with placement augmentation. Saved
without pickles: the configuration and shapes as JSON, each stage's LLM as an ``.npz``
(:func:`sensorimotor.llm.io.save_model`).
"""

from __future__ import annotations

import json
from dataclasses import asdict, replace
from pathlib import Path

from sensorimotor.hand import render_dataset
from sensorimotor.llm.io import load_model, save_model
from sensorimotor.zoom import AugmentConfig, ZoomCascade, ZoomConfig
from sensorimotor_services.attention.settings import AttentionSettings

CASCADE_FILE = "cascade.json"


def train(settings: AttentionSettings) -> ZoomCascade:
    data = render_dataset(settings.train_images, settings.seed, placement=False)
    config = replace(ZoomConfig(), augment=AugmentConfig(target_images=settings.augment_to)
                     if settings.augment_to else None)
    return ZoomCascade(config, random_state=settings.seed).fit(data.images, data.tips,
                                                               mask=data.visible)


def save(cascade: ZoomCascade, folder: Path) -> None:
    """Write ``cascade.json`` and ``stage<k>_<j>.npz`` (stage k, landmark j) into ``folder``."""
    shape = [len(r) for r in cascade.regressors_]
    for k, stage in enumerate(cascade.regressors_):
        for j, regressor in enumerate(stage):
            save_model(regressor, folder / f"stage{k}_{j}.npz")
    (folder / CASCADE_FILE).write_text(json.dumps({
        "config": asdict(cascade.config), "random_state": cascade.random_state,
        "image_shape": list(cascade.image_shape_), "n_landmarks": cascade.n_landmarks_,
        "single": bool(cascade._single), "uint8_input": bool(cascade.uint8_input_),
        "foreground_level": cascade.foreground_level_,
        "foreground_range": list(cascade.foreground_range_), "regressors": shape}, indent=1))


def load(folder: Path) -> ZoomCascade:
    """Read what :func:`save` wrote."""
    state = json.loads((folder / CASCADE_FILE).read_text())
    # every field, nested ones from their dicts (ZoomConfig rebuilds them): a loaded cascade
    # recalls as the saved one did (refinement, per-stage features and HOG included)
    config = ZoomConfig(**state["config"])
    cascade = ZoomCascade(config, random_state=state["random_state"])
    cascade.image_shape_ = tuple(state["image_shape"])
    cascade.n_landmarks_ = int(state["n_landmarks"])
    cascade._single = bool(state["single"])
    cascade.uint8_input_ = bool(state.get("uint8_input", True))  # rendered hands are uint8
    cascade.foreground_level_ = float(state["foreground_level"])
    cascade.foreground_range_ = tuple(float(v) for v in state["foreground_range"])
    cascade.regressors_ = [[load_model(folder / f"stage{k}_{j}.npz") for j in range(n)]
                           for k, n in enumerate(state["regressors"])]
    return cascade
