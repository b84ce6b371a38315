"""The hand camera: a synthetic hand (the zoom issue's model) whose posture wanders, rendered.

The posture (open, fist, grip, roll, pitch) takes a seeded random walk inside the hand
model's sampling box, reflected at its walls; the image placement stays neutral, as the
hand-posture PSOM assumes. Each frame comes with its exact fingertips (ground truth for
evaluation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sensorimotor.hand import FINGERS, POSTURE_NAMES, HandRenderer, ParamRanges


@dataclass
class HandFrame:
    """image (H, W) uint8; params (5,); tips (5, 2) px; visible (5,) bool."""

    image: np.ndarray
    params: np.ndarray
    tips: np.ndarray
    visible: np.ndarray

    def truth(self) -> dict:
        """The ``params`` and ``fingertips`` fields of a ``hand-truth`` message."""
        return {"params": {n: float(v) for n, v in zip(POSTURE_NAMES, self.params, strict=True)},
                "fingertips": [{"finger": f, "u": float(u), "v": float(v), "visible": bool(s)}
                               for f, (u, v), s in zip(FINGERS, self.tips, self.visible,
                                                       strict=True)]}


class HandCamera:
    """Renders the wandering hand; ``step`` is the walk's step as a fraction of each range."""

    def __init__(self, seed: int = 0, step: float = 0.08, ranges: ParamRanges | None = None):
        self.rng = np.random.default_rng(seed)
        self.box = (ranges or ParamRanges()).bounds(POSTURE_NAMES)
        self.step = float(step)
        self.params = self.box[:, 0] + self.rng.random(len(self.box)) * np.ptp(self.box, axis=1)
        self.renderer = HandRenderer()

    def next(self) -> HandFrame:
        """Move the posture one step and render it."""
        span = np.ptp(self.box, axis=1)
        p = self.params + self.rng.normal(0.0, self.step, len(span)) * span
        lo, hi = self.box[:, 0], self.box[:, 1]
        p = np.where(p < lo, 2 * lo - p, p)
        p = np.where(p > hi, 2 * hi - p, p)
        self.params = np.clip(p, lo, hi)
        image, tips, visible = self.renderer.render(self.params)
        return HandFrame(image, self.params.copy(), tips, visible)

    def close(self) -> None:
        self.renderer.close()
