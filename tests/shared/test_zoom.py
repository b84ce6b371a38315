"""Tests of the neural-zooming cascade: windows, features, augmentation, fitting, errors."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from threadpoolctl import threadpool_limits

from sensorimotor.errors import InvalidInputError
from sensorimotor.zoom import (
    AugmentConfig,
    CascadeNotFittedError,
    FeatureConfig,
    ImageBatchError,
    LandmarkShapeError,
    StageConfig,
    ZoomCascade,
    ZoomConfig,
    ZoomConfigError,
    crop_windows,
    paper_config,
    window_features,
)
from sensorimotor.zoom.augment import augment, copies_for
from sensorimotor.zoom.features import _bank, as_image_batch, gabor_scale, lattice_offsets


def blob_images(n: int, rng: np.random.Generator, size: int = 80, k: int = 1):
    """Images with ``k`` Gaussian blobs of different widths; landmarks = blob centres.

    With several blobs, blob ``j`` lies in the ``j``-th vertical strip of the image.
    """
    yy, xx = np.mgrid[:size, :size]
    pts = rng.uniform(15, size - 15, (n, k, 2))
    if k > 1:
        strip = (size - 30) / k
        pts[:, :, 0] = 15 + strip * (np.arange(k) + rng.uniform(0.15, 0.85, (n, k)))
    images = np.zeros((n, size, size), np.float32)
    for j in range(k):
        sigma = 2.5 + 1.5 * j
        d2 = (xx - pts[:, j, 0, None, None]) ** 2 + (yy - pts[:, j, 1, None, None]) ** 2
        images += np.exp(-d2 / (2 * sigma**2)).astype(np.float32)
    return images, pts


@pytest.fixture(autouse=True)
def one_blas_thread():
    """Small LLM solves are ~40x slower with 2 BLAS threads on a busy 2-core machine."""
    with threadpool_limits(limits=1):
        yield


def small_config(**kw) -> ZoomConfig:
    base = ZoomConfig(augment=AugmentConfig(target_images=200, shift=4.0))
    return replace(base, **kw)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([80, 40, 20, 15]),
       st.sampled_from(["magnitude", "real"]))
def test_window_features_equal_gabor_jets_on_each_window(seed, size, mode):
    rng = np.random.default_rng(seed)
    images = rng.random((3, 60, 70)).astype(np.float32)
    centres = rng.integers(-10, 80, (3, 2))
    cfg = FeatureConfig(mode=mode)
    feats = window_features(images, centres, size, cfg)
    windows = crop_windows(images, centres, size)
    bank = _bank(cfg)
    ref = np.array([bank.jet(w, lattice_offsets(cfg, size), scale=gabor_scale(cfg, size),
                             mode=mode).ravel() for w in windows])
    assert feats.shape == (3, cfg.n_features)
    np.testing.assert_allclose(feats, ref, rtol=1e-4, atol=1e-5)


def test_default_features_are_36_gabor_wavelets_on_a_3x3_lattice():
    cfg = FeatureConfig()
    assert cfg.n_features == 36
    offs = lattice_offsets(cfg, 20)
    assert offs.shape == (9, 2)
    np.testing.assert_array_equal(np.unique(offs[:, 0]), [5, 10, 15])  # central half of 20
    assert gabor_scale(cfg, 20) == pytest.approx(0.25)


def test_crop_windows_copies_pixels_and_pads_with_zero():
    img = np.arange(100, dtype=np.float32).reshape(1, 10, 10) + 1
    w = crop_windows(img, np.array([[5, 5]]), 4)[0]
    np.testing.assert_array_equal(w, img[0, 3:7, 3:7])
    corner = crop_windows(img, np.array([[0, 0]]), 4)[0]
    assert np.all(corner[:2] == 0) and np.all(corner[:, :2] == 0)
    np.testing.assert_array_equal(corner[2:, 2:], img[0, :2, :2])


def test_crop_windows_keep_the_images_dtype():
    """As documented (the docstring said float32, but the pixels are copied as they are)."""
    img = (np.arange(100).reshape(1, 10, 10) * 2).astype(np.uint8)
    for images in (img, img.astype(np.float32), img.astype(np.float64), img.tolist()):
        windows = crop_windows(images, np.array([[5, 5]]), 4)
        assert windows.dtype == np.asarray(images).dtype
        np.testing.assert_array_equal(windows[0], img[0, 3:7, 3:7])


def test_crop_windows_checks_its_arguments():
    images = np.zeros((2, 20, 20), np.float32)
    for centres, size, error in ((np.zeros((1, 2)), 5, LandmarkShapeError),  # too few
                                 ([[1.0, np.nan], [2.0, 2.0]], 5, LandmarkShapeError),
                                 (np.zeros((2, 2)), -3, ZoomConfigError),
                                 (np.zeros((2, 2)), 2.5, ZoomConfigError)):
        with pytest.raises(error):
            crop_windows(images, centres, size)
    with pytest.raises(ImageBatchError):
        crop_windows(images[0], np.zeros((1, 2)), 5)


def test_augmentation_maps_landmarks_with_the_images():
    rng = np.random.default_rng(0)
    images, pts = blob_images(5, rng)
    cfg = AugmentConfig(target_images=20, shift=6.0, log_scale=0.1, rotation_deg=10.0)
    out, moved, mask = augment(images, pts, cfg, rng, np.ones((5, 1), bool))
    assert out.shape == (20, 80, 80) and moved.shape == (20, 1, 2) and mask.shape == (20, 1)
    np.testing.assert_array_equal(out[:5], images)
    yy, xx = np.mgrid[:80, :80]
    for img, p in zip(out, moved[:, 0], strict=True):
        w = img ** 4  # the blob's centroid, sharpened against the tails
        centroid = np.array([(w * xx).sum(), (w * yy).sum()]) / w.sum()
        assert np.linalg.norm(centroid - p) < 0.15
    assert copies_for(50, AugmentConfig(1000)) == 20 and copies_for(50, None) == 1


def test_cascade_locates_a_blob_to_sub_pixel_precision():
    rng = np.random.default_rng(1)
    train, train_pts = blob_images(80, rng)
    test, test_pts = blob_images(40, rng)
    cascade = ZoomCascade(small_config(), random_state=0).fit(train, train_pts[:, 0])
    est = cascade.predict(test)
    err = np.linalg.norm(est - test_pts[:, 0], axis=1)
    assert est.shape == (40, 2)
    assert np.median(err) < 0.7 and err.max() < 3.0
    single = ZoomCascade(small_config(stages=(StageConfig(80, n_nodes=10, jitter=0.0),)),
                         random_state=0).fit(train, train_pts[:, 0])
    err_single = np.linalg.norm(single.predict(test) - test_pts[:, 0], axis=1)
    assert np.median(err) < np.median(err_single)  # zooming in pays


def test_stages_zoom_in_on_their_window_centres():
    rng = np.random.default_rng(2)
    train, pts = blob_images(60, rng)
    cascade = ZoomCascade(small_config(), random_state=0).fit(train, pts[:, 0])
    est, path = cascade.predict(train[:20], return_path=True)
    assert path.shape == (20, 1, 3, 2)
    np.testing.assert_array_equal(path[:, 0, 0], np.broadcast_to([40, 40], (20, 2)))
    d1 = np.linalg.norm(path[:, 0, 1] - pts[:20, 0], axis=1)
    d2 = np.linalg.norm(path[:, 0, 2] - pts[:20, 0], axis=1)
    assert np.all(d1 < 20) and np.all(d2 < 10)  # each landmark stays inside its windows
    assert np.all(path == np.rint(path))


@pytest.mark.parametrize("shared", [True, False])
def test_several_landmarks_with_a_mask(shared):
    rng = np.random.default_rng(3)
    train, pts = blob_images(60, rng, k=2)
    test, test_pts = blob_images(20, rng, k=2)
    mask = np.ones((60, 2), bool)
    mask[:10, 1] = False
    cascade = ZoomCascade(small_config(share_first_stage=shared), random_state=0)
    cascade.fit(train, pts, mask=mask)
    assert len(cascade.regressors_[0]) == (1 if shared else 2)
    assert [len(r) for r in cascade.regressors_[1:]] == [2, 2]
    est = cascade.predict(test)
    assert est.shape == (20, 2, 2)
    # two blobs of different width: each landmark is found at its own blob
    err = np.linalg.norm(est - test_pts, axis=2)
    assert np.median(err) < 1.5


def test_interpolated_intermediate_targets():
    cfg = small_config(stages=(StageConfig(80, n_nodes=5, jitter=0.0, interpolation=0.5),
                               StageConfig(40), StageConfig(20)))
    rng = np.random.default_rng(4)
    train, pts = blob_images(60, rng)
    cascade = ZoomCascade(cfg, random_state=0).fit(train, pts[:, 0])
    _, path = cascade.predict(train[:30], return_path=True)
    halfway = 40 + 0.5 * (pts[:30, 0] - 40)
    assert np.median(np.linalg.norm(path[:, 0, 1] - halfway, axis=1)) < 2.5
    assert np.median(np.linalg.norm(path[:, 0, 1] - pts[:30, 0], axis=1)) > 4


def test_fitting_is_seeded():
    rng = np.random.default_rng(5)
    train, pts = blob_images(40, rng)
    a = ZoomCascade(small_config(), random_state=3).fit(train, pts[:, 0]).predict(train[:5])
    b = ZoomCascade(small_config(), random_state=3).fit(train, pts[:, 0]).predict(train[:5])
    np.testing.assert_array_equal(a, b)


def test_uint8_images_are_read_as_0_to_1():
    rng = np.random.default_rng(6)
    train, pts = blob_images(40, rng)
    as_bytes = np.rint(train * 255).astype(np.uint8)
    a = ZoomCascade(small_config(), random_state=0).fit(as_bytes, pts[:, 0]).predict(as_bytes[:5])
    b = ZoomCascade(small_config(), random_state=0).fit(as_bytes / 255.0, pts[:, 0])
    np.testing.assert_allclose(a, b.predict(as_bytes[:5] / 255.0), atol=1e-6)


def test_errors_say_what_is_wrong():
    rng = np.random.default_rng(7)
    train, pts = blob_images(12, rng)
    with pytest.raises(CascadeNotFittedError):
        ZoomCascade().predict(train)
    with pytest.raises(LandmarkShapeError):
        ZoomCascade(small_config()).fit(train, pts[:5, 0])
    with pytest.raises(LandmarkShapeError):
        ZoomCascade(small_config()).fit(train, pts[:, 0], mask=np.ones((12, 3), bool))
    with pytest.raises(ImageBatchError):
        ZoomCascade(small_config()).fit(np.zeros((12, 80, 80, 3)), pts[:, 0])
    bad = small_config(stages=(StageConfig(80), StageConfig(40, interpolation=0.5)))
    with pytest.raises(ZoomConfigError) as info:
        ZoomCascade(bad).fit(train, pts[:, 0])
    assert isinstance(info.value, InvalidInputError)
    with pytest.raises(ZoomConfigError):
        ZoomCascade(small_config(stages=(StageConfig(120),))).fit(train, pts[:, 0])
    fitted = ZoomCascade(small_config()).fit(train, pts[:, 0])
    with pytest.raises(ImageBatchError):
        fitted.predict(np.zeros((2, 64, 64)))


def test_images_of_another_kind_than_the_training_ones_are_refused():
    # uint8 is read as 0..255, floats as they are: floats 0..255 after uint8 training once
    # gave estimates ~1500 px away, silently
    rng = np.random.default_rng(8)
    train, pts = blob_images(20, rng)
    as_bytes = np.rint(train * 255).astype(np.uint8)
    fitted = ZoomCascade(small_config(), random_state=0).fit(as_bytes, pts[:, 0])
    with pytest.raises(ImageBatchError, match="trained on uint8 .* these are floats"):
        fitted.predict(as_bytes.astype(float))
    on_floats = ZoomCascade(small_config(), random_state=0).fit(train, pts[:, 0])
    with pytest.raises(ImageBatchError, match="trained on floats"):
        on_floats.predict(as_bytes)


def test_an_empty_batch_gives_empty_estimates():
    rng = np.random.default_rng(9)
    train, pts = blob_images(12, rng)
    fitted = ZoomCascade(small_config()).fit(train, pts[:, 0])
    est, path = fitted.predict(np.zeros((0, 80, 80), np.float32), return_path=True)
    assert est.shape == (0, 2) and path.shape == (0, 1, 3, 2)
    with pytest.raises(ImageBatchError, match="at least one"):
        ZoomCascade(small_config()).fit(np.zeros((0, 80, 80)), np.zeros((0, 2)))


@pytest.mark.parametrize("config, match", [
    (dict(stages=(StageConfig(80), StageConfig(500))), "stage 1: the window .* larger"),
    (dict(stages=(StageConfig(40.5),)), "integer"),
    (dict(stages=(StageConfig(80), StageConfig(40, jitter=np.inf))), "jitter"),
    (dict(stages=(StageConfig(80), StageConfig(40, interpolation=np.nan),
                  StageConfig(20))), "interpolation"),
    (dict(jitter_copies=2.5), "jitter_copies"),
    (dict(features=FeatureConfig(lattice=(3,))), "lattice"),
    (dict(features=FeatureConfig(wavelength=np.inf)), "wavelength"),
    (dict(augment=AugmentConfig(shift=np.nan)), "shift"),
    (dict(augment=AugmentConfig(rotation_deg=-1.0)), "rotation_deg"),
    (dict(augment=AugmentConfig(log_scale=50.0)), "log_scale"),
])
def test_bad_configurations_name_the_field(config, match):
    rng = np.random.default_rng(10)
    train, pts = blob_images(6, rng)
    with pytest.raises(ZoomConfigError, match=match):
        ZoomCascade(small_config(**config)).fit(train, pts[:, 0])


def test_configurations_from_json_dicts_and_seeds_of_every_kind():
    cfg = ZoomConfig(stages=[{"size": 80}, {"size": 40}], features={"n_orientations": 4},
                     augment={"target_images": 50})
    assert cfg.stages == (StageConfig(80), StageConfig(40))
    assert cfg.features == FeatureConfig(n_orientations=4) and cfg.augment.target_images == 50
    rng = np.random.default_rng(11)
    train, pts = blob_images(6, rng)
    for seed in (None, 3, np.random.default_rng(0)):
        ZoomCascade(small_config(), random_state=seed).fit(train, pts[:, 0])
    for seed in (-1, 1.5, "a"):
        with pytest.raises(ZoomConfigError, match="random_state"):
            ZoomCascade(small_config(), random_state=seed).fit(train, pts[:, 0])


# ----------------------------------------------------------------- second scale, refinement
def test_extra_wavelengths_append_the_single_scale_jets_per_point():
    rng = np.random.default_rng(3)
    images = rng.random((5, 80, 80)).astype(np.float32)
    centres = rng.integers(10, 70, (5, 2))
    base = FeatureConfig()
    two = replace(base, extra_wavelengths=(32.0,))
    got = window_features(images, centres, 40, two).reshape(5, 9, 8)
    first = window_features(images, centres, 40, base).reshape(5, 9, 4)
    second = window_features(images, centres, 40, replace(base, wavelength=32.0)).reshape(5, 9, 4)
    assert two.n_features == 72 == got.shape[1] * got.shape[2]
    np.testing.assert_allclose(got[:, :, :4], first)
    np.testing.assert_allclose(got[:, :, 4:], second)


def test_feature_config_normalises_json_lists_and_rejects_bad_wavelengths():
    cfg = FeatureConfig(lattice=[3, 3], extra_wavelengths=[32])
    assert cfg == FeatureConfig(extra_wavelengths=(32.0,)) and hash(cfg) == hash(
        FeatureConfig(extra_wavelengths=(32.0,)))
    with pytest.raises(ZoomConfigError, match="wavelength"):
        FeatureConfig(extra_wavelengths=(0.0,)).validate()


def test_paper_config_keeps_36_single_scale_features_and_the_default_deviates():
    paper = paper_config()
    assert paper.features.n_features == 36 and paper.augment.rotation_deg == 0.0
    assert ZoomConfig().features.n_features == 144  # 9 points x 2 wavelengths x 8
    assert [s.size for s in paper.stages] == [80, 40, 20]


def test_refinement_is_a_fixed_point_iteration_of_the_last_stage():
    rng = np.random.default_rng(4)
    images, pts = blob_images(60, rng)
    cascade = ZoomCascade(small_config(), random_state=0).fit(images, pts[:, 0])
    plain = cascade.predict(images[:20])
    refined = replace(cascade.config, refine_iterations=1)
    cascade.config = refined
    once = cascade.predict(images[:20])
    last = len(refined.stages) - 1
    expected = cascade._stage_step(last, 0, as_image_batch(images[:20]), np.rint(plain))
    np.testing.assert_allclose(once, expected)
    cascade.config = replace(refined, refine_iterations=5, refine_tolerance=1e9)
    np.testing.assert_allclose(cascade.predict(images[:20]), once)  # tolerance: one pass only
    with pytest.raises(ZoomConfigError, match="refine"):
        ZoomConfig(refine_iterations=-1).validate()


# ----------------------------------------------------------------- per-stage features
def test_a_stage_with_its_own_features_uses_them_and_the_others_the_shared_ones():
    rng = np.random.default_rng(5)
    images, pts = blob_images(40, rng)
    own = FeatureConfig(lattice=(4, 4), lattice_fraction=0.2)
    base = small_config()
    stages = (base.stages[0], replace(base.stages[1], features=own, hog=None), base.stages[2])
    cfg = replace(base, stages=stages)
    assert cfg.stage_features(1) is own and cfg.stage_features(2) is base.features
    cascade = ZoomCascade(cfg, random_state=0).fit(images, pts[:, 0])
    assert cascade.regressors_[1][0].w_in_.shape[1] == own.n_features == 64
    assert cascade.regressors_[2][0].w_in_.shape[1] == base.features.n_features
    assert cascade.predict(images[:3]).shape == (3, 2)
    with pytest.raises(ZoomConfigError, match="mode"):
        replace(cfg, stages=(stages[0], replace(stages[1], features=FeatureConfig(
            mode="phase")), stages[2])).validate()


def test_stage_features_survive_a_dict_round_trip():
    from dataclasses import asdict

    stage = StageConfig(40, features=FeatureConfig(extra_wavelengths=(32.0,)))
    assert StageConfig(**asdict(stage)) == stage
    assert StageConfig(**asdict(StageConfig(20))).features is None


def test_images_and_landmarks_that_are_not_real_numbers_are_refused():
    """Complex values lost their imaginary part (a warning), numeric strings were parsed,
    and non-numeric landmarks raised numpy's ValueError."""
    rng = np.random.default_rng(11)
    train, pts = blob_images(12, rng)
    for images in (train.astype(complex), train.astype(str),
                   np.full(train.shape, "a", dtype=object)):
        with pytest.raises(ImageBatchError, match="real numbers"):
            as_image_batch(images)
    for landmarks in (pts[:, 0].astype(complex), np.full((12, 2), "a"),
                      np.full((12, 2), "a", dtype=object)):
        with pytest.raises(LandmarkShapeError, match="real pixel positions"):
            ZoomCascade(small_config()).fit(train, landmarks)


