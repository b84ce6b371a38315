"""A small, fast run of ``sensorimotor reproduce objects``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sensorimotor import experiments
from sensorimotor.experiments import objects
from sensorimotor.vision.gabor import GaborBankConfig
from sensorimotor.vision.optimize import BankSearchSpace, fisher_criterion, optimise_bank

OPTIMISE_STARTS, OPTIMISE_EVALS = 1, 4
RESULT_KEYS = {"classes", "train_views_per_class", "test_views", "accuracy", "accuracy_grey",
               "per_class", "frames_per_s"}


@pytest.fixture(scope="module")
def result():
    cfg = objects.ObjectsConfig(
        train_views_per_class=4, n_test_scenes=6, cv_folds=2, sheet_scenes=4,
        optimise_starts=OPTIMISE_STARTS, optimise_evals=OPTIMISE_EVALS,
        optimise_grid={"nodes_per_class": (1,), "beta_train": (1.0,), "ridge": (1.0,)},
        llm_grid={"nodes_per_class": (1,), "beta_train": (1.0, 2.0), "ridge": (1.0,)})
    return objects.run(seed=0, progress=False, config=cfg)


def test_result_document_has_the_issue_keys(result):
    assert experiments.EXPERIMENTS["objects"] == "sensorimotor.experiments.objects"
    assert result["experiment"] == "objects"
    r = result["results"]
    assert set(r) == RESULT_KEYS
    assert r["train_views_per_class"] == 4
    assert len(r["classes"]) >= 8 and set(r["per_class"]) == set(r["classes"])
    assert r["test_views"] >= 6 * 3
    for key in ("accuracy", "accuracy_grey"):
        assert 0.0 <= r[key] <= 1.0
    assert r["accuracy"] > 1.5 / len(r["classes"])  # far above chance even with 4 views
    assert r["frames_per_s"] > 0
    json.dumps(result)  # serialisable


def test_peers_cover_three_methods_on_two_feature_sets(result):
    peers = result["peers"]
    assert {(p["name"], p["features"].split()[0]) for p in peers} == {
        (n, f) for n in ("kNN", "logistic regression", "SVM (RBF)") for f in ("gabor", "raw")}
    for p in peers:
        assert 0.0 <= p["accuracy"] <= 1.0 and 0.0 <= p["accuracy_grey"] <= 1.0


def test_sheet_entries_point_at_test_objects(result):
    sheet = result["sheet"]
    assert 1 <= len(sheet) <= 4
    for entry in sheet:
        for obj in entry["objects"]:
            assert obj["true"] in result["results"]["classes"]
            assert obj["pred"] is None or obj["pred"] in result["results"]["classes"]
            assert 0 <= obj["x"] < 160 and 0 <= obj["y"] < 120


def test_table_and_plot(result, tmp_path):
    table = objects.format_table(result)
    assert "LLM (ours)" in table and "raw ROI" in table
    fit = result["details"]["llm"]["colour"]["params"]["fit_method"]
    assert fit in ("lstsq", "adaptive", "both")
    variant = result["details"]["llm"]["colour"]["variants"][fit]["accuracy"]
    assert result["results"]["accuracy"] == variant
    path = tmp_path / "objects.png"
    objects.plot(result, str(path))
    for p in (path, tmp_path / "objects_masks.png"):
        assert p.stat().st_size > 10_000
        assert p.read_bytes()[:4] == b"\x89PNG"


def test_gabor_optimisation_runs_the_configured_search_inside_its_bounds(result):
    """The search the config asks for: the start, then optimise_evals evaluations per start
    (scipy stops Nelder-Mead at maxfev; 4 cannot even fill the 7-point simplex), and a bank
    inside the search space that keeps the base bank's scales and orientations."""
    opt = result["gabor_optimisation"]
    assert set(opt["settings"]) == {"fixation jet", "fixation + rings"}
    space = BankSearchSpace()
    for s in opt["settings"].values():
        assert s["evaluations"] == 1 + OPTIMISE_STARTS * OPTIMISE_EVALS
        default, bank = s["default"]["bank"], s["optimised"]["bank"]
        assert bank["n_orientations"] == default["n_orientations"]
        assert len(bank["wavelengths"]) == len(default["wavelengths"])
        for value, (low, high) in [*((w, space.wavelength) for w in bank["wavelengths"]),
                                   (bank["sigma_per_wavelength"], space.sigma_per_wavelength),
                                   (bank["gamma"], space.gamma)]:
            assert low - 1e-3 <= value <= high + 1e-3  # the document rounds them
        for which in ("default", "optimised"):
            assert 0.0 <= s[which]["accuracy_grey"] <= 1.0
        assert s["accuracy_gain"] == pytest.approx(
            s["optimised"]["accuracy_grey"] - s["default"]["accuracy_grey"])


