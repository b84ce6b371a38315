"""Tests of the synthetic hand: pixel convention, kinematics vs pybullet, rendering, labels."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pybullet as pb
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sensorimotor.errors import InvalidInputError
from sensorimotor.hand import (
    FINGERS,
    PARAM_NAMES,
    Camera,
    HandGeometry,
    HandRenderer,
    ParamRanges,
    fingertips,
    fingertips_world,
    joint_angles,
    render_dataset,
    sample_params,
)
from sensorimotor.hand.errors import (
    CameraError,
    ParameterShapeError,
    ParameterValueError,
    RendererClosedError,
)
from sensorimotor.hand.kinematics import hand_rotation

GEOMETRY = HandGeometry()


def _markers(renderer: HandRenderer, points: np.ndarray, placement, supersample: int):
    """Render small spheres at ``points`` (the hand moved away); per-marker centroids (x, y)."""
    client = renderer.client
    pb.resetBasePositionAndOrientation(renderer.body, [0, 0, -5], [0, 0, 0, 1],
                                       physicsClientId=client)
    shape = pb.createVisualShape(pb.GEOM_SPHERE, radius=0.005, physicsClientId=client)
    ids = [pb.createMultiBody(0, -1, shape, list(p), physicsClientId=client) for p in points]
    cam, s = renderer.camera, supersample
    proj = cam.projection_matrix(*placement).T.ravel().tolist()
    seg = pb.getCameraImage(cam.width * s, cam.height * s, renderer._view, proj, shadow=0,
                            renderer=pb.ER_TINY_RENDERER, physicsClientId=client)[4]
    seg = np.asarray(seg).reshape(cam.height * s, cam.width * s)
    out = []
    for i in ids:
        rows, cols = np.nonzero(seg == i)
        out.append([((cols + 0.5) / s - 0.5).mean(), ((rows + 0.5) / s - 0.5).mean()])
    return np.array(out)


def _grid_points(rng: np.random.Generator) -> np.ndarray:
    g = np.linspace(-0.09, 0.09, 6)
    x, y = np.meshgrid(g, g)
    return np.c_[x.ravel(), y.ravel() + 0.045, rng.uniform(-0.05, 0.05, x.size)]


@pytest.mark.parametrize("supersample,placement,tol", [
    (1, (1.0, 0.0, 0.0), 0.45), (2, (1.0, 0.0, 0.0), 0.15), (2, (0.9, 3.3, -2.7), 0.15)])
def test_pixel_convention_matches_rendered_markers(supersample, placement, tol):
    rng = np.random.default_rng(0)
    points = _grid_points(rng)
    with HandRenderer(supersample=supersample) as renderer:
        seen = _markers(renderer, points, placement, supersample)
        predicted = renderer.camera.project(points, np.array(placement), supersample)
    err = seen - predicted
    assert np.abs(err.mean(axis=0)).max() < 0.06
    assert np.abs(err).max() < tol


def test_textbook_formula_is_off_by_the_measured_offset():
    """Without TinyRenderer's offsets the projection would miss the markers by ~0.5 px."""
    rng = np.random.default_rng(1)
    points = _grid_points(rng)
    with HandRenderer() as renderer:
        seen = _markers(renderer, points, (1.0, 0.0, 0.0), 1)
        ours = renderer.camera.project(points, None, 1)
    textbook = ours - renderer.camera.pixel_offset(1) - 0.5  # x = (ndc + 1) W / 2 - 0.5 etc.
    assert np.abs((seen - textbook).mean(axis=0) - [0.5, -0.5]).max() < 0.06


def test_numpy_kinematics_equal_pybullet_link_frames():
    params = sample_params(6, 3, placement=False)
    tips = fingertips_world(params)
    with HandRenderer() as renderer:
        for p, expected in zip(params, tips, strict=True):
            renderer.set_pose(p)
            for f, finger in enumerate(GEOMETRY.fingers):
                state = pb.getLinkState(renderer.body, 4 * f + 3, computeForwardKinematics=True,
                                        physicsClientId=renderer.client)
                pos = np.array(state[4])
                rot = np.array(pb.getMatrixFromQuaternion(state[5])).reshape(3, 3)
                tip = pos + finger.lengths[2] * rot[:, 1]
                np.testing.assert_allclose(tip, expected[f], atol=1e-6)