@pytest.mark.parametrize("mask", [np.full(12, 0.5), np.array(["no"] * 12), np.full(12, 2)])
def test_a_mask_must_hold_booleans(mask):
    """np.asarray(mask, bool) read 0.5, "no" and 2 as True: every landmark trained."""
    rng = np.random.default_rng(12)
    train, pts = blob_images(12, rng)
    with pytest.raises(LandmarkShapeError, match="booleans"):
        ZoomCascade(small_config()).fit(train, pts[:, 0], mask=mask)


@pytest.mark.parametrize("kwargs, match", [
    ({"config": "paper"}, "ZoomConfig"), ({"regressor": 3}, "factory"),
    ({"config": ZoomConfig(stages=(80,))}, "StageConfig"),
    ({"config": ZoomConfig(refine_iterations=1.5)}, "refine_iterations"),
    ({"config": ZoomConfig(augment=AugmentConfig(shift="4"))}, "shift"),
])
def test_cascade_arguments_of_the_wrong_kind_raise_config_errors(kwargs, match):
    """These raised AttributeError, TypeError or ValueError from deep inside fit."""
    rng = np.random.default_rng(13)
    train, pts = blob_images(12, rng)
    with pytest.raises(ZoomConfigError, match=match):
        ZoomCascade(**kwargs).fit(train, pts[:, 0])


