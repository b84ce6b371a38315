"""Table-camera recognition and localisation (sensorimotor.vision.tabletop)."""

from __future__ import annotations

import numpy as np
import pytest

from sensorimotor.scenes.footprint import label_centre
from sensorimotor.scenes.layout import Region, balanced_layouts, render_layouts
from sensorimotor.scenes.projection import camera_pose
from sensorimotor.vision.errors import (
    ClassifierNotTrainedError,
    ImageFormatError,
    PipelineFileError,
)
from sensorimotor.vision.tabletop import CalibrationSample, TabletopVision, fit_heights

TRAIN = Region((0.5, 0.0), (0.16, 0.22))
TEST = Region((0.5, 0.0), (0.15, 0.15))


def camera(table):
    return table.overhead_camera()


@pytest.fixture(scope="module")
def trained():
    frames = list(render_layouts(balanced_layouts(np.random.default_rng(0), 8, TRAIN), camera))
    return TabletopVision().fit(frames)


@pytest.fixture(scope="module")
def test_frames():
    layouts = balanced_layouts(np.random.default_rng(11), 3, TEST, per_layout=4)
    return list(render_layouts(layouts, camera))


def detect(vision, frame):
    rotation, position = camera_pose(frame.camera)
    return vision.detect(frame.rgb, frame.camera.intrinsics, rotation, position, 0.625)


def test_fit_heights_recovers_a_known_height():
    rng = np.random.default_rng(0)
    samples = []
    for name, h in (("mug", 0.03), ("domino", 0.004)):
        for _ in range(20):
            slope = rng.normal(0, 0.3, 2)
            samples.append(CalibrationSample(name, slope, h * slope + rng.normal(0, 1e-5, 2)))
    heights = fit_heights(samples)
    assert heights["mug"] == pytest.approx(0.03, abs=5e-4)
    assert heights["domino"] == pytest.approx(0.004, abs=5e-4)
    assert fit_heights([CalibrationSample("x", np.ones(2), -np.ones(2))])["x"] == 0.0  # clipped


def test_names_and_locates_unseen_layouts(trained, test_frames):
    hits, errors = [], []
    for frame in test_frames:
        detections = detect(trained, frame)
        assert len(detections) == len(frame.objects)
        for label in frame.objects:
            truth = label_centre(label)
            d = min(detections, key=lambda d: np.hypot(*(np.array(d.position[:2]) - truth[:2])))
            hits.append(d.class_name == label.class_name)
            errors.append(np.linalg.norm(np.array(d.position) - truth) * 1e3)
            assert d.position[2] == 0.625 and 0.0 <= d.confidence <= 1.0
            x0, y0, x1, y1 = d.roi
            assert x0 <= d.fixation[0] <= x1 and y0 <= d.fixation[1] <= y1
    assert np.mean(hits) >= 0.9, np.mean(hits)
    assert np.median(errors) < 2.5 and np.max(errors) < 8.0, errors
    assert trained.heights_["mug"] > trained.heights_["domino"] + 0.01  # tall vs flat


def test_fast_colour_mask_is_the_segmentation_mask(trained, test_frames):
    from sensorimotor.vision.segmentation import foreground_mask

    for frame in test_frames[:3]:
        noisy = np.clip(frame.rgb.astype(int) + np.random.default_rng(0).integers(
            -40, 40, frame.rgb.shape), 0, 255).astype(np.uint8)
        for image in (frame.rgb, noisy):
            assert np.array_equal(trained.mask(image),
                                  foreground_mask(image, trained.config.segmentation))


def test_save_load_gives_the_same_detections(trained, test_frames, tmp_path):
    trained.save(tmp_path / "vision")
    loaded = TabletopVision.load(tmp_path / "vision")
    frame = test_frames[0]
    assert detect(loaded, frame) == detect(trained, frame)


def test_errors_say_what_is_wrong(trained, test_frames):
    frame = test_frames[0]
    rotation, position = camera_pose(frame.camera)
    with pytest.raises(ClassifierNotTrainedError):
        TabletopVision().detect(frame.rgb, frame.camera.intrinsics, rotation, position, 0.6)
    with pytest.raises(ImageFormatError):
        trained.detect(frame.grey, frame.camera.intrinsics, rotation, position, 0.6)
    with pytest.raises(ClassifierNotTrainedError):
        TabletopVision().save("/nonexistent")
    assert trained.detect(np.zeros((120, 160, 3), np.uint8), frame.camera.intrinsics, rotation,
                          position, 0.6) == []


@pytest.mark.parametrize("state, match", [
    (None, "cannot read"),  # the file is missing
    ("{not json", "not valid JSON"),
    ('{"heights": {}}', "close_px"),  # KeyError before
    ('{"close_px": 2, "heights": {"duck": "tall"}}', "heights"),  # ValueError before
    ('[1, 2]', "close_px"),  # TypeError before
])
def test_a_damaged_state_file_names_itself(trained, tmp_path, state, match):
    trained.save(tmp_path / "vision")
    state_file = tmp_path / "vision" / "tabletop.json"
    if state is None:
        state_file.unlink()
    else:
        state_file.write_text(state)
    with pytest.raises(PipelineFileError, match=match) as caught:
        TabletopVision.load(tmp_path / "vision")
    assert "tabletop" in str(caught.value)


def test_fit_heights_clips_at_max_height_and_a_flat_slope_gives_0():
    tall = [CalibrationSample("tall", np.ones(2), np.ones(2))]  # h = 1 m
    assert fit_heights(tall)["tall"] == 0.2
    assert fit_heights(tall, max_height=0.5)["tall"] == 0.5
    assert fit_heights([CalibrationSample("x", np.zeros(2), np.ones(2))])["x"] == 0.0


def test_the_state_file_takes_close_px_0_and_refuses_negative_ones(tmp_path):
    from sensorimotor.vision.tabletop import _read_state

    state = tmp_path / "tabletop.json"
    state.write_text('{"close_px": 0, "heights": {"mug": 0.03}}')
    assert _read_state(state) == (0, {"mug": 0.03})
    state.write_text('{"close_px": -1, "heights": {"mug": 0.03}}')
    with pytest.raises(PipelineFileError, match="close_px"):
        _read_state(state)