def test_rendered_fingertips_sit_where_numpy_projects_them():
    """Straight fingers pointing up the image: each finger's distal capsule is centred on
    the projected fingertip's column and ends one radius above it."""
    params = np.zeros(5)
    tips = fingertips_world(params)
    with HandRenderer(supersample=4) as renderer:
        _, seg = renderer.render_raw(params)
        cam = renderer.camera
        for f in range(1, len(FINGERS)):
            rows, cols = np.nonzero(seg == renderer.body + ((4 * f + 3 + 1) << 24))
            tip = cam.project(tips[f], None, 4)
            top = cam.project(tips[f] + [0.0, GEOMETRY.fingers[f].radius, 0.0], None, 4)
            assert abs(((cols + 0.5) / 4 - 0.5).mean() - tip[0]) < 0.2, FINGERS[f]
            assert abs(((rows.min() + 0.5) / 4 - 0.5) - top[1]) < 0.4, FINGERS[f]


def test_render_batch_labels_equal_numpy_projection():
    params = sample_params(5, 4)
    with HandRenderer() as renderer:
        batch = renderer.render_batch(params)
    np.testing.assert_allclose(batch.tips, fingertips(params))
    assert batch.images.shape == (5, 80, 80) and batch.images.dtype == np.uint8


def test_rendering_is_deterministic_and_seeded():
    a = render_dataset(4, 7)
    b = render_dataset(4, 7)
    c = render_dataset(4, 8)
    np.testing.assert_array_equal(a.images, b.images)
    np.testing.assert_array_equal(a.tips, b.tips)
    np.testing.assert_array_equal(a.visible, b.visible)
    assert not np.array_equal(a.images, c.images)


def test_background_is_black_and_hand_is_bright():
    with HandRenderer() as renderer:
        image, _, _ = renderer.render(np.array([1.0, 0.0, 0.0, 0.0, 0.0]))
    assert image[0, 0] == 0 and image[0, -1] == 0
    assert (image > 0).mean() > 0.1 and image.max() > 150


def test_visibility():
    with HandRenderer() as renderer:
        _, _, open_hand = renderer.render(np.array([1.0, 0.0, 0.0, 0.0, 0.0]))
        _, _, shifted = renderer.render(np.array([1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 60.0, 0.0]))
        # a loose fist seen from the back of the hand hides the four finger tips
        _, _, back_fist = renderer.render(np.array([0.0, 0.6, 0.5, np.pi, 0.0]))
    assert open_hand.all()
    assert not shifted.any()  # out of the image
    assert not back_fist[1:].any()


def test_required_fingertip_is_always_visible():
    batch = render_dataset(6, 2, require_visible=(1,))
    assert batch.visible[:, 1].all() and len(batch.images) == 6


def test_precision_grip_brings_thumb_and_index_tips_into_contact():
    tips = fingertips_world(np.array([0.0, 0.0, 1.0, 0.3, -0.2]))
    contact = GEOMETRY.fingers[0].radius + GEOMETRY.fingers[1].radius
    assert abs(np.linalg.norm(tips[0] - tips[1]) - contact) < 5e-4
    open_tips = fingertips_world(np.array([1.0, 0.0, 0.0, 0.0, 0.0]))
    assert np.linalg.norm(open_tips[0] - open_tips[1]) > 0.05


def test_hand_rotation_roll_keeps_arm_axis_and_pitch_keeps_image_x():
    r = hand_rotation(np.array(0.7), np.array(0.0))
    np.testing.assert_allclose(r @ [0, 1, 0], [0, 1, 0], atol=1e-12)
    r = hand_rotation(np.array(0.0), np.array(0.4))
    np.testing.assert_allclose(r @ [1, 0, 0], [1, 0, 0], atol=1e-12)


finite = st.floats(-1.0, 1.0)


@settings(max_examples=40, deadline=None)
@given(st.lists(finite, min_size=5, max_size=5), st.floats(0.5, 1.5), finite, finite)
def test_placement_is_a_similarity_about_the_image_centre(p, scale, dx, dy):
    base = np.array(p)
    shifted = fingertips(np.r_[base, 1.0, 10 * dx, 10 * dy])
    np.testing.assert_allclose(shifted, fingertips(base) + [10 * dx, 10 * dy], atol=1e-9)
    cam = Camera()
    centre = np.array([cam.width / 2, cam.height / 2]) + cam.pixel_offset(1)
    scaled = fingertips(np.r_[base, scale, 0.0, 0.0])
    np.testing.assert_allclose(scaled - centre, scale * (fingertips(base) - centre), atol=1e-9)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_batched_projection_equals_row_by_row(seed):
    params = sample_params(4, seed)
    batch = fingertips(params)
    for i in range(4):
        np.testing.assert_allclose(batch[i], fingertips(params[i]), atol=1e-12)