def test_a_feature_lattice_of_non_integers_is_a_config_error():
    with pytest.raises(ZoomConfigError, match="lattice"):
        FeatureConfig(lattice=["a", 3])
    with pytest.raises(ZoomConfigError, match="extra_wavelengths"):
        FeatureConfig(extra_wavelengths=None)


def test_crop_windows_takes_lists_and_refuses_centres_that_are_not_numbers():
    """A list of images raised AttributeError (no .shape); complex centres were truncated."""
    images = np.arange(2 * 8 * 8, dtype=np.float32).reshape(2, 8, 8)
    windows = crop_windows(images.tolist(), [[4, 4], [3, 5]], 4)
    assert np.array_equal(windows, crop_windows(images, np.array([[4, 4], [3, 5]]), 4))
    with pytest.raises(LandmarkShapeError, match="real pixel positions"):
        crop_windows(images, np.array([[4, 4], [3, 5]]) + 1j, 4)


def test_foreground_accepts_images_like_the_training_ones_and_refuses_blank_or_noise():
    """A blank image was "located" like any other: the estimates meant nothing."""
    rng = np.random.default_rng(14)
    train, pts = blob_images(12, rng)
    cascade = ZoomCascade(small_config()).fit(train, pts[:, 0])
    test, _ = blob_images(4, rng)
    blank = np.zeros_like(test[:1])
    noise = rng.uniform(0, 1, test[:1].shape).astype(np.float32)
    fractions, accepted = cascade.foreground(np.concatenate([test, blank, noise]))
    lo, hi = cascade.foreground_range_
    assert 0 < lo < hi <= 1 and fractions.shape == (6,)
    assert accepted.tolist() == [True] * 4 + [False, False]
    assert fractions[4] == 0 and fractions[5] > hi
    with pytest.raises(ImageBatchError, match="trained on"):
        cascade.foreground(np.zeros((40, 40), np.float32))