def test_optimise_bank_returns_the_best_bank_it_evaluated_and_counts_every_evaluation():
    """Bookkeeping, on a cheap criterion (tests/shared/test_vision.py checks a real gain):
    the answer is the best of all evaluations, not the last search's end point."""
    labels = np.repeat([0, 1], 10)
    noise = np.random.default_rng(0).normal(size=(20, 3))

    def features(cfg: GaborBankConfig) -> np.ndarray:  # the classes separate best at 9 px
        gap = np.exp(-np.log(cfg.wavelengths[0] / 9.0) ** 2) * cfg.gamma
        return noise + labels[:, None] * gap

    base = GaborBankConfig(wavelengths=(4.0,), n_orientations=2, pyramid_wavelength=0)
    seen: list[tuple[int, float]] = []
    res = optimise_bank(features, labels, base, n_starts=2, max_evals=6,
                        progress=lambda n, best: seen.append((n, best)))
    criteria = [j for j, _ in res.history]
    assert res.evaluations == len(res.history) == 1 + 2 * 6
    assert res.start_criterion == criteria[0] == fisher_criterion(features(base), labels)
    best = int(np.argmax(criteria))
    assert res.criterion == criteria[best] and res.config == res.history[best][1]
    assert res.criterion == fisher_criterion(features(res.config), labels)
    assert res.criterion > res.start_criterion  # the criterion varies: the max is a choice
    assert seen == list(zip(range(1, 14), np.maximum.accumulate(criteria), strict=True))


def test_raw_roi_features_are_isolated_and_sized():
    img = np.zeros((40, 40), np.uint8)
    img[10:20, 10:20] = 200
    img[10:20, 24:30] = 100

    class B:
        fixation = np.array([14.5, 14.5])
        mask = np.zeros((40, 40), bool)

    B.mask[10:20, 10:20] = True
    raw = objects.raw_roi(img, [B], window=16, size=8)
    assert raw.shape == (1, 64)
    assert raw.max() == pytest.approx(200 / 255)  # the neighbour (100) is masked out
    assert np.all((raw == 0) | (raw > 0.5))


def test_svm_peer_searches_its_rbf_width_beside_c():
    """The LLM's grid searches its width (beta_train); the SVM peer must search its RBF
    width too, not sit at scikit-learn's default gamma with only C tuned."""
    grid = objects._peer_grids(0, 144)["SVM (RBF)"]
    gammas = {model.steps[-1][1].gamma for _, model in grid}
    assert len(gammas) == len(objects.SVM_GAMMA_FACTORS) >= 3
    assert any(g == pytest.approx(1.0 / 144) for g in gammas)  # "scale", standardised inputs
    assert min(gammas) < 1.0 / 144 < max(gammas)
    assert {p["C"] for p, _ in grid} == {0.3, 1.0, 3.0, 10.0, 30.0, 100.0}


def test_llm_on_raw_pixels_gets_its_own_cross_validation(result):
    """Like every raw-pixel peer: hyperparameters chosen by CV on the raw features, from
    the LLM's grid, not carried over from the Gabor features."""
    cfg_grid = {"nodes_per_class": (1,), "beta_train": (1.0, 2.0), "ridge": (1.0,)}
    for kind in ("colour", "grey"):
        llm = result["details"]["llm"][kind]
        params = llm["llm_raw_params"]
        assert set(params) == set(cfg_grid)
        assert all(params[k] in v for k, v in cfg_grid.items())
        assert 0.0 <= llm["llm_raw_cv"] <= 1.0


def test_frames_per_s_runs_the_pipeline_on_one_opencv_thread_too():
    """"One core" must hold for OpenCV's own thread pool, which threadpoolctl does not limit;
    the caller's setting comes back afterwards."""
    import cv2

    seen = []

    class Pipe:
        def detect(self, image):
            seen.append(cv2.getNumThreads())

    before = cv2.getNumThreads()
    cv2.setNumThreads(2)
    try:
        rates = objects._frames_per_s(Pipe(), [np.zeros((4, 4), np.uint8)] * 12)
        assert seen and set(seen) == {1}
        assert cv2.getNumThreads() == 2
        assert rates["wall"] > 0 and rates["cpu"] > 0
    finally:
        cv2.setNumThreads(before)


def test_goals_are_judged_on_the_measured_figures(result):
    """The JSON had no goals: the README's met/missed could not be checked from it."""
    goals = {g["goal"]: g for g in result["goals"]}
    r = result["results"]
    assert goals["accuracy >= 0.95 (colour)"]["met"] == (r["accuracy"] >= 0.95)
    best_grey = max(p["accuracy_grey"] for p in result["peers"])
    peer_grey = next(g for name, g in goals.items() if name.startswith("LLM at least")
                     and "(grey" in name)
    assert peer_grey["met"] == (r["accuracy_grey"] >= best_grey)
    assert all(type(g["met"]) is bool for g in goals.values())
    assert "goal MET" in objects.format_table(result) or "goal MISSED" in \
        objects.format_table(result)
