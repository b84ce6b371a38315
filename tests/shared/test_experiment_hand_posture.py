"""``reproduce hand-posture`` end to end at a small size: the document, the table, the sheet."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sensorimotor.experiments import EXPERIMENTS, hand_posture, load
from sensorimotor.zoom import ZoomConfig

ROW_KEYS = {"tests", "median_px", "mean_px", "p90_px", "outlier_rate", "param_rmse"}
SMALL = hand_posture.HandPostureConfig(
    tests=12, locator_train_images=40, cascade=ZoomConfig(augment=None, jitter_copies=1),
    remedies=(("single", 1), ("multistart", 8), ("ensemble", 1)))


@pytest.fixture(scope="module")
def result():
    return hand_posture.run(seed=3, progress=False, config=SMALL)


def test_registered():
    assert load("hand-posture") is hand_posture
    assert EXPERIMENTS["hand-posture"] == "sensorimotor.experiments.hand_posture"


def test_document_has_a_row_per_input_and_every_peer(result):
    assert result["experiment"] == "hand-posture"
    assert [r["input"] for r in result["results"]] == list(hand_posture.INPUTS)
    for row in result["results"] + result["peers"]:
        assert ROW_KEYS <= set(row), row["method"]
        assert row["tests"] == 12
        assert 0.0 <= row["outlier_rate"] <= 1.0 and 0.0 <= row["wrong_posture_rate"] <= 1.0
    methods = {(r["method"], r["input"]) for r in result["peers"]}
    assert methods == {(m, i) for m in ("gmr", "knn", "psom-single") for i in hand_posture.INPUTS}
    assert all(r["train_samples"] == 243 for r in result["peers"])
    remedies = {(r["remedy"], r["n_starts"]) for r in result["remedies"]}
    assert remedies == {("single", 1), ("multistart", 8), ("ensemble", 1)}
    json.loads(json.dumps(result))  # plain JSON


def test_measures_are_consistent(result):
    exact = next(r for r in result["results"] if r["input"] == "exact")
    # On exact tips the observed tips are the true ones.
    assert exact["median_px"] == pytest.approx(exact["true_tips_median_px"])
    assert exact["median_px"] < 1.0
    # The floor started at the truth cannot be worse than the true posture itself (0 px).
    model_floor = next(r for r in result["floors"]
                       if r["input"] == "exact" and r["method"].startswith("hand model"))
    assert model_floor["median_px"] < 1e-6
    single = next(r for r in result["remedies"]
                  if r["remedy"] == "single" and r["input"] == "exact")
    assert exact["search_failure_rate"] <= single["search_failure_rate"]
    assert len(result["locator"]["per_tip"]) == 4
    goals = {g["goal"]: g for g in result["goals"]}
    assert len(goals) == 2 and all(isinstance(g["met"], bool) for g in goals.values())


def test_table_and_sheet(result, tmp_path):
    table = hand_posture.format_table(result)
    assert "zoom_locator" in table and "gmr" in table and "paper" in table
    kinds = [c["kind"] for c in result["sheet"]]
    assert kinds[:SMALL.sheet_typical] == ["typical"] * SMALL.sheet_typical
    assert kinds[SMALL.sheet_typical].startswith("worst remaining")
    for case in result["sheet"]:
        assert np.asarray(case["observed"]).shape == (4, 2)
        assert np.asarray(case["estimated_tips"]).shape == (4, 2)
    path = tmp_path / "sheet.png"
    hand_posture.plot(result, str(path))
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