@pytest.mark.parametrize("fraction", [0.25, 0.6])
def test_windows_picked_by_index_equal_windows_of_repeated_images(fraction):
    rng = np.random.default_rng(11)
    images = rng.random((4, 60, 70)).astype(np.float32)
    index = rng.integers(0, 4, 30)
    centres = rng.integers(-30, 100, (30, 2))  # some windows partly or wholly outside
    cfg = FeatureConfig(n_orientations=8, extra_wavelengths=(32.0,), lattice_fraction=fraction)
    for size in (80, 40, 20, 15):
        batched = window_features(images, centres, size, cfg, index=index)
        np.testing.assert_array_equal(batched, window_features(images[index], centres, size, cfg))
        # lattice points beyond a window (fraction 0.6) see zeros, as in a jet of the window
        windows = crop_windows(images[index], centres, size)
        ref = np.array([_bank(replace(cfg, extra_wavelengths=())).jet(
            w, lattice_offsets(cfg, size), scale=gabor_scale(cfg, size)) for w in windows[:5]])
        n_first = ref.shape[1] * ref.shape[2]
        first = batched[:5].reshape(5, ref.shape[1], -1)[:, :, :ref.shape[2]]
        np.testing.assert_allclose(first.reshape(5, -1), ref.reshape(5, n_first),
                                   rtol=1e-4, atol=1e-5)
    with pytest.raises(LandmarkShapeError, match="index"):
        window_features(images, centres, 20, cfg, index=index + 4)