def test_sample_params_ranges_and_names():
    ranges = ParamRanges()
    params = sample_params(500, 0, ranges)
    b = ranges.bounds()
    assert params.shape == (500, len(PARAM_NAMES))
    assert np.all(params >= b[:, 0]) and np.all(params <= b[:, 1])
    assert sample_params(3, 0, placement=False).shape == (3, 5)


def test_supersampled_labels_account_for_the_offset():
    cam = Camera()
    p = np.array([0.3, 0.2, 0.1, 0.1, 0.1])
    d = fingertips(p, camera=cam, supersample=2) - fingertips(p, camera=cam)
    np.testing.assert_allclose(d, np.broadcast_to([-0.25, 0.25], d.shape), atol=1e-12)


@pytest.mark.parametrize("bad,error", [
    (np.zeros(4), ParameterShapeError), (np.zeros((2, 7)), ParameterShapeError),
    (np.r_[np.zeros(4), np.nan], ParameterValueError),
    (np.r_[np.zeros(5), 0.0, 0.0, 0.0], ParameterValueError)])
def test_bad_parameters_raise_invalid_input(bad, error):
    with pytest.raises(error) as info:
        fingertips(bad)
    assert isinstance(info.value, InvalidInputError)


def test_closed_renderer_and_bad_supersample():
    renderer = HandRenderer()
    renderer.close()
    renderer.close()
    with pytest.raises(RendererClosedError):
        renderer.render(np.zeros(5))
    with pytest.raises(ParameterValueError):
        HandRenderer(supersample=0)


def test_other_camera_sizes_project_consistently():
    cam = replace(Camera(), width=64, height=48)
    with HandRenderer(camera=cam) as renderer:
        batch = renderer.render_batch(np.array([[1.0, 0.0, 0.0, 0.0, 0.0]]))
    assert batch.images.shape == (1, 48, 64)
    np.testing.assert_allclose(batch.tips[0], fingertips(np.array([1.0, 0, 0, 0, 0]), camera=cam))


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-2, 2), min_size=3, max_size=3),
       st.lists(st.floats(-2, 2), min_size=3, max_size=3))
def test_postures_superpose_linearly(a, b):
    a, b = np.array(a), np.array(b)
    np.testing.assert_allclose(joint_angles(a + b), joint_angles(a) + joint_angles(b),
                               atol=1e-12)
    assert joint_angles(np.zeros(3)).shape == (len(FINGERS), 4)


# --- input validation -------------------------------------------------------------------

P0 = sample_params(5, rng=0)[0]


def _with(index: int, value: float) -> np.ndarray:
    p = P0.copy()
    p[index] = value
    return p


@pytest.mark.parametrize("bad", [
    _with(5, 1e9), _with(5, 10.5), _with(5, np.inf), _with(6, 81.0), _with(6, -1e300),
    _with(7, -1e12), _with(7, np.inf), _with(0, 1e300), _with(1, -np.inf), _with(2, 101.0),
    _with(3, 1e300), _with(4, -np.inf), _with(4, 1e20)])
def test_placements_and_postures_outside_the_sane_range_are_refused(bad):
    with pytest.raises(ParameterValueError, match=r"within|\(0, 10|finite"):
        fingertips(bad)


def test_renderer_refuses_out_of_range_placements_and_accepts_the_limits():
    with HandRenderer() as renderer:
        for bad in (_with(5, 11.0), _with(6, 200.0), _with(7, -81.0), _with(0, 150.0)):
            with pytest.raises(ParameterValueError):
                renderer.render(bad)
            with pytest.raises(ParameterValueError):
                renderer.render_batch(bad[None])
        limits = np.r_[P0[:5], 10.0, 80.0, -80.0]
        image, tips, _ = renderer.render(limits)
    assert image.shape == (80, 80)
    np.testing.assert_allclose(tips, fingertips(limits))


def test_shift_limit_follows_the_camera_size():
    cam = Camera(width=200, height=100)
    assert np.all(np.isfinite(fingertips(np.r_[P0[:5], 1.0, 150.0, 0.0], camera=cam)))
    with pytest.raises(ParameterValueError, match=r"\+-100"):
        fingertips(np.r_[P0[:5], 1.0, 0.0, 150.0], camera=cam)


def test_render_and_set_pose_refuse_a_batch():
    params = sample_params(5, rng=0)
    with HandRenderer() as renderer:
        for method in (renderer.render, renderer.set_pose, renderer.render_raw):
            with pytest.raises(ParameterShapeError, match=r"\(5 \| 8,\)"):
                method(params[:2])
        with pytest.raises(ParameterShapeError):
            renderer.render_batch(params[None, :2])


