"""Tests of the toy-scene generator and table scene (sensorimotor.scenes)."""

from __future__ import annotations

import dataclasses
from collections import Counter

import cv2
import numpy as np
import pybullet as p
import pytest

from sensorimotor.scenes import (
    CLASS_NAMES,
    CLASSES,
    SceneConfig,
    SceneConfigError,
    TableScene,
    ToySceneGenerator,
    UnknownClassError,
    make_camera,
    render,
)
from sensorimotor.scenes.camera import Lighting


@pytest.fixture(scope="module")
def generator():
    with ToySceneGenerator(seed=3) as gen:
        yield gen


@pytest.fixture(scope="module")
def frames(generator):
    return [generator.scene(i) for i in range(6)]


def test_at_least_eight_classes_and_shared_colours():
    assert len(CLASS_NAMES) >= 8 and len(set(CLASS_NAMES)) == len(CLASS_NAMES)
    colours = Counter(c.rgba for c in CLASSES)
    assert max(colours.values()) >= 2


def test_scenes_are_deterministic_per_seed_and_index(generator, frames):
    again = generator.scene(2)
    assert np.array_equal(again.rgb, frames[2].rgb)
    assert [o.class_name for o in again.objects] == [o.class_name for o in frames[2].objects]
    assert not np.array_equal(frames[0].rgb, frames[1].rgb)
    with ToySceneGenerator(seed=4) as other:
        assert not np.array_equal(other.scene(2).rgb, frames[2].rgb)


def test_labels_are_exact_and_objects_apart(frames):
    cfg = SceneConfig()
    kernel = np.ones((2 * cfg.min_gap_px + 1,) * 2, np.uint8)
    for f in frames:
        assert f.rgb.shape == (cfg.height, cfg.width, 3) and f.rgb.dtype == np.uint8
        assert cfg.n_objects[0] <= len(f.objects) <= cfg.n_objects[1]
        grown = np.zeros(f.segmentation.shape, int)
        for i, o in enumerate(f.objects):
            assert o.class_name == CLASS_NAMES[o.class_id]
            assert o.mask.sum() >= cfg.min_area_px
            assert np.array_equal(o.mask, f.segmentation == i)
            ys, xs = np.nonzero(o.mask)
            assert np.allclose(o.centroid, [xs.mean(), ys.mean()])
            assert o.bbox == (xs.min(), ys.min(), xs.max(), ys.max())
            grown += cv2.dilate(o.mask.astype(np.uint8), kernel)
        assert grown.max() == 1  # masks at least min_gap_px apart
        background = f.rgb[f.segmentation < 0]
        assert background.mean() < cfg.background + 2 and background.max() < 40


def test_balanced_scenes_hold_every_class_equally(generator):
    frames = list(generator.balanced_scenes(2, start=100))
    counts = Counter(o.class_name for f in frames for o in f.objects)
    assert counts == {name: 2 for name in CLASS_NAMES}
    assert all(len(f.objects) <= 5 for f in frames)


def test_fixed_classes_and_errors(generator):
    f = generator.scene(50, ["duck", "mug"])
    assert [o.class_name for o in f.objects] == ["duck", "mug"]
    with pytest.raises(UnknownClassError):
        generator.scene(51, ["unicorn"])
    with pytest.raises(SceneConfigError):
        generator.scene(52, ["duck"] * 6)
    with pytest.raises(SceneConfigError):
        ToySceneGenerator(SceneConfig(n_objects=(0, 9)))
    for seed in (-1, 1.5, "a", True):
        with pytest.raises(SceneConfigError, match="seed"):
            ToySceneGenerator(seed=seed)


def test_a_generator_or_none_stands_for_the_seed_drawn_from_it():
    """Like every seed argument of the library: a Generator or None, drawn from once."""
    with ToySceneGenerator(seed=np.random.default_rng(8)) as a, \
            ToySceneGenerator(seed=np.random.default_rng(8)) as b, \
            ToySceneGenerator(seed=None) as fresh:
        assert a.seed == b.seed != fresh.seed
        np.testing.assert_array_equal(a.scene(0).rgb, b.scene(0).rgb)
        with ToySceneGenerator(seed=a.seed) as again:  # the seed says how to make them again
            np.testing.assert_array_equal(again.scene(0).rgb, a.scene(0).rgb)