def test_predict_batching_landmarks_equals_one_landmark_at_a_time():
    """predict evaluates every landmark's window of a stage in one feature call; the
    estimates are those of one feature call per landmark and stage (float32 round-off)."""
    rng = np.random.default_rng(12)
    train, pts = blob_images(60, rng, k=3)
    test, _ = blob_images(200, rng, k=3)
    cascade = ZoomCascade(small_config(), random_state=0).fit(train, pts)
    est, path = cascade.predict(test, return_path=True)
    imgs = as_image_batch(test)
    ref = np.empty_like(est)
    ref_path = np.empty_like(path)
    for i in range(len(test)):  # one image at a time, one landmark at a time
        one = imgs[i:i + 1]
        e = cascade.predict(test[i:i + 1], return_path=True)[1][0, :, 1]  # stage-0 output
        for j in range(3):
            centre = e[j][None]
            for k in range(1, len(cascade.config.stages)):
                ref_path[i, j, k] = centre[0]
                centre_next = cascade._stage_step(k, j, one, centre)
                centre = np.rint(centre_next)
            ref[i, j] = centre_next[0]
    np.testing.assert_array_equal(path[:, :, 1:], ref_path[:, :, 1:])
    np.testing.assert_allclose(est, ref, rtol=0, atol=1e-4)