@pytest.mark.parametrize("need", [(7,), (5,), (-1,), (1.5,), 1, ("1",)])
def test_render_dataset_refuses_unknown_fingers(need):
    with pytest.raises(ParameterValueError, match="0 \\(thumb\\) .. 4"):
        render_dataset(2, require_visible=need)


@pytest.mark.parametrize("kwargs", [dict(n=2.5), dict(n="3"), dict(n=-1), dict(n=2, rng=-1),
                                    dict(n=2, rng="seed")])
def test_sample_params_refuses_bad_counts_and_seeds(kwargs):
    with pytest.raises(ParameterValueError):
        sample_params(**kwargs)


def test_render_dataset_refuses_bad_counts_and_seeds():
    with pytest.raises(ParameterValueError):
        render_dataset(2.5)
    with pytest.raises(ParameterValueError):
        render_dataset(2, seed=-1)


def test_sample_params_accepts_int_seeds_and_generators_alike():
    np.testing.assert_array_equal(sample_params(3, 7),
                                  sample_params(np.int64(3), np.random.default_rng(7)))


@pytest.mark.parametrize("kwargs", [
    dict(open=5), dict(open=(np.nan, 0.0)), dict(open=(1.0, 0.0)), dict(fist=("a", "b")),
    dict(grip=(0.0, 1.0, 2.0)), dict(roll=(-np.inf, 0.0)), dict(pitch=(-1e3, 0.0)),
    dict(scale=(0.0, 1.0)), dict(scale=(1.0, 20.0)), dict(shift_x=(0.0, np.inf))])
def test_param_ranges_are_validated(kwargs):
    with pytest.raises(ParameterValueError, match="ParamRanges"):
        ParamRanges(**kwargs)


def test_valid_param_ranges_are_kept():
    ranges = ParamRanges(open=(0, 2), scale=(1.0, 1.0))
    assert ranges.bounds()[0].tolist() == [0.0, 2.0]
    assert np.all(sample_params(10, 0, ranges)[:, 5] == 1.0)


@pytest.mark.parametrize("call,error", [
    (lambda: fingertips(["a"] * 8), ParameterValueError),
    (lambda: fingertips([[0.0] * 8, [0.0] * 5]), ParameterValueError),
    (lambda: fingertips_world([None] * 5), ParameterValueError),
    (lambda: joint_angles([1, 0]), ParameterShapeError),
    (lambda: joint_angles(1.0), ParameterShapeError),
    (lambda: joint_angles(["a", "b", "c"]), ParameterValueError),
    (lambda: joint_angles([np.inf, 0, 0]), ParameterValueError),
    (lambda: joint_angles([1e300, 0, 0]), ParameterValueError)])
def test_non_numeric_params_and_coefficients_raise_the_package_errors(call, error):
    with pytest.raises(error) as info:
        call()
    assert isinstance(info.value, InvalidInputError)


@pytest.mark.parametrize("kwargs", [
    dict(width=0), dict(height=0), dict(width=-5), dict(width=2.5), dict(height="80"),
    dict(width=True), dict(near=1.0, far=1.0), dict(near=3.0, far=1.0), dict(near=0.0),
    dict(far=np.inf), dict(fov_deg=0.0), dict(fov_deg=180.0), dict(fov_deg=np.nan),
    dict(distance=0.0), dict(target=(0.0, 0.0)), dict(target=(0.0, np.nan, 0.0)),
    dict(target="abc")])
def test_camera_fields_are_validated(kwargs):
    with pytest.raises(CameraError) as info:
        Camera(**kwargs)
    assert isinstance(info.value, InvalidInputError)


def test_valid_cameras_are_accepted():
    cam = Camera(width=np.int64(64), height=48, fov_deg=30, near=0.05, far=3, target=[0, 0, 0])
    assert fingertips(np.zeros(5), camera=cam).shape == (5, 2)


def test_numbers_as_strings_are_refused_like_in_the_other_packages():
    """numpy parsed ["1", "0", ...] as numbers here, while every other package refuses them."""
    with pytest.raises(ParameterValueError, match="real numbers"):
        fingertips(["1", "0", "0", "0", "0"])
    with pytest.raises(ParameterValueError, match="got '2'"):  # "got 2" looked valid
        HandRenderer(supersample="2")


# --- behaviours a mutation review pinned --------------------------------------------------

NON_SQUARE = Camera(width=64, height=48)