def test_projection_hits_rendered_markers():
    cid = p.connect(p.DIRECT)
    try:
        pts = np.array([[0.0, 0.0, 0.0], [0.05, 0.03, 0.01], [-0.06, 0.02, 0.0]])
        for pt in pts:
            vis = p.createVisualShape(p.GEOM_SPHERE, radius=0.004, physicsClientId=cid)
            p.createMultiBody(0, -1, vis, basePosition=pt.tolist(), physicsClientId=cid)
        cam = make_camera([0.1, -0.2, 0.25], [0, 0, 0], [0, 0, 1], 160, 120)
        _, seg = render(cam, Lighting(), cid)
        proj = cam.project(pts)
        for i in range(len(pts)):
            ys, xs = np.nonzero(seg == i)
            assert np.hypot(xs.mean() - proj[i, 0], ys.mean() - proj[i, 1]) < 0.35
        # the intrinsics reproduce project()
        cam_pts = (np.c_[pts, np.ones(3)] @ cam.extrinsics.T)[:, :3]
        uv = cam_pts @ cam.intrinsics.T
        assert np.allclose(uv[:, :2] / uv[:, 2:], proj, atol=1e-6)
    finally:
        p.disconnect(physicsClientId=cid)


def test_table_scene_renders_toys_with_camera():
    with TableScene() as table:
        ids = [table.add_toy("lego", (0.45, 0.05), yaw=0.3), table.add_toy("torus", (0.55, -0.05))]
        cam = table.overhead_camera()
        frame = table.render(cam)
        assert [o.body_id for o in frame.objects] == ids
        assert all(o.mask.sum() > 50 for o in frame.objects)
        centre = cam.project(np.array([o.position for o in frame.objects]))
        for o, c in zip(frame.objects, centre, strict=True):
            assert np.hypot(*(o.centroid - c)) < 4.0  # footprint centre vs mask centroid
        assert frame.camera.intrinsics.shape == (3, 3)
        with pytest.raises(UnknownClassError):
            table.add_toy("unicorn", (0.5, 0.0))


@pytest.mark.parametrize("change, match", [
    ({"noise_std": -1.0}, "noise_std"),
    ({"min_gap_px": -1}, "min_gap_px"),
    ({"camera_distance": -0.3}, "camera_distance"),
    ({"width": 160.5}, "integers"),
    ({"background": 300}, "background"),
    ({"max_tries": 0}, "max_tries"),
])
def test_scene_configurations_out_of_range_are_refused_up_front(change, match):
    """They failed deep inside numpy, cv2 or pybullet with their own errors."""
    with pytest.raises(SceneConfigError, match=match):
        ToySceneGenerator(SceneConfig(**change))


@pytest.mark.parametrize("index", [-1, 1.7, "0"])
def test_a_scene_index_must_be_a_whole_number(generator, index):
    """1.7 rendered scene 1; -1 raised numpy's seed error."""
    with pytest.raises(SceneConfigError, match="index"):
        generator.scene(index)


def test_class_names_as_one_string_are_refused(generator):
    """scene(0, "duck") was split into the letters d, u, c, k."""
    with pytest.raises(SceneConfigError, match="list of names"):
        generator.scene(0, "duck")


def test_only_the_built_in_toy_classes_can_be_rendered():
    with pytest.raises(SceneConfigError, match="at least one"):
        ToySceneGenerator(classes=())
    custom = dataclasses.replace(CLASSES[0], name="cube")
    with pytest.raises(SceneConfigError, match="cube"):  # it failed at the first scene()
        ToySceneGenerator(classes=[custom])


@pytest.mark.parametrize("kwargs, match", [
    ({"position": (0.5, 0.0, 1.0), "target": (0.5, 0.0, 0.5)}, "parallel"),  # default up
    ({"position": (0.5, 0.0, 1.0), "target": (0.5, 0.0, 1.0)}, "differ"),
    ({"position": (np.nan, 0.0, 1.0), "target": (0.0, 0.0, 0.0)}, "finite"),
    ({"position": (1.0, 0.0), "target": (0.0, 0.0, 0.0)}, "3 finite numbers"),
    ({"position": (1.0, 0.0, 1.0), "target": (0.0, 0.0, 0.0), "width": "160"}, "integers"),
])
def test_a_camera_that_cannot_see_is_refused(kwargs, match):
    """Looking straight down with the default up made the view matrix NaN: every
    projection was NaN and the render showed no toy at all, without an error."""
    with pytest.raises(SceneConfigError, match=match):
        make_camera(**kwargs)


def test_a_point_behind_the_camera_has_no_pixel():
    """The perspective division mirrored it into the image, onto the centre for a point on
    the axis, so a visibility test by projection said yes."""
    cam = make_camera((1.0, 0.0, 1.0), (0.0, 0.0, 0.0))
    ahead, behind = cam.project([[0.0, 0.0, 0.0], [2.0, 0.0, 2.0]])
    assert np.all(np.isfinite(ahead)) and np.all(np.isnan(behind))