# ----------------------------------------------------- behaviours a mutation review pinned
class _MeanRegressor:
    """A stand-in stage regressor (predicts its mean target) that logs what it was fitted on."""

    def __init__(self, stage: StageConfig, log: list) -> None:
        self.stage, self.log = stage, log

    def fit(self, X, Y):
        self.log.append((self.stage, X.shape, np.array(Y)))
        self.mean_ = np.asarray(Y).mean(axis=0)
        return self

    def predict(self, X):
        return np.tile(self.mean_, (len(X), 1))


def mean_regressors():
    """A regressor factory of :class:`_MeanRegressor` and the log its regressors write."""
    log: list = []
    return (lambda stage, seed: _MeanRegressor(stage, log)), log


def test_the_first_stage_is_never_jittered_and_the_others_get_jitter_copies():
    """StageConfig.jitter is "ignored for the first stage": its window is the image."""
    rng = np.random.default_rng(20)
    train, pts = blob_images(6, rng)
    cfg = ZoomConfig(stages=(StageConfig(80, n_nodes=2, jitter=0.3), StageConfig(40, jitter=0.2)),
                     augment=None, jitter_copies=3)
    factory, log = mean_regressors()
    ZoomCascade(cfg, regressor=factory).fit(train, pts[:, 0])
    assert [shape[0] for _, shape, _ in log] == [6, 18]


def test_non_square_images_start_at_their_centre_and_take_windows_up_to_the_longer_side():
    """Stage 0's window is centred on (W // 2, H // 2); a window may be as large as the
    longer side (80 on a 60 x 80 image), not larger."""
    images = np.random.default_rng(21).random((5, 60, 80)).astype(np.float32)
    pts = np.tile([50.0, 20.0], (5, 1))
    cfg = ZoomConfig(stages=(StageConfig(80, n_nodes=2, jitter=0.0), StageConfig(40, jitter=0.0)),
                     augment=None)
    cfg.validate((60, 80))
    with pytest.raises(ZoomConfigError, match="larger than"):
        cfg.validate((60, 70))
    factory, _ = mean_regressors()
    cascade = ZoomCascade(cfg, regressor=factory).fit(images, pts)
    est, path = cascade.predict(images[:2], return_path=True)
    np.testing.assert_array_equal(path[:, 0, 0], [[40, 30], [40, 30]])
    np.testing.assert_allclose(est, pts[:2])  # every training target is (50, 20)


