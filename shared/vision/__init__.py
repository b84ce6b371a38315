"""Gabor-jet vision: segmentation into blobs, fixation points, jets, LLM classification.

Paper section 3: figure-ground segmentation, one region of interest per blob, the
fixation point at the intensity centroid, optional log intensity and Laplacian, and a
jet of Gabor filters at the fixation point as the feature vector of an LLM classifier.

Frames are on the 0..255 scale of 8-bit images (any numeric dtype); where that matters
(fixed segmentation thresholds, the recognition pipeline), a float frame that looks like
a 0..1 image is refused with :class:`~sensorimotor.vision.errors.ImageScaleError`.
"""

from sensorimotor.vision.gabor import (
    GaborBank,
    GaborBankConfig,
    lattice_points,
    orientation_invariant,
)

__all__ = ["GaborBank", "GaborBankConfig", "lattice_points", "orientation_invariant"]
