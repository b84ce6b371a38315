"""Tests of ``sensorimotor reproduce zoom`` at a small size."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from sensorimotor import experiments
from sensorimotor.experiments import zoom
from sensorimotor.zoom import AugmentConfig, ZoomConfig

FIELDS = ("train_images", "test_images", "median_px", "mean_px", "p90_px", "max_px",
          "within_3px", "images_per_s")


@pytest.fixture(scope="module")
def result():
    cfg = zoom.ZoomExperimentConfig(
        train_sizes=(20, 40), curve_sizes=(30,), test_images=10, large_test_images=20,
        fingertip_train_sizes=(20,), sheet_images=4, template_max=10,
        cascade=ZoomConfig(augment=AugmentConfig(target_images=80)))
    return zoom.run(seed=0, progress=False, config=cfg)


def test_result_document_has_the_protocol_rows(result):
    assert result["experiment"] == "zoom"
    assert experiments.EXPERIMENTS["zoom"] == "sensorimotor.experiments.zoom"
    rows = result["results"]
    assert [(r["train_images"], r["test_images"]) for r in rows] == [
        (20, 10), (20, 20), (30, 10), (30, 20), (40, 10), (40, 20)]
    assert {p["train_images"] for p in result["peers"]} == {20, 40}  # the curve: ours only
    for r in rows + result["peers"]:
        for key in FIELDS:
            assert np.isfinite(r[key]), key
        assert r["median_px"] <= r["p90_px"] <= r["max_px"]
        assert 0.0 <= r["within_3px"] <= 1.0 and r["images_per_s"] > 0
        assert r["silhouette"]["tips"] + r["in_front_of_hand"]["tips"] == r["test_images"]
    methods = {p["method"] for p in result["peers"]}
    assert methods == {"single LLM, whole image", "template matching (OpenCV)",
                       "zoom cascade, kNN", "zoom cascade, paper's 36 feat.",
                       "zoom cascade, kernel ridge"}
    assert result["data"]["render_images_per_s"] > 0
    json.dumps(result)  # JSON-ready


def test_all_fingertips_are_reported_in_both_modes(result):
    rows = result["fingertips"]
    assert {(r["finger"], r["mode"]) for r in rows} == {
        (f, m) for f in ("thumb", "index", "middle", "ring", "little")
        for m in ("one cascade per fingertip", "shared first stage")}
    index = [r for r in rows if r["finger"] == "index"]
    assert all(r["test_images"] == 20 for r in index)  # the index tip is always visible


def test_learning_curve_reads_the_large_test_rows(result):
    curve = result["learning_curve"]
    assert curve["test_images"] == 20 and curve["train_images"] == [20, 30, 40]
    large = [r for r in result["results"] if r["test_images"] == 20]
    assert curve["within_3px"] == [r["within_3px"] for r in large]


def test_learning_curve_names_the_first_size_that_meets_the_goal():
    rows = [{"train_images": n, "test_images": t, "within_3px": w, "median_px": 1.0}
            for n, t, w in ((50, 50, 0.95), (50, 500, 0.81), (100, 500, 0.91),
                            (150, 500, 0.89), (200, 500, 0.95))]
    curve = zoom.learning_curve(rows, 0.9)
    assert curve["train_images"] == [50, 100, 150, 200]
    assert curve["first_train_size_meeting_goal"] == 100  # the 50-image test row is ignored
    assert zoom.learning_curve(rows[:2], 0.9)["first_train_size_meeting_goal"] is None


def test_by_posture_splits_the_errors_into_thirds_of_each_parameter():
    params = np.zeros((9, 8))
    params[:, 1] = np.arange(9) / 10.0  # fist weight 0.0 .. 0.8
    params[:, 3] = np.linspace(-0.4, 0.4, 9)  # roll: its magnitude is split
    errors = np.where(params[:, 1] > 0.55, 5.0, 1.0)  # the most fist-like third missed
    out = zoom.by_posture(errors, params)
    assert set(out) == {"open", "fist", "grip", "|roll|", "|pitch|", "scale"}
    assert out["fist"]["within_3px"] == [1.0, 1.0, 0.0]
    assert out["fist"]["bounds"][0] == 0.0 and np.isclose(out["fist"]["bounds"][-1], 0.8)
    assert out["|roll|"]["bounds"][0] == 0.0  # magnitudes, not signed angles
    # |roll| thirds {0, .1, .1}, {.2, .2}, {.3, .3, .4, .4}; the misses have |roll| .2, .3, .4
    assert out["|roll|"]["within_3px"] == [1.0, 0.5, 0.5]
    # a constant parameter (open weight 0 throughout) leaves two thirds empty: None, not NaN
    assert out["open"]["within_3px"] == [None, None, 2 / 3]
    json.dumps(out, allow_nan=False)
    line = zoom._posture_line([{"train_images": 9, "test_images": 9, "by_posture": out}])
    assert "open -/-/0.67" in line and "fist 1.00/1.00/0.00" in line


def test_large_test_rows_carry_the_posture_breakdown(result):
    for r in result["results"] + result["peers"]:
        assert ("by_posture" in r) == (r["test_images"] == 20)
    assert "within 3 px by posture (20 train, 20 test" in zoom.format_table(result)


def test_cascade_beats_chance_even_when_small(result):
    # guessing the image centre is ~20 px off for fingertips; the cascade must do better
    assert result["results"][-1]["median_px"] < 8.0


def test_table_and_plot(result, tmp_path):
    table = zoom.format_table(result)
    assert "zoom cascade (LLM)" in table and "template matching" in table
    assert "goals at 50 train images" in table and "learning curve (20 test images)" in table
    assert "rendering the hands:" in table
    path = tmp_path / "zoom.png"
    zoom.plot(result, str(path))
    assert path.stat().st_size > 10_000
    assert len(result["sheet"]) == 4 and len(result["sheet"][0]["windows"]) == 3


def test_error_stats_and_silhouette():
    s = zoom.error_stats(np.array([0.0, 1.0, 2.0, 4.0, 10.0]))
    assert s["median_px"] == 2.0 and s["max_px"] == 10.0 and s["within_3px"] == 0.6
    images = np.zeros((2, 20, 20), np.uint8)
    images[1] = 200
    sil = zoom.on_silhouette(images, np.array([[10.0, 10.0], [10.0, 10.0]]), 0.2)
    assert sil.tolist() == [True, False]


def test_template_matcher_finds_an_exact_copy_with_sub_pixel_refinement():
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[:60, :60]
    pts = rng.uniform(15, 45, (6, 2))
    images = np.stack([np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / 8.0) for x, y in pts])
    images = (images * 255).astype(np.float32)
    matcher = zoom.TemplateMatcher(half=5).fit(images[:3], pts[:3])
    err = np.linalg.norm(matcher.predict(images[3:]) - pts[3:], axis=1)
    assert err.max() < 0.4


def test_single_llm_peer_is_the_first_stage_alone():
    cfg = zoom.single_llm_config(ZoomConfig())
    assert len(cfg.stages) == 1 and cfg.stages[0].size == 80
    assert cfg.stages[0].interpolation == 1.0
    assert replace(cfg, share_first_stage=False).stages == cfg.stages


def test_goals_are_judged_on_the_measured_figures(result):
    """The JSON had only the thresholds: whether a goal was met could not be read from it."""
    n = min(r["train_images"] for r in result["results"])
    rows = [r for r in result["results"] if r["train_images"] == n]
    goals = result["goals"]
    assert len(goals) == 3 * len(rows) + 1 and all(type(g["met"]) is bool for g in goals)
    for goal, row in zip(goals[0::3], rows, strict=False):
        assert goal["measured"] == row["median_px"]
        assert goal["met"] == (row["median_px"] <= zoom.GOALS["median_px"])
    for goal, row in zip(goals[1::3], rows, strict=False):
        assert goal["met"] == (row["within_3px"] >= zoom.GOALS["within_3px"])
    assert goals[-1]["measured"] == result["data"]["render_images_per_s"]
    assert "goal MET" in zoom.format_table(result) or "goal MISSED" in zoom.format_table(result)


# -- the validation protocol ---------------------------------------------------------------
@pytest.fixture(scope="module")
def validation():
    from sensorimotor.experiments import zoom_validation

    cfg = zoom_validation.ZoomValidationConfig(
        train_seeds=(9101, 9102), curve_seeds=(9111,), curve_sizes=(10, 20), train_images=10,
        validation_images=20, cascade=ZoomConfig(augment=AugmentConfig(target_images=40)))
    return zoom_validation.run(seed=0, progress=False, config=cfg)


def test_validation_protocol_rows_and_means(validation):
    assert experiments.EXPERIMENTS["zoom-validation"].endswith("zoom_validation")
    rows = validation["results"]
    assert [(r["kind"], r["train_seed"], r["train_images"]) for r in rows] == [
        ("training set", 9101, 10), ("training set", 9102, 10),
        ("learning curve", 9111, 10), ("learning curve", 9111, 20)]
    assert all(r["validation_images"] == 20 and 0 <= r["within_3px"] <= 1 for r in rows)
    sets = validation["summary"]["training_sets"]
    assert sets["per_set"] == [rows[0]["within_3px"], rows[1]["within_3px"]]
    assert sets["within_3px"] == pytest.approx((rows[0]["within_3px"] + rows[1]["within_3px"]) / 2)
    curve = validation["summary"]["learning_curve"]
    assert curve["train_images"] == [10, 20]
    assert curve["within_3px"] == [rows[2]["within_3px"], rows[3]["within_3px"]]
    (median, within) = validation["goals"]
    assert within["measured"] == sets["within_3px"] and within["met"] == (sets["within_3px"] >= 0.9)
    assert median["measured"] == sets["median_px"]
    json.dumps(validation)


def test_validation_curve_names_the_first_size_meeting_the_goal():
    from sensorimotor.experiments.zoom_validation import summarise

    def row(n, w):
        return {"kind": "learning curve", "train_seed": 1, "train_images": n, "within_3px": w,
                "median_px": 1.0}

    assert summarise([row(50, 0.8), row(100, 0.9), row(150, 0.95)])[
        "learning_curve"]["first_train_size_meeting_goal"] == 100
    assert summarise([row(50, 0.8), row(100, 0.89)])[
        "learning_curve"]["first_train_size_meeting_goal"] is None


def test_validation_table_and_plot(validation, tmp_path):
    from sensorimotor.experiments import zoom_validation

    text = zoom_validation.format_table(validation)
    assert "training sets: within 3 px" in text and "learning curve   20 train" in text
    assert ("goal MET" in text) or ("goal MISSED" in text)
    zoom_validation.plot(validation, str(tmp_path / "v.png"))
    assert (tmp_path / "v.png").stat().st_size > 1000