def test_foreground_range_is_half_the_rarest_to_twice_the_most_foreground_capped_at_1():
    """Training images of 400 px with 40 and 240 bright pixels (fractions 0.1, 0.6) on a
    0..5 scale: the level is 0.1 x 5, the range (0.05, 1.0), both ends accepted."""
    def image(n_bright: int, value: float = 5.0) -> np.ndarray:
        img = np.zeros(400, np.float32)
        img[:n_bright] = value
        return img.reshape(20, 20)

    train = np.stack([image(40), image(240)])
    cfg = ZoomConfig(stages=(StageConfig(20, n_nodes=1, jitter=0.0),), augment=None)
    factory, _ = mean_regressors()
    cascade = ZoomCascade(cfg, regressor=factory).fit(train, np.full((2, 2), 10.0))
    assert cascade.foreground_level_ == pytest.approx(0.5)
    assert cascade.foreground_range_ == pytest.approx((0.05, 1.0))
    fractions, accepted = cascade.foreground(np.stack([image(20), image(19), image(400),
                                                       image(400, 0.4)]))
    np.testing.assert_allclose(fractions, [0.05, 0.0475, 1.0, 0.0])
    assert accepted.tolist() == [True, False, True, False]


def test_a_mask_may_be_one_flag_per_image_of_zeros_and_ones():
    """mask (n,) of the integers 0 and 1: the landmark's stages train on the 1 rows only."""
    rng = np.random.default_rng(22)
    train, pts = blob_images(6, rng)
    cfg = ZoomConfig(stages=(StageConfig(80, n_nodes=2, jitter=0.0), StageConfig(40, jitter=0.0)),
                     augment=None)
    factory, log = mean_regressors()
    ZoomCascade(cfg, regressor=factory).fit(train, pts[:, 0], mask=np.array([1, 0, 1, 1, 0, 1]))
    assert [shape[0] for _, shape, _ in log] == [6, 4]  # the shared first stage: every image


def test_a_landmark_without_any_training_image_in_the_mask_is_refused():
    rng = np.random.default_rng(23)
    train, pts = blob_images(6, rng, k=2)
    mask = np.ones((6, 2), bool)
    mask[:, 1] = False
    factory, _ = mean_regressors()
    with pytest.raises(LandmarkShapeError, match="landmark 1 has no training image"):
        ZoomCascade(small_config(augment=None), regressor=factory).fit(train, pts, mask=mask)


def test_a_single_stage_cascade_is_not_refined():
    """Refinement re-centres the last window; a single stage's window is the whole image
    at its centre, so refine_iterations changes nothing there."""
    rng = np.random.default_rng(24)
    train, pts = blob_images(6, rng)
    factory, _ = mean_regressors()
    stages = (StageConfig(80, n_nodes=2, jitter=0.0),)
    plain = ZoomCascade(ZoomConfig(stages=stages, augment=None), regressor=factory)
    refined = ZoomCascade(ZoomConfig(stages=stages, augment=None, refine_iterations=3,
                                     refine_tolerance=0.0), regressor=factory)
    a = plain.fit(train, pts[:, 0]).predict(train)
    b = refined.fit(train, pts[:, 0]).predict(train)
    assert np.abs(a - 40).max() > 1  # the mean offset is not 0: a refinement would move
    np.testing.assert_array_equal(a, b)


def test_a_stage_with_fewer_training_windows_than_nodes_gets_as_many_nodes_as_windows():
    """Five images without augmentation: the 10- and 20-node stages get 5 nodes (an LLM of
    more nodes than samples refuses to fit)."""
    rng = np.random.default_rng(25)
    train, pts = blob_images(5, rng)
    cfg = ZoomConfig(stages=(StageConfig(80, n_nodes=10, jitter=0.0),
                             StageConfig(40, n_nodes=3, jitter=0.0), StageConfig(20, n_nodes=20)),
                     augment=None, jitter_copies=1)
    factory, log = mean_regressors()
    ZoomCascade(cfg, regressor=factory).fit(train, pts[:, 0])
    assert [stage.n_nodes for stage, _, _ in log] == [5, 3, 5]
    est = ZoomCascade(cfg, random_state=0).fit(train, pts[:, 0]).predict(train)  # the LLMs fit
    assert est.shape == (5, 2) and np.all(np.isfinite(est))