@pytest.mark.parametrize("placement", [(1.0, 0.0, 0.0), (0.9, 3.3, -2.7)])
def test_pixel_convention_holds_for_a_non_square_camera(placement):
    """The aspect ratio and the shifts (x in widths, y in heights) of the projection, as
    rendered: the other marker tests use a square 80 x 80 camera, where both coincide."""
    points = _grid_points(np.random.default_rng(2)) * [0.8, 0.6, 1.0] + [0.0, 0.018, 0.0]
    with HandRenderer(camera=NON_SQUARE) as renderer:
        seen = _markers(renderer, points, placement, 1)
        predicted = renderer.camera.project(points, np.array(placement), 1)
    err = seen - predicted
    assert np.abs(err.mean(axis=0)).max() < 0.06
    assert np.abs(err).max() < 0.45


def test_supersampled_images_are_the_rounded_block_means_of_the_render():
    params = np.array([0.5, 0.2, 0.3, 0.2, -0.1])
    with HandRenderer(camera=NON_SQUARE, supersample=2) as renderer:
        image, _, _ = renderer.render(params)
        gray, _ = renderer.render_raw(params)
    means = gray.reshape(48, 2, 64, 2).mean(axis=(1, 3))
    assert image.shape == (48, 64)
    np.testing.assert_array_equal(image, np.rint(means * 255).astype(np.uint8))
    assert np.any(np.rint(means * 255) != np.floor(means * 255))  # rounding, not truncation


def test_a_fingertip_is_visible_on_the_first_row_of_a_supersampled_render():
    """The middle fingertip at y = -0.4 px lies in row 0 (pixel 0 spans -0.5..0.5), i.e. at
    row -0.3 of the 2x render ((y + 0.5) s - 0.5), which is inside."""
    open_hand = np.array([1.0, 0.0, 0.0, 0.0, 0.0])
    y = fingertips(open_hand, supersample=2)[2, 1]
    with HandRenderer(supersample=2) as renderer:
        _, tips, visible = renderer.render(np.r_[open_hand, 1.0, 0.0, -0.4 - y])
        _, _, outside = renderer.render(np.r_[open_hand, 1.0, 0.0, -0.6 - y])
    assert tips[2, 1] == pytest.approx(-0.4)
    assert visible[2] and not outside[2]


def test_visibility_needs_the_tip_pixel_inside_the_image_and_on_its_own_phalanx():
    """Pixel (row, column) = the tip rounded; a 10 x 12 segmentation of one distal phalanx."""
    cases = {(11.0, 9.0): True, (11.4, 9.4): True, (-0.4, -0.4): True, (11.6, 5.0): False,
             (12.0, 5.0): False, (5.0, 10.0): False, (-0.6, 3.0): False, (3.0, -0.6): False}
    with HandRenderer() as renderer:
        for finger in range(len(FINGERS)):
            seg = np.full((10, 12), renderer.body + ((4 * finger + 3 + 1) << 24))
            for tip, inside in cases.items():
                visible = renderer._visibility(seg, np.tile(tip, (len(FINGERS), 1)))
                assert visible.tolist() == [inside and f == finger for f in range(5)], tip


def test_an_empty_data_set_has_the_shapes_of_the_camera():
    batch = render_dataset(0, camera=NON_SQUARE)
    assert batch.images.shape == (0, 48, 64) and batch.images.dtype == np.uint8
    assert batch.tips.shape == (0, 5, 2) and batch.visible.shape == (0, 5)
    assert batch.params.shape == (0, 8)
    assert sample_params(0, 0).shape == (0, 8)


def test_render_dataset_gives_up_after_max_tries_draws_per_image():
    """A loose fist seen from the back never shows the index fingertip."""
    back_fist = ParamRanges(open=(0.0, 0.0), fist=(0.6, 0.6), grip=(0.5, 0.5),
                            roll=(np.pi, np.pi), pitch=(0.0, 0.0))
    with pytest.raises(ParameterValueError, match="only 0 of 2 draws"):
        render_dataset(1, ranges=back_fist, placement=False, require_visible=(1,), max_tries=1)


def test_the_limits_of_the_postures_and_ranges_are_accepted():
    """|weight| and |angle| up to POSTURE_LIMIT (100) and scale up to SCALE_LIMIT (10)."""
    assert np.all(np.isfinite(fingertips(np.array([100.0, -100.0, 0.0, 100.0, -100.0]))))
    ranges = ParamRanges(open=(-100.0, 100.0), roll=(-100.0, 100.0), scale=(0.5, 10.0))
    assert ranges.bounds()[[0, 3, 5]].tolist() == [[-100.0, 100.0], [-100.0, 100.0], [0.5, 10.0]]
