"""Back-projection onto the table, footprint centroids, and table layouts (sensorimotor.scenes)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sensorimotor.scenes import SceneConfigError, TableScene, make_camera
from sensorimotor.scenes.errors import PlacementFailedError
from sensorimotor.scenes.footprint import footprint_centre, footprint_offset, label_centre
from sensorimotor.scenes.layout import (
    Region,
    balanced_layouts,
    random_layout,
    render_layouts,
    whole_in_view,
)
from sensorimotor.scenes.projection import (
    backproject_to_plane,
    camera_pose,
    plane_slopes,
    pose_quaternion,
    quaternion_matrix,
)
from sensorimotor.scenes.shapes import CLASSES, footprint_radius

CAMERAS = [make_camera((0.5, 0.0, 1.075), (0.5, 0.0, 0.625), (1.0, 0.0, 0.0)),
           make_camera((0.2, -0.3, 1.0), (0.5, 0.05, 0.6), (0.0, 0.0, 1.0), 200, 150, 60.0)]


@settings(max_examples=60, deadline=None)
@given(cam=st.sampled_from(CAMERAS), x=st.floats(0.4, 0.6), y=st.floats(-0.1, 0.1),
       z=st.floats(0.55, 0.75))
def test_backprojection_inverts_projection(cam, x, y, z):
    point = np.array([x, y, z])
    pixel = cam.project(point)
    rotation, position = camera_pose(cam)
    back = backproject_to_plane(cam.intrinsics, rotation, position, pixel, z)
    assert np.allclose(back[0], point, atol=1e-7)


def test_plane_slopes_move_the_meeting_point_linearly():
    cam = CAMERAS[1]
    rotation, position = camera_pose(cam)
    pixels = np.array([[30.0, 40.0], [150.0, 100.0]])
    low = backproject_to_plane(cam.intrinsics, rotation, position, pixels, 0.6)
    high = backproject_to_plane(cam.intrinsics, rotation, position, pixels, 0.65)
    slope = plane_slopes(rotation, cam.intrinsics, pixels)
    assert np.allclose(high[:, :2] - low[:, :2], 0.05 * slope, atol=1e-12)


def test_pose_quaternion_round_trip_and_bad_input():
    rotation, _ = camera_pose(CAMERAS[0])
    assert np.allclose(quaternion_matrix(pose_quaternion(rotation)), rotation, atol=1e-12)
    assert np.allclose(rotation[:, 2], [0, 0, -1], atol=1e-9)  # looks straight down
    with pytest.raises(SceneConfigError):
        quaternion_matrix([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(SceneConfigError):  # a plane behind the camera
        backproject_to_plane(CAMERAS[0].intrinsics, rotation, [0.5, 0.0, 1.075], [80, 60], 2.0)


def test_footprint_offsets_symmetric_zero_lopsided_not():
    for name in ("lego", "soccer_ball", "torus", "cross", "domino"):
        assert np.hypot(*footprint_offset(name)) < 2e-4
    assert 0.006 < np.hypot(*footprint_offset("mug")) < 0.011  # the cup, not the handle
    assert 0.003 < np.hypot(*footprint_offset("bolt")) < 0.006  # towards the head
    # the offset turns with the yaw and scales with the scale
    a = footprint_centre("mug", (0.5, 0.0, 0.6), 0.0, 1.0)
    b = footprint_centre("mug", (0.5, 0.0, 0.6), np.pi / 2, 2.0)
    off_a, off_b = a[:2] - [0.5, 0.0], b[:2] - [0.5, 0.0]
    assert np.allclose(off_b, 2.0 * np.array([-off_a[1], off_a[0]]), atol=1e-12)
    assert a[2] == 0.6


def test_mask_centroid_of_an_overhead_view_is_the_footprint_centre():
    with TableScene() as table:
        table.add_toy("mug", (0.5, 0.0), yaw=0.7)
        cam = table.overhead_camera(320, 240, distance=1.2, fov_deg=8.0)  # nearly orthographic
        frame = table.render(cam)
    label = frame.objects[0]
    rotation, position = camera_pose(cam)
    seen = backproject_to_plane(cam.intrinsics, rotation, position, label.centroid,
                                table.table_height + 0.03)[0]
    assert np.hypot(*(seen[:2] - label_centre(label)[:2])) < 1.5e-3
    assert np.hypot(*(seen[:2] - label.position[:2])) > 5e-3  # the body origin is elsewhere


def test_random_layouts_are_seeded_apart_and_inside():
    region = Region((0.5, 0.0), (0.15, 0.15))
    names = ["duck", "mug", "jenga", "bolt", "torus"]
    a = random_layout(np.random.default_rng(4), names, region)
    assert a == random_layout(np.random.default_rng(4), names, region)
    assert [t.class_name for t in a] == names
    toys = {c.name: c for c in CLASSES}
    for i, s in enumerate(a):
        r = footprint_radius(toys[s.class_name], s.scale)
        assert abs(s.x - 0.5) <= 0.15 - r + 1e-12 and abs(s.y) <= 0.15 - r + 1e-12
        for t in a[i + 1:]:
            gap = np.hypot(s.x - t.x, s.y - t.y) - r - footprint_radius(toys[t.class_name],
                                                                        t.scale)
            assert gap >= 0.015 - 1e-12
    with pytest.raises(PlacementFailedError):
        random_layout(np.random.default_rng(0), names * 3, Region((0.5, 0.0), (0.06, 0.06)),
                      max_tries=20)
    layouts = balanced_layouts(np.random.default_rng(1), 2, region, per_layout=4)
    counts = np.unique([t.class_name for lay in layouts for t in lay], return_counts=True)[1]
    assert len(counts) == len(CLASSES) and set(counts) == {2}


def test_rendered_layouts_show_every_toy_whole():
    layouts = [random_layout(np.random.default_rng(k), ["duck", "lego", "mug"],
                             Region((0.5, 0.0), (0.15, 0.15))) for k in range(2)]
    layouts.append(random_layout(np.random.default_rng(9), ["torus"],
                                 Region((0.5, 0.6), (0.05, 0.05))))  # far out of view
    frames = list(render_layouts(layouts, lambda t: t.overhead_camera()))
    assert len(frames) == 2
    for frame, layout in zip(frames, layouts, strict=False):
        assert whole_in_view(frame)
        assert [o.class_name for o in frame.objects] == [t.class_name for t in layout]
        assert all(o.mask.sum() > 30 for o in frame.objects)


@pytest.mark.parametrize("rng", [0, None, np.random.default_rng(1)])
def test_layouts_take_every_kind_of_rng(rng):
    """random_layout and balanced_layouts refused an int or None (every other rng takes them)."""
    region = Region((0.5, 0.0), (0.2, 0.2))
    assert len(random_layout(rng, ["duck", "mug"], region)) == 2
    assert sum(len(layout) for layout in balanced_layouts(rng, 1, region)) == 10


def test_layout_class_names_as_one_string_are_refused():
    with pytest.raises(SceneConfigError, match="list of names"):
        random_layout(0, "duck", Region((0.5, 0.0), (0.2, 0.2)))