def test_odd_windows_are_centred_on_their_pixel_and_centres_are_rounded():
    """A window of size s at c covers c - s // 2 .. c - s // 2 + s - 1; centres are rounded
    to the nearest pixel (4.6 -> 5, -0.6 -> -1), not truncated."""
    img = np.arange(100, dtype=np.float32).reshape(1, 10, 10) + 1
    np.testing.assert_array_equal(crop_windows(img, np.array([[5, 5]]), 5)[0], img[0, 3:8, 3:8])
    np.testing.assert_array_equal(crop_windows(img, np.array([[4.6, 5.4]]), 5),
                                  crop_windows(img, np.array([[5, 5]]), 5))
    corner = crop_windows(img, np.array([[-0.6, 0.4]]), 3)[0]  # centre (-1, 0)
    assert np.all(corner[0] == 0) and np.all(corner[:, :2] == 0)  # rows -1.., columns -2..
    np.testing.assert_array_equal(corner[1:, 2], img[0, :2, 0])


def test_a_lattice_of_rows_and_columns_is_ordered_row_major():
    """lattice = (rows, columns): 2 rows of 3 points, x varying fastest (the feature order)."""
    offs = lattice_offsets(FeatureConfig(lattice=(2, 3), lattice_fraction=0.25), 40)
    np.testing.assert_array_equal(offs, [[10, 15], [20, 15], [30, 15],
                                         [10, 25], [20, 25], [30, 25]])


@pytest.mark.parametrize("config, match", [
    (ZoomConfig(stages=(StageConfig(1),)), "integer >= 2"),
    (ZoomConfig(refine_tolerance=-0.5), "refine_tolerance"),
    (ZoomConfig(jitter_copies=0), "jitter_copies"),
    (ZoomConfig(features=FeatureConfig(lattice_fraction=-0.1)), "lattice_fraction"),
])
def test_more_bad_configurations_name_the_field(config, match):
    with pytest.raises(ZoomConfigError, match=match):
        config.validate()


def test_the_documented_limits_of_the_configuration_are_accepted():
    ZoomConfig(stages=(StageConfig(2),), features=FeatureConfig(lattice_fraction=0.0),
               augment=AugmentConfig(target_images=0, shift=1e4, log_scale=1.0,
                                     rotation_deg=180.0)).validate((2, 2))


def test_copies_per_image_round_up_and_an_empty_set_gets_one():
    assert copies_for(30, AugmentConfig(100)) == 4  # ceil(100 / 30)
    assert copies_for(0, AugmentConfig(100)) == 1
    assert copies_for(100, AugmentConfig(100)) == copies_for(5, AugmentConfig(0)) == 1


def test_augmentation_of_a_non_square_image_turns_about_its_centre_and_carries_the_mask():
    rng = np.random.default_rng(26)
    images = rng.random((4, 30, 50)).astype(np.float32)
    centre = [(50 - 1) / 2, (30 - 1) / 2]
    points = np.stack([np.tile(centre, (4, 1)), rng.uniform(5, 25, (4, 2))], axis=1)  # (4, 2, 2)
    mask = np.array([[True, False], [False, True], [True, True], [False, False]])
    cfg = AugmentConfig(target_images=12, shift=0.0, log_scale=0.2, rotation_deg=30.0)
    out, moved, out_mask = augment(images, points, cfg, rng, mask)
    assert out.shape == (12, 30, 50)
    np.testing.assert_allclose(moved[:, 0], np.tile(centre, (12, 1)), atol=1e-9)
    assert not np.allclose(moved[4:, 1], np.repeat(points[:, 1], 2, axis=0))
    np.testing.assert_array_equal(out_mask, np.concatenate([mask, np.repeat(mask, 2, axis=0)]))


def test_shifts_are_drawn_both_ways_up_to_the_maximum():
    rng = np.random.default_rng(27)
    images, pts = blob_images(4, rng)
    cfg = AugmentConfig(target_images=40, shift=5.0, log_scale=0.0, rotation_deg=0.0)
    _, moved, _ = augment(images, pts, cfg, rng)
    d = moved[4:, 0] - np.repeat(pts[:, 0], 9, axis=0)
    assert np.abs(d).max() <= 5.0 and d.min() < -2.5 and d.max() > 2.5


def test_window_indices_must_be_integers():
    images = np.zeros((2, 20, 20), np.float32)
    with pytest.raises(LandmarkShapeError, match="index"):
        window_features(images, np.zeros((2, 2)), 10, FeatureConfig(), index=np.array([0.0, 1.0]))
