"""Seeded data sets of rendered hands, optionally only those showing given fingertips."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from tqdm import tqdm

from sensorimotor.hand.camera import Camera
from sensorimotor.hand.errors import ParameterValueError
from sensorimotor.hand.postures import (
    ParamRanges,
    as_generator,
    check_count,
    check_fingers,
    sample_params,
)
from sensorimotor.hand.render import HandRenderer, RenderedBatch


def render_dataset(n: int, seed: int | np.random.Generator | None = 0, *,
                   ranges: ParamRanges | None = None, camera: Camera | None = None,
                   supersample: int = 1, require_visible: Sequence[int] = (),
                   placement: bool = True, progress: bool = False,
                   max_tries: int = 50) -> RenderedBatch:
    """Render ``n`` hands with parameters drawn uniformly from ``ranges``.

    Parameters
    ----------
    n : number of images.
    seed : seed or generator; the same seed gives the same images.
    ranges, camera, supersample : as in :class:`ParamRanges`, :class:`HandRenderer`.
    require_visible : finger indices (0 = thumb .. 4 = little) that must be visible;
        other draws are rejected (e.g. ``(1,)`` for the index fingertip). Other
        indices (also negative ones) raise :class:`ParameterValueError`.
    placement : draw a random image placement (scale, shift) too.
    progress : show a progress bar on stderr.
    max_tries : give up after drawing ``max_tries * n`` candidates.

    Returns
    -------
    RenderedBatch with ``n`` images.
    """
    n = check_count(n)
    rng = as_generator(seed)
    need = check_fingers(require_visible)
    parts: list[RenderedBatch] = []
    have, tried = 0, 0
    with HandRenderer(camera, supersample=supersample) as renderer, \
            tqdm(total=n, disable=not progress, desc="render hands", leave=False) as bar:
        while have < n:
            if tried > max_tries * max(n, 1):
                raise ParameterValueError(
                    f"only {have} of {tried} draws showed fingertips {need.tolist()}; "
                    "widen the ranges or require fewer fingertips")
            batch = renderer.render_batch(sample_params(n - have, rng, ranges,
                                                        placement=placement))
            tried += n - have
            keep = batch.visible[:, need].all(axis=1) if need.size else np.ones(
                len(batch.images), dtype=bool)
            parts.append(_select(batch, keep))
            have += int(keep.sum())
            bar.update(int(keep.sum()))
    return _concat(parts, renderer.camera) if parts else _concat([], renderer.camera)


def _select(batch: RenderedBatch, keep: np.ndarray) -> RenderedBatch:
    return RenderedBatch(batch.images[keep], batch.tips[keep], batch.visible[keep],
                         batch.params[keep])


def _concat(parts: list[RenderedBatch], camera: Camera) -> RenderedBatch:
    if not parts:
        return RenderedBatch(np.empty((0, camera.height, camera.width), np.uint8),
                             np.empty((0, 5, 2)), np.empty((0, 5), bool), np.empty((0, 8)))
    return RenderedBatch(*(np.concatenate([getattr(p, k) for p in parts])
                           for k in ("images", "tips", "visible", "params")))
