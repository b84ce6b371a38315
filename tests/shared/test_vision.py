"""Tests of the Gabor-jet vision pipeline (sensorimotor.vision)."""

from __future__ import annotations

import copy
import json
from dataclasses import replace

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sensorimotor.llm import LLMClassifier
from sensorimotor.vision import GaborBank, GaborBankConfig, lattice_points, orientation_invariant
from sensorimotor.vision.errors import (
    ClassifierNotTrainedError,
    GaborConfigError,
    ImageFormatError,
    ImageScaleError,
    PipelineConfigError,
    PipelineFileError,
    PointsShapeError,
    VisionError,
)
from sensorimotor.vision.features import JetFeatureConfig, blob_features, feature_length
from sensorimotor.vision.gabor import _patches, ring_invariant, ring_points
from sensorimotor.vision.pipeline import PipelineConfig, RecognitionPipeline
from sensorimotor.vision.preprocess import check_255_scale, laplacian, log_intensity, preprocess
from sensorimotor.vision.segmentation import SegmentationConfig, find_blobs, foreground_mask

FULL_RES = GaborBankConfig(wavelengths=(4.0, 8.0), n_orientations=4, pyramid_wavelength=0)


def textured(seed: int = 0, shape=(64, 80)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur(rng.uniform(0, 255, shape).astype(np.float32), (0, 0), 2.0)


# ---------------------------------------------------------------- Gabor jets
def test_jet_equals_opencv_filtering_at_the_points():
    img = textured()
    bank = GaborBank(FULL_RES)
    pts = np.array([[40, 30], [3, 2], [79, 63], [20.4, 50.6]])
    jets = bank.jet(img, pts, mode="complex")
    for f, k in enumerate(bank.kernels()):
        even = cv2.filter2D(img, cv2.CV_64F, k.real, borderType=cv2.BORDER_CONSTANT)
        odd = cv2.filter2D(img, cv2.CV_64F, k.imag, borderType=cv2.BORDER_CONSTANT)
        for i, (x, y) in enumerate(np.rint(pts).astype(int)):
            assert jets[i, f] == pytest.approx(even[y, x] + 1j * odd[y, x], rel=1e-4, abs=1e-2)


def test_jet_is_vectorised_over_points_and_modes_agree():
    img = textured(1)
    bank = GaborBank()
    pts = np.random.default_rng(0).uniform(0, 60, (25, 2))
    batch = bank.jet(img, pts)
    single = np.vstack([bank.jet(img, pt) for pt in pts])
    assert batch.shape == (25, bank.n_filters)
    tol = 1e-6 * np.abs(batch).max()  # float32 arithmetic
    assert np.allclose(batch, single, rtol=1e-5, atol=tol)
    cplx = bank.jet(img, pts, mode="complex")
    real = bank.jet(img, pts, mode="real")
    assert np.allclose(np.abs(cplx), batch, rtol=1e-5, atol=tol)
    assert np.allclose(real[:, : bank.n_filters], cplx.real, rtol=1e-5, atol=tol)


def test_patches_from_the_window_view_equal_the_clipped_index():
    """Patches inside the padded image come from a sliding-window view, the others
    (beyond its edge) from clipped indices: both are the clipped per-pixel index."""
    rng = np.random.default_rng(3)
    pimg = rng.random((50, 70)).astype(np.float32)
    for half in (1, 6, 17):
        off = np.arange(-half, half + 1)
        inside = np.c_[rng.integers(half, 50 - half, 40), rng.integers(half, 70 - half, 40)]
        edge = np.c_[rng.integers(-5, 55, 40), rng.integers(-5, 75, 40)]
        for row, col in (inside.T, edge.T):
            rr = np.clip(row[:, None] + off, 0, 49)
            cc = np.clip(col[:, None] + off, 0, 69)
            np.testing.assert_array_equal(_patches(pimg, row, col, half),
                                          pimg[rr[:, :, None], cc[:, None, :]])


def test_flat_image_gives_zero_jets():
    bank = GaborBank()
    jets = bank.jet(np.full((80, 80), 120.0), [[40, 40]], border="reflect")
    assert np.abs(jets).max() < 1e-3 * 120


def test_per_call_scale_matches_a_magnified_image():
    img = textured(2, (60, 60))
    big = cv2.resize(img, (120, 120), interpolation=cv2.INTER_CUBIC)
    bank = GaborBank(GaborBankConfig(wavelengths=(6.0, 10.0), n_orientations=4,
                                     pyramid_wavelength=0))
    small_jet = bank.jet(img, [[30, 30]], border="reflect")
    big_jet = bank.jet(big, [[60.5, 60.5]], scale=2.0, border="reflect")
    # a kernel twice as large on an image twice as large: same response up to 2x (L2 norm)
    assert np.allclose(big_jet / 2.0, small_jet, rtol=0.15, atol=0.05 * small_jet.max())


def test_pyramid_evaluation_stays_close_to_full_resolution():
    img = textured(3, (96, 96))
    coarse = GaborBankConfig(wavelengths=(16.0, 24.0), n_orientations=4)
    full = GaborBankConfig(wavelengths=(16.0, 24.0), n_orientations=4, pyramid_wavelength=0)
    pts = [[48, 48], [40, 52]]
    a = GaborBank(coarse).jet(img, pts, border="reflect")
    b = GaborBank(full).jet(img, pts, border="reflect")
    assert np.linalg.norm(a - b) < 0.15 * np.linalg.norm(b)


def test_rotation_invariant_descriptors_for_quarter_turns():
    img = np.zeros((81, 81), np.float32)
    cv2.rectangle(img, (30, 36), (58, 44), 200, -1)
    cv2.circle(img, (34, 40), 7, 255, -1)
    turned = np.ascontiguousarray(np.rot90(img))
    bank = GaborBank(GaborBankConfig(wavelengths=(6.0,), n_orientations=8, pyramid_wavelength=0))
    centre = np.array([40.0, 40.0])
    a = orientation_invariant(bank.jet(img, centre), 8)
    b = orientation_invariant(bank.jet(turned, centre), 8)
    assert np.allclose(a, b, rtol=1e-3, atol=1e-3)
    ra = ring_invariant(bank.jet(img, ring_points(centre, 8.0, 16)), 8)
    rb = ring_invariant(bank.jet(turned, ring_points(centre, 8.0, 16)), 8)
    assert np.linalg.norm(ra - rb) < 0.02 * np.linalg.norm(ra)
    # and the descriptor is not trivially constant
    other = ring_invariant(bank.jet(textured(4, (81, 81)), ring_points(centre, 8.0, 16)), 8)
    assert np.linalg.norm(ra - other) > 0.2 * np.linalg.norm(ra)


@pytest.mark.parametrize("mode", ["magnitude", "complex", "real"])
def test_points_far_outside_the_image_see_only_the_zero_border(mode):
    """A point beyond the padding was clamped onto its edge, where the largest kernel
    still covered the image's last row or column: 1e6 px away it answered like a point
    beside the image (up to 16 for a 0..255 image)."""
    img = textured(5)  # 64 x 80
    for config in (GaborBankConfig(), FULL_RES):
        bank = GaborBank(config)
        far = [[1e6, 30.0], [30.0, -1e6], [-1e6, 1e6], [1e20, -1e20], [-60.0, 30.0], [40.0, 130]]
        assert np.all(bank.jet(img, far, mode=mode) == 0)
    # at full resolution every point, near or far, sees what it sees on a zero canvas
    bank = GaborBank(FULL_RES)
    canvas = np.zeros((64 + 200, 80 + 200), np.float32)
    canvas[100:164, 100:180] = img
    pts = np.c_[np.linspace(-60, 140, 41), np.linspace(-50, 115, 41)]
    np.testing.assert_allclose(bank.jet(img, pts, mode=mode),
                               bank.jet(canvas, pts + 100, mode=mode), rtol=1e-5, atol=1e-4)


def test_huge_points_with_the_mirrored_border_stay_on_their_side():
    """x = 1e20 overflowed the cast to int and was treated as a point far to the left."""
    img = textured(6)
    bank = GaborBank()
    for huge, far in ((1e20, 1e6), (-1e20, -1e6)):
        np.testing.assert_array_equal(bank.jet(img, [[huge, 30.0]], border="reflect"),
                                      bank.jet(img, [[far, 30.0]], border="reflect"))
    assert not np.array_equal(bank.jet(img, [[1e6, 30.0]], border="reflect"),
                              bank.jet(img, [[-1e6, 30.0]], border="reflect"))


def test_pyramid_responses_are_a_little_low_and_on_the_coarse_grid():
    """What GaborBankConfig.pyramid_wavelength documents (it once claimed that the
    pyramid matched full-resolution filtering): on a grating of the wavelet's own
    wavelength the magnitude is 0.92-0.98 of full resolution, and a point is rounded to
    the level-L grid, so points 1 px apart share a coarse response."""
    xx = np.mgrid[0:128, 0:128][1]
    for lam, ratio in ((16.0, 0.935), (24.0, 0.968), (32.0, 0.923)):
        img = 100 + 50 * np.cos(2 * np.pi * xx / lam)
        pts = [[64, 64], [65, 64]]
        pyr = GaborBank(GaborBankConfig(wavelengths=(lam,))).jet(img, pts, mode="complex")[:, 0]
        full = GaborBank(GaborBankConfig(wavelengths=(lam,), pyramid_wavelength=0)).jet(
            img, pts, mode="complex")[:, 0]
        np.testing.assert_allclose(np.abs(pyr) / np.abs(full), ratio, atol=0.005)
        assert pyr[0] == pyr[1] and abs(np.angle(full[1]) - np.angle(full[0])) > 0.15


@settings(max_examples=20, deadline=None)
@given(x=st.floats(0, 79), y=st.floats(0, 59), k=st.integers(1, 4))
def test_lattice_points_are_centred(x, y, k):
    pts = lattice_points([x, y], (k, k + 1), 5.0)
    assert pts.shape == (k * (k + 1), 2)
    assert np.allclose(pts.mean(axis=0), [x, y])


def test_gabor_errors():
    bank = GaborBank()
    with pytest.raises(PointsShapeError):
        bank.jet(np.zeros((10, 10)), np.zeros((3, 3)))
    with pytest.raises(PointsShapeError):
        bank.jet(np.zeros((10, 10)), [[np.nan, 1.0]])
    for points in ([[1 + 2j, 1.0]], [["1", "2"]]):  # were truncated / parsed
        with pytest.raises(PointsShapeError, match="real"):
            bank.jet(np.zeros((10, 10)), points)
    with pytest.raises(ImageFormatError):
        bank.jet(np.zeros((2, 3, 4, 5)), [[1, 1]])
    with pytest.raises(GaborConfigError):
        bank.jet(np.zeros((10, 10)), [[1, 1]], scale=0.0)
    with pytest.raises(GaborConfigError):
        GaborBank(GaborBankConfig(wavelengths=()))
    with pytest.raises(GaborConfigError):
        bank.jet(np.zeros((10, 10)), [[1, 1]], mode="phase")


@pytest.mark.parametrize("config, match", [
    (dict(wavelengths=(np.inf,)), "finite"), (dict(wavelengths=4.0), "list of numbers"),
    (dict(n_orientations=2.5), "integer"), (dict(n_orientations="4"), "integer"),
    (dict(support=np.inf), "finite"), (dict(pyramid_wavelength=np.nan), "pyramid_wavelength"),
])
def test_bank_configurations_are_checked(config, match):
    with pytest.raises(GaborConfigError, match=match):
        GaborBank(GaborBankConfig(**config))


def test_jets_are_finite_or_refused():
    img = np.random.default_rng(0).random((64, 64))
    # a list of wavelengths (JSON) works: it once failed unhashable in the kernel cache
    assert GaborBank(GaborBankConfig(wavelengths=[4.0, 8.0])).jet(img, [[32, 32]]).shape == (1, 8)
    for rgb in (img[..., None].repeat(3, axis=2), (img * 100).astype(np.int64)[..., None]
                .repeat(3, axis=2), img[..., None].repeat(3, axis=2) > 0.5):
        jet = GaborBank().jet(rgb, [[32, 32]])  # RGB of any numeric dtype
        assert np.isfinite(jet).all()
    with pytest.raises(GaborConfigError, match="no usable wavelet"):
        GaborBank(GaborBankConfig(wavelengths=(0.1,), pyramid_wavelength=0)).jet(img, [[3, 3]])
    with pytest.raises(GaborConfigError, match="at least 1e-6"):
        GaborBank().jet(img, [[3, 3]], scale=1e-7)
    with pytest.raises(GaborConfigError, match="kernel"):
        GaborBank(GaborBankConfig(pyramid_wavelength=0)).jet(img, [[3, 3]], scale=100)
    for bad in (img * 1e40, np.where(img > 0.5, np.nan, img)):
        with pytest.raises(ImageFormatError, match="finite"):
            GaborBank().jet(bad, [[3, 3]])
    with pytest.raises(ImageFormatError, match="numbers"):
        GaborBank().jet(np.full((8, 8), "a"), [[3, 3]])
    with pytest.raises(GaborConfigError, match="border"):
        GaborBank().jet(img, [[3, 3]], border="nonsense")


def test_no_points_give_no_jets():
    bank = GaborBank()
    assert bank.jet(np.zeros((16, 16)), np.zeros((0, 2))).shape == (0, bank.n_filters)
    assert bank.jet(np.zeros((16, 16)), np.zeros((0, 2)), mode="real").shape == (
        0, 2 * bank.n_filters)


def test_lattice_and_invariant_arguments_are_checked():
    with pytest.raises(GaborConfigError, match="shape"):
        lattice_points([[5, 5]], shape=3)
    with pytest.raises(GaborConfigError, match="shape"):
        lattice_points([[5, 5]], shape=(2.5, 3))
    with pytest.raises(GaborConfigError, match="spacing"):
        lattice_points([[5, 5]], spacing=np.nan)
    with pytest.raises(GaborConfigError, match="n_orientations"):
        orientation_invariant(np.ones((2, 8)), 0)
    with pytest.raises(PointsShapeError, match="jets"):
        orientation_invariant(np.ones(8), 4)


# ---------------------------------------------------------------- segmentation, preprocessing
def shapes_image(specs, shape=(120, 160), rgb=False):
    img = np.full(shape + ((3,) if rgb else ()), 8, np.uint8)
    for kind, (x, y), size, angle, colour in specs:
        draw_shape(img, kind, (x, y), size, angle, colour)
    return img


def draw_shape(img, kind, centre, size, angle, colour):
    x, y = centre
    if kind == "disc":
        cv2.circle(img, (int(x), int(y)), int(size), colour, -1)
    else:
        w, h = (2 * size, 2 * size) if kind == "square" else (3 * size, size)
        box = cv2.boxPoints(((x, y), (w, h), angle)).astype(np.int32)
        cv2.fillPoly(img, [box], colour)


def test_segmentation_finds_blobs_rois_and_intensity_centroids():
    img = shapes_image([("disc", (30, 30), 10, 0, 200), ("square", (100, 40), 8, 0, 150),
                        ("bar", (80, 95), 6, 30, 250)])
    # a dim left half of the disc pulls its intensity centroid to the right
    img[18:43, 18:30] = np.where(img[18:43, 18:30] > 100, 60, img[18:43, 18:30])
    img[0:2, 0:2] = 255  # speckle below min_area
    blobs = find_blobs(img, SegmentationConfig(min_area=10))
    assert len(blobs) == 3
    assert [b.area for b in blobs] == sorted((b.area for b in blobs), reverse=True)
    disc = min(blobs, key=lambda b: np.hypot(*(b.centroid - [30, 30])))
    assert abs(disc.centroid[0] - 30) < 0.5
    assert disc.fixation[0] > disc.centroid[0] + 1.5  # intensity-weighted
    x0, y0, x1, y1 = disc.bbox
    assert disc.roi == (x0 - 4, y0 - 4, x1 + 4, y1 + 4)
    for b in blobs:
        assert b.mask.sum() == b.area


def test_colour_segmentation_sees_dim_coloured_objects():
    img = shapes_image([("disc", (40, 40), 10, 0, (0, 0, 60))], rgb=True)
    assert not foreground_mask(img, SegmentationConfig(method="intensity")).any()
    assert foreground_mask(img, SegmentationConfig(method="colour")).sum() > 250
    with pytest.raises(ImageFormatError):
        foreground_mask(img[..., 0], SegmentationConfig(method="colour"))


def unit_square_image(noise: float = 0.05) -> np.ndarray:
    """A bright square (0.8) on a dark noisy ground, float in [0, 1]."""
    img = np.zeros((64, 64))
    img[20:40, 25:45] = 0.8
    return img + np.random.default_rng(0).uniform(0, noise, img.shape)


def test_otsu_thresholds_the_images_own_values_at_any_scale():
    """A [0, 1] image was clipped to 0..255 and cast to uint8 (all 0): no blobs."""
    img = unit_square_image()
    otsu = SegmentationConfig(method="otsu")
    expected = [(b.area, b.bbox) for b in find_blobs(np.rint(img * 255).astype(np.uint8), otsu)]
    assert len(expected) == 1 and expected[0][1] == (25, 20, 44, 39)
    for scaled in (img, img * 255, img * 1000, img.astype(np.float32)):
        assert [(b.area, b.bbox) for b in find_blobs(scaled, otsu)] == expected
    for flat in (np.zeros((30, 30)), np.zeros((30, 30), np.uint8), np.full((30, 30), 0.5)):
        assert find_blobs(flat, otsu) == []


def test_otsu_keeps_the_8_bit_levels_of_uint8_frames():
    """uint8 frames (and whole-number float ones) are thresholded as they are."""
    rng = np.random.default_rng(1)
    img = cv2.GaussianBlur(rng.integers(0, 256, (60, 70)).astype(np.uint8), (0, 0), 3)
    img[10:30, 10:30] //= 2
    _, ref = cv2.threshold(img, 0, 1, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    cfg = SegmentationConfig(method="otsu", open_px=0)
    for frame in (img, img.astype(np.float32), np.repeat(img[..., None], 3, axis=2)):
        np.testing.assert_array_equal(foreground_mask(frame, cfg), ref.astype(bool))


def test_fixed_thresholds_refuse_a_frame_that_looks_like_a_0_to_1_image():
    """The grey-level thresholds silently found nothing in a [0, 1] image."""
    img = unit_square_image()
    rgb = np.repeat(img[..., None], 3, axis=2)
    for frame, method in ((img, "intensity"), (rgb, "intensity"), (rgb, "colour")):
        with pytest.raises(ImageScaleError, match="multiply a 0..1 image by 255"):
            find_blobs(frame, SegmentationConfig(method=method))
        assert len(find_blobs(frame * 255, SegmentationConfig(method=method))) == 1
    # no 0..1 look: black, whole numbers, uint8 frames darker than 2 grey levels
    for frame in (np.zeros((30, 30)), np.zeros((30, 30, 3)), (img > 0.5).astype(float),
                  (img > 0.5).astype(np.uint8), np.full((30, 30), 1.0)):
        assert find_blobs(frame) == []
    with pytest.raises(ImageScaleError, match="max 0.85"):
        check_255_scale(img.astype(np.float32))
    assert issubclass(ImageScaleError, ImageFormatError)


def test_preprocessing():
    ramp = np.linspace(0, 255, 256, dtype=np.float32)[None, :]
    out = log_intensity(ramp)
    assert out[0, 0] == pytest.approx(0) and out[0, -1] == pytest.approx(255)
    assert np.all(np.diff(out[0]) > 0) and out[0, 20] > ramp[0, 20]  # stretches dark values
    assert np.abs(laplacian(np.full((20, 20), 77.0))).max() == 0
    assert preprocess(np.zeros((5, 5, 3), np.uint8), log=True, use_laplacian=True).shape == (5, 5)


def test_features_have_the_documented_length_and_isolate_blobs():
    img = shapes_image([("disc", (30, 60), 9, 0, 200), ("bar", (52, 60), 6, 90, 220)])
    blobs = find_blobs(img)
    cfg = JetFeatureConfig(rings=(5.0,))
    feats = blob_features(img.astype(np.float32), blobs, cfg)
    assert feats.shape == (2, feature_length(cfg, colour=False))
    alone = shapes_image([("disc", (30, 60), 9, 0, 200)])
    alone_feats = blob_features(alone.astype(np.float32), find_blobs(alone), cfg)
    disc = int(np.argmin([abs(b.centroid[0] - 30) for b in blobs]))
    assert np.allclose(feats[disc], alone_feats[0], atol=1e-6)  # the neighbour is masked out
    assert blob_features(img.astype(np.float32), [], cfg).shape == (0, feats.shape[1])


# ---------------------------------------------------------------- the pipeline
def random_scene(rng, kinds=("disc", "square", "bar")):
    """Up to three non-overlapping shapes at random angles, sizes and intensities."""
    centres = [(30, 35), (80, 80), (130, 35)]
    labels = rng.choice(kinds, 3)
    specs = [(k, c, rng.uniform(7, 10), rng.uniform(0, 180), int(rng.integers(120, 255)))
             for k, c in zip(labels, centres, strict=True)]
    img = shapes_image(specs)
    masks = []
    for spec in specs:
        m = np.zeros(img.shape, np.uint8)
        draw_shape(m, spec[0], spec[1], spec[2], spec[3], 1)
        masks.append(m.astype(bool))
    return img, list(zip(masks, labels, strict=True))


def test_pipeline_learns_shapes_and_detects_them(tmp_path):
    rng = np.random.default_rng(0)
    train = [random_scene(rng) for _ in range(12)]
    test = [random_scene(rng) for _ in range(8)]
    clf = LLMClassifier(n_nodes=6, beta_train=2.0, ridge=1.0)
    pipe = RecognitionPipeline(PipelineConfig(use_colour=False), clf)
    with pytest.raises(ClassifierNotTrainedError):
        pipe.detect(test[0][0])
    pipe.fit([im for im, _ in train], [ann for _, ann in train])
    hits = []
    for img, ann in test:
        dets = pipe.detect(img)
        assert len(dets) == 3
        for det in dets:
            x, y = det.fixation
            truth = [lab for m, lab in ann if m[int(round(y)), int(round(x))]]
            hits.append(truth == [det.class_name])
            assert 0.0 <= det.confidence <= 1.0
    assert np.mean(hits) >= 0.9
    pipe.save(tmp_path / "pipe")
    back = RecognitionPipeline.load(tmp_path / "pipe")
    assert back.detect(test[0][0]) == pipe.detect(test[0][0])
    assert pipe.detect(np.zeros((50, 50), np.uint8)) == []
    with pytest.raises(ImageFormatError):
        pipe.detect(np.zeros((4, 4, 2)))


def pipeline_on_random_features(use_colour: bool, colour_features: bool) -> RecognitionPipeline:
    """A pipeline whose classifier saw random features of a grey or an RGB frame's width."""
    pipe = RecognitionPipeline(PipelineConfig(use_colour=use_colour),
                               LLMClassifier(n_nodes=2, beta_train=2.0, ridge=1.0))
    feat = replace(pipe.config.features, colour=colour_features)
    width = feature_length(feat, colour=colour_features)
    X = np.random.default_rng(0).normal(size=(12, width))
    return pipe.fit_features(X, ["a"] * 6 + ["b"] * 6)


def test_pipeline_says_which_kind_of_frame_it_was_trained_on():
    """A grey frame for a pipeline trained on colour failed with "X has 597 columns but
    the network expects 600"."""
    grey = shapes_image([("disc", (40, 40), 10, 0, 200)])
    rgb = shapes_image([("disc", (40, 40), 10, 0, (200, 40, 40))], rgb=True)
    on_rgb = pipeline_on_random_features(use_colour=True, colour_features=True)
    assert len(on_rgb.detect(rgb)) == 1
    for frame in (grey, np.zeros((30, 30), np.uint8)):  # with or without blobs
        with pytest.raises(ImageFormatError, match=r"trained on RGB frames \(H, W, 3\)"):
            on_rgb.detect(frame)
    on_grey = pipeline_on_random_features(use_colour=True, colour_features=False)
    assert len(on_grey.detect(grey)) == 1
    with pytest.raises(ImageFormatError, match=r"trained on grey frames \(H, W\)"):
        on_grey.detect(rgb)
    # without colour every frame is grey to the pipeline
    no_colour = pipeline_on_random_features(use_colour=False, colour_features=False)
    assert len(no_colour.detect(grey)) == len(no_colour.detect(rgb)) == 1


def test_training_frames_of_both_kinds_are_refused_when_colour_is_used():
    """Grey and RGB training frames gave features of two lengths: numpy's vstack error."""
    grey = shapes_image([("disc", (40, 40), 10, 0, 200)])
    rgb = shapes_image([("disc", (40, 40), 10, 0, (200, 40, 40))], rgb=True)
    ann = [(grey > 100, "disc")]
    with pytest.raises(ImageFormatError, match="mix grey"):
        RecognitionPipeline(PipelineConfig(use_colour=True)).fit([grey, rgb], [ann, ann])


def test_pipeline_refuses_a_frame_that_looks_like_a_0_to_1_image():
    """Even with Otsu (which finds the blob) the jets' log norm and the classifier
    assume 0..255 intensities."""
    img = unit_square_image()
    pipe = pipeline_on_random_features(use_colour=False, colour_features=False)
    pipe = RecognitionPipeline(replace(pipe.config, segmentation=SegmentationConfig(
        method="otsu")), pipe.classifier).fit_features(
        np.random.default_rng(0).normal(size=(12, pipe.classifier.n_features_in_)),
        ["a"] * 6 + ["b"] * 6)
    assert len(pipe.detect(img * 255)) == 1
    for frame in (img, np.repeat(img[..., None], 3, axis=2)):
        with pytest.raises(ImageScaleError, match="0..255"):
            pipe.detect(frame)
    assert pipe.detect(np.zeros((40, 40))) == []


def saved_pipeline(directory) -> dict:
    """Save a small trained pipeline to ``directory``; returns its config dict."""
    pipeline_on_random_features(use_colour=False, colour_features=False).save(directory)
    return PipelineConfig(use_colour=False).to_dict()


def _with(d: dict, path: str, value) -> dict:
    """Copy of the nested dict ``d`` with ``path`` ("a.b") set to ``value`` (or deleted)."""
    out = copy.deepcopy(d)
    *parents, key = path.split(".")
    node = out
    for p in parents:
        node = node[p]
    if value is _DELETE:
        del node[key]
    else:
        node[key] = value
    return out


_DELETE = object()
DAMAGED_CONFIGS = [  # (the file's text, or (field, value) changed in a good config), message
    pytest.param("{", "not valid JSON", id="not JSON"),
    pytest.param("[1, 2]", "the configuration must be an object, got a list", id="not an object"),
    pytest.param(("use_colour", _DELETE), "the configuration lacks the field(s) 'use_colour'",
                 id="missing key"),
    pytest.param(("laplacian", "no"), "laplacian must be true or false, got 'no'", id="flag"),
    pytest.param(("segmentation.thresh", 3), "unknown field(s) 'thresh'", id="unknown field"),
    pytest.param(("features", None), "features must be an object, got null", id="null"),
    pytest.param(("features.bank", _DELETE), "'bank'", id="bank missing"),
    pytest.param(("features.lattice", 3), "features.lattice", id="lattice not a list"),
    pytest.param(("features.rings", ["5"]), "features.rings", id="rings of strings"),
    pytest.param(("segmentation.threshold", "30"), "segmentation.threshold must be a number",
                 id="threshold a string"),
    pytest.param(("segmentation.method", "edges"), "method must be one of", id="bad method"),
    pytest.param(("features.bank.wavelengths", [-4.0]), "finite and positive",
                 id="bad wavelength"),
    pytest.param(("features.lattice", [0, 1]), "shape", id="bad lattice"),
    pytest.param(("segmentation.min_area", 2.5), "segmentation.min_area must be an integer",
                 id="integer field of a float"),
    pytest.param(("use_colour", 1), "use_colour must be true or false, got 1", id="flag of 1"),
]


@pytest.mark.parametrize("damage, match", DAMAGED_CONFIGS)
def test_load_names_the_damaged_config_file_and_the_fault(tmp_path, damage, match):
    """A damaged config.json leaked KeyError, TypeError or JSONDecodeError."""
    good = saved_pipeline(tmp_path)
    bad = damage if isinstance(damage, str) else _with(good, *damage)
    (tmp_path / "config.json").write_text(bad if isinstance(bad, str) else json.dumps(bad))
    with pytest.raises(PipelineFileError, match="config.json") as info:
        RecognitionPipeline.load(tmp_path)
    assert match in str(info.value)
    assert isinstance(info.value, VisionError)
    if not isinstance(bad, str):  # the dict itself: PipelineConfigError naming the field
        with pytest.raises(PipelineConfigError) as direct:
            PipelineConfig.from_dict(bad)
        assert match in str(direct.value)


def test_load_names_a_missing_or_unreadable_config_file(tmp_path):
    with pytest.raises(PipelineFileError, match=r"cannot read .*nowhere.*config.json"):
        RecognitionPipeline.load(tmp_path / "nowhere")
    saved_pipeline(tmp_path)
    (tmp_path / "config.json").write_bytes(b"\xff\xfe{}")
    with pytest.raises(PipelineFileError, match="not UTF-8"):
        RecognitionPipeline.load(tmp_path)


def test_configurations_round_trip_through_json(tmp_path):
    for config in (PipelineConfig(), PipelineConfig(
            segmentation=SegmentationConfig(method="otsu", threshold=12, open_px=0),
            features=JetFeatureConfig(lattice=(2, 3), rings=(4.0,)), use_colour=False,
            log_transform=True)):
        assert PipelineConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config
        assert PipelineConfig.from_dict(config.to_dict()) == config  # tuples, not lists
    # fields missing below the top level take their defaults, as before
    partial = _with(PipelineConfig().to_dict(), "segmentation", {"min_area": 10})
    assert PipelineConfig.from_dict(partial).segmentation == SegmentationConfig(min_area=10)
    good = saved_pipeline(tmp_path)
    assert RecognitionPipeline.load(tmp_path).config == PipelineConfig.from_dict(good)


# ---------------------------------------------------------------- Fisher-optimised masks
def test_fisher_criterion_matches_the_direct_formula_and_rewards_separation():
    from sensorimotor.vision.optimize import fisher_criterion

    rng = np.random.default_rng(0)
    X = rng.normal(size=(120, 30))
    y = np.repeat(np.arange(6), 20)
    Z = (X - X.mean(0)) / X.std(0)
    means = np.stack([Z[y == c].mean(0) for c in range(6)])
    W = Z - means[y]
    Sw = W.T @ W / len(Z)
    Sb = sum((y == c).mean() * np.outer(means[c], means[c]) for c in range(6))
    direct = np.trace(np.linalg.solve(Sw + 0.5 * np.eye(30), Sb)) / 5
    assert fisher_criterion(X, y, 0.5) == pytest.approx(direct, rel=1e-9)
    X2 = X.copy()
    X2[:, 0] += 2.0 * y
    assert fisher_criterion(X2, y) > 2 * fisher_criterion(X, y)


def test_optimise_bank_refuses_a_bad_seed():
    from sensorimotor.vision.optimize import optimise_bank

    with pytest.raises(GaborConfigError, match="random_state"):
        optimise_bank(lambda bank: np.zeros((4, 2)), np.array([0, 0, 1, 1]), GaborBankConfig(),
                      random_state=-1)


def test_optimise_bank_finds_the_discriminating_wavelength():
    from sensorimotor.vision.optimize import optimise_bank

    # two classes of gratings that differ only at a 12-pixel wavelength
    rng = np.random.default_rng(1)
    yy, xx = np.mgrid[0:41, 0:41]
    images, labels = [], []
    for label in (0, 1):
        for _ in range(10):
            phase = rng.uniform(0, 2 * np.pi)
            amp = 40.0 if label else 0.0
            img = 100 + amp * np.sin(2 * np.pi * xx / 12 + phase) + rng.normal(0, 5, xx.shape)
            images.append(img.astype(np.float32))
            labels.append(label)
    base = GaborBankConfig(wavelengths=(4.0,), n_orientations=2, pyramid_wavelength=0)

    def features(cfg):
        bank = GaborBank(cfg)
        return np.vstack([bank.jet(im, [[20, 20]], border="reflect") for im in images])

    res = optimise_bank(features, np.array(labels), base, n_starts=1, max_evals=25)
    assert res.criterion > 2 * res.start_criterion
    assert 5.0 < res.config.wavelengths[0] < 25.0  # the criterion plateaus from 6 to 18


def test_overlapping_single_blas_thread_contexts_hold_the_limit_and_then_restore_it():
    # Detections run on several threads; each context used to restore what it found on
    # entry, so the first one out lifted the other's limit, and the last left 1 for good.
    import threading

    from threadpoolctl import threadpool_info, threadpool_limits

    from sensorimotor.vision.pipeline import single_blas_thread

    def blas() -> set[int]:
        return {i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}

    with threadpool_limits(limits=2, user_api="blas"):
        if blas() != {2}:
            pytest.skip("this BLAS cannot run 2 threads")
        a_in, b_in, a_out = threading.Event(), threading.Event(), threading.Event()
        inside = {}

        def first():
            with single_blas_thread():
                a_in.set()
                assert b_in.wait(10)
            a_out.set()

        def second():
            assert a_in.wait(10)
            with single_blas_thread():
                b_in.set()
                assert a_out.wait(10)
                inside["second, after the first left"] = blas()

        threads = [threading.Thread(target=first), threading.Thread(target=second)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(10)
        assert inside == {"second, after the first left": {1}}
        assert blas() == {2}


# ---------------------------------------------------- behaviours a mutation review pinned
def test_lattice_points_are_rows_by_columns_in_row_major_order():
    pts = lattice_points([[10, 20], [0, 0]], (2, 3), 5.0)
    np.testing.assert_allclose(pts[:6], [[5, 17.5], [10, 17.5], [15, 17.5],
                                         [5, 22.5], [10, 22.5], [15, 22.5]])
    np.testing.assert_allclose(pts[6:], pts[:6] - [10, 20])  # then the lattice of centre 1


def test_ring_points_turn_from_plus_x_towards_plus_y():
    np.testing.assert_allclose(ring_points([10, 20], 2.0, 4), [[12, 20], [10, 22], [8, 20],
                                                               [10, 18]], atol=1e-12)


def test_invariants_refuse_jets_that_do_not_fit_the_orientations_or_the_ring():
    with pytest.raises(GaborConfigError, match="multiple of 4"):
        orientation_invariant(np.ones((2, 6)), 4)
    with pytest.raises(GaborConfigError, match="ring of 5 points"):
        ring_invariant(np.ones((5, 8)), 8)
    assert ring_invariant(np.ones((16, 8)), 8).shape == ((16 // 2 + 1) * 8,)


def test_the_kernel_size_limit_is_inclusive():
    """At most 513 px (half size MAX_KERNEL_HALF = 256): 182.8 px needs exactly 513."""
    img = np.zeros((8, 8))
    assert GaborBank(GaborBankConfig(wavelengths=(182.8,), pyramid_wavelength=0)).jet(
        img, [[3, 3]]).shape == (1, 4)
    with pytest.raises(GaborConfigError, match="515 px kernel"):
        GaborBank(GaborBankConfig(wavelengths=(183.0,), pyramid_wavelength=0)).jet(img, [[3, 3]])


def test_colour_features_are_the_blobs_mean_chromaticity():
    img = shapes_image([("disc", (40, 40), 10, 0, (200, 40, 40))], rgb=True)
    blobs = find_blobs(img)
    cfg = replace(JetFeatureConfig(), colour=True)
    feats = blob_features(preprocess(img), blobs, cfg, rgb=img)
    assert feats.shape == (1, feature_length(cfg, colour=True))
    np.testing.assert_allclose(feats[0, -3:], np.array([200, 40, 40]) / 280, rtol=1e-12)


def test_normalised_features_are_the_unit_jet_and_the_log1p_of_its_norm():
    img = shapes_image([("disc", (30, 60), 9, 0, 200), ("bar", (90, 60), 6, 30, 220)])
    blobs = find_blobs(img)
    raw = blob_features(img.astype(np.float32), blobs, JetFeatureConfig(normalize=False))
    feats = blob_features(img.astype(np.float32), blobs, JetFeatureConfig())
    norm = np.linalg.norm(raw, axis=1, keepdims=True)
    np.testing.assert_allclose(feats[:, :-1], raw / norm, rtol=1e-10)
    np.testing.assert_allclose(feats[:, -1:], np.log1p(norm), rtol=1e-10)


@pytest.mark.parametrize("cfg", [
    JetFeatureConfig(rotation_invariant=False), JetFeatureConfig(normalize=False),
    JetFeatureConfig(lattice=(2, 3), rings=(5.0, 10.0), ring_size=8),
    JetFeatureConfig(rotation_invariant=False, rings=(4.0,), colour=True)])
def test_feature_length_is_the_length_of_the_features(cfg):
    img = shapes_image([("disc", (40, 40), 10, 0, (200, 40, 40))], rgb=True)
    feats = blob_features(preprocess(img), find_blobs(img), cfg, rgb=img)
    assert feats.shape == (1, feature_length(cfg, colour=True))


def test_grey_is_the_luminance_of_rgb_not_of_bgr():
    grey = preprocess(np.array([[[255, 0, 0], [0, 0, 255]]], np.uint8))
    np.testing.assert_allclose(grey, [[0.299 * 255, 0.114 * 255]], atol=0.5)


def test_a_frame_of_values_up_to_exactly_1_is_still_a_0_to_1_frame():
    with pytest.raises(ImageScaleError):
        check_255_scale(np.array([[0.0, 0.5, 1.0]]))


def test_log_intensity_maps_negative_values_to_0():
    np.testing.assert_array_equal(log_intensity(np.array([-5.0, 0.0])), [0.0, 0.0])


def test_blobs_of_exactly_min_area_are_kept_and_rois_stay_inside_the_image():
    img = np.zeros((20, 20), np.uint8)
    img[0:5, 15:20] = 200  # a 25-pixel square in the top right corner
    kept = find_blobs(img, SegmentationConfig(min_area=25, open_px=0))
    assert [b.area for b in kept] == [25]
    assert kept[0].bbox == (15, 0, 19, 4) and kept[0].roi == (11, 0, 19, 8)
    assert find_blobs(img, SegmentationConfig(min_area=26, open_px=0)) == []


def test_a_blob_without_intensity_is_fixated_at_its_centroid():
    mask = np.zeros((20, 20), bool)
    mask[4:9, 6:12] = True
    blob, = find_blobs(np.zeros((20, 20)), SegmentationConfig(min_area=1), mask=mask,
                       grey=np.zeros((20, 20)))
    np.testing.assert_allclose(blob.fixation, [8.5, 6.0])
    np.testing.assert_allclose(blob.fixation, blob.centroid)


def test_a_blob_overlapping_no_annotated_mask_is_not_matched():
    from sensorimotor.vision.pipeline import match_blobs

    img = shapes_image([("square", (30, 30), 8, 0, 200), ("disc", (100, 60), 6, 0, 200)])
    blobs = find_blobs(img)  # the square first (larger)
    disc = np.zeros(img.shape, bool)
    disc[50:70, 90:110] = True
    assert match_blobs(blobs, [disc]) == [-1, 0]
    assert match_blobs(blobs, []) == [-1, -1]


def test_a_constant_feature_adds_nothing_to_the_fisher_criterion_and_one_class_is_refused():
    from sensorimotor.vision.optimize import fisher_criterion

    rng = np.random.default_rng(2)
    X = rng.normal(size=(60, 5))
    y = np.repeat(np.arange(3), 20)
    X[:, 0] += y
    with_constant = np.c_[X, np.full(60, 7.0)]
    assert fisher_criterion(with_constant, y) == pytest.approx(fisher_criterion(X, y), rel=1e-12)
    with pytest.raises(GaborConfigError, match=">= 2 classes"):
        fisher_criterion(X, np.zeros(60))


def test_a_single_start_searches_from_the_base_bank_only():
    """n_starts=1: one Nelder-Mead run from the given bank, so the seed changes nothing."""
    from sensorimotor.vision.optimize import optimise_bank

    rng = np.random.default_rng(3)
    y = np.repeat([0, 1], 10)
    noise = rng.normal(size=(20, 3))

    def features(cfg):  # a toy criterion peaked at wavelength 10, gamma 1
        sep = np.exp(-np.log(cfg.wavelengths[0] / 10) ** 2 - np.log(cfg.gamma) ** 2)
        return noise + sep * y[:, None]

    base = GaborBankConfig(wavelengths=(4.0,), n_orientations=2)
    runs = [optimise_bank(features, y, base, n_starts=1, max_evals=15, random_state=seed)
            for seed in (0, 1)]
    assert [j for j, _ in runs[0].history] == [j for j, _ in runs[1].history]
    assert runs[0].history[0][1] == base and runs[0].start_criterion == runs[0].history[0][0]


@pytest.mark.parametrize("scale", [1.0, 2.0, 0.5])
def test_blob_features_at_a_scale_are_the_jets_of_that_scale_on_the_isolated_blob(scale):
    """blob_features(scale=2) took the lattice, the rings and the mosaic windows at scale 2
    but the wavelets at scale 1 (the mosaic's jet call lost its scale): 590 off in 850."""
    img = shapes_image([("disc", (40, 50), 10, 0, 200), ("bar", (105, 46), 6, 0, 150)])
    blobs = find_blobs(img)
    # (points off the half-pixel ties: the mosaic breaks those by its own column parity)
    cfg = JetFeatureConfig(bank=FULL_RES, rotation_invariant=False, normalize=False,
                           lattice=(1, 3), rings=(6.0,), ring_size=8)
    grey = img.astype(np.float32)
    feats = blob_features(grey, blobs, cfg, scale=scale)
    bank = GaborBank(FULL_RES)
    for f, b in zip(feats, blobs, strict=True):
        lattice = lattice_points(b.fixation, cfg.lattice, cfg.spacing * scale)
        ring = ring_points(b.fixation, 6.0 * scale, 8)
        jets = bank.jet(grey * b.mask, np.vstack([lattice, ring]), scale=scale)
        ref = np.r_[jets[:3].ravel(), ring_invariant(jets[3:], FULL_RES.n_orientations)]
        np.testing.assert_allclose(f, ref, rtol=1e-4, atol=1e-3 * np.abs(ref).max())
