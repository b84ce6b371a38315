"""Small, fast versions of the robot experiments and their regression peers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sensorimotor import experiments
from sensorimotor.experiments import puma_ik, puma_position, redundant_arm, regression_peers
from sensorimotor.experiments.robot_common import gross_failures, nrms
from sensorimotor.kinematics import puma
from sensorimotor.kinematics import redundant_arm as ra
from sensorimotor.models.builtin import puma_position as build_puma_position

PUMA_POSITION_KEYS = {"nodes", "spacing", "mean_mm", "rms_mm", "max_mm", "nrms"}
PUMA_IK_KEYS = {"nodes", "spacing", "position_mean_mm", "position_nrms", "approach_nrms",
                "normal_nrms", "max_mm"}


def _check_document(result: dict, name: str, row_keys: set, tmp_path) -> None:
    assert result["experiment"] == name
    assert {"experiment", "results", "peers", "paper"} <= set(result)
    for row in result["results"]:
        assert row_keys <= set(row)
    error_keys = row_keys - {"nodes", "spacing"}
    for peer in result["peers"]:
        assert {"method", "train_samples"} | error_keys <= set(peer)
    json.dumps(result)  # serializable as is
    module = experiments.load(name)
    table = module.format_table(result)
    assert "goal" in table and "paper" in table
    path = tmp_path / f"{name}.png"
    module.plot(result, str(path))
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_nrms_is_rms_error_over_rms_spread_of_targets():
    targets = np.array([[0.0, 0.0], [2.0, 0.0]])  # RMS distance from the mean: 1
    assert nrms(np.array([0.5, 0.5]), targets) == pytest.approx(0.5)


def test_gross_failures_need_a_worse_residual_and_a_large_error():
    err = np.array([5e-3, 5e-3, 5e-3, 0.5e-3])
    res = np.array([1.0, 0.5, 1.0, 1.0])
    attain, attain_res = np.full(4, 1e-3), np.full(4, 0.5)
    # 2nd: residual not worse (the PSOM's own answer); 4th: below the 1 mm floor.
    assert gross_failures(err, res, attain, attain_res, 1e-3) == 2


def test_puma_position_small_run_measures_errors_by_forward_kinematics(tmp_path):
    result = puma_position.run(seed=3, progress=False, n_targets=20, node_counts=(3,),
                               spacings=("chebyshev",), peers=("knn",))
    _check_document(result, "puma-position", PUMA_POSITION_KEYS, tmp_path)
    row = result["results"][0]
    # Recompute: complete the same targets, push the angles through the FK.
    rng = np.random.default_rng(3)
    targets = puma.position(puma.sample_joints(20, rng, 3))
    psom = build_puma_position(n=3, spacing="chebyshev")
    X = np.full((20, 6), np.nan)
    X[:, 3:] = targets
    done = psom.complete_batch(X, n_starts=puma_position.N_STARTS)
    err = np.linalg.norm(puma.position(done.x[:, :3]) - targets, axis=1)
    assert row["mean_mm"] == pytest.approx(err.mean() * 1e3, rel=1e-9)
    # Reading the completed x, y, z instead would report (almost) nothing.
    assert np.abs(done.x[:, 3:] - targets).max() * 1e3 < 0.01 * row["mean_mm"]
    assert 3 < row["mean_mm"] < 30
    bullet = next(p for p in result["peers"] if p["method"] == "pybullet-ik")
    assert bullet["failures"] == 0 and bullet["seconds_per_query"] > 0
    knn = next(p for p in result["peers"] if p["method"] == "knn")
    assert knn["train_samples"] == 27 and knn["mean_mm"] > row["mean_mm"]


def test_puma_ik_small_run(tmp_path):
    result = puma_ik.run(seed=1, progress=False, n_targets=12, spacings=("inset",),
                         peers=("knn",), peer_sample_sets=("inset",))
    _check_document(result, "puma-ik", PUMA_IK_KEYS, tmp_path)
    row = result["results"][0]
    assert row["nodes"] == 729 and row["position_nrms"] < 0.06
    achieved = np.asarray(result["figure"]["achieved"])
    targets = np.asarray(result["figure"]["targets"])
    err = np.linalg.norm(achieved - targets, axis=1)
    assert row["position_mean_mm"] == pytest.approx(err.mean() * 1e3, rel=1e-9)
    bullet = next(p for p in result["peers"] if p["method"] == "pybullet-ik")
    assert {"failures", "seconds_per_query", "position_nrms"} <= set(bullet)


def test_redundant_arm_small_run(tmp_path):
    result = redundant_arm.run(progress=False, circle_points=12, circle_weights=(0.001,),
                               peers=("knn",))
    _check_document(result, "redundant-arm", {"max_error", "met_fraction"}, tmp_path)
    grid = result["results"][0]
    assert grid["run"] == "grid" and grid["targets"] == 60 and grid["max_error"] < 0.008
    q = np.asarray(result["figure"]["grid_q"])
    err = np.linalg.norm(ra.fk(q) - redundant_arm.grid_targets(), axis=1)
    assert grid["max_error"] == pytest.approx(err.max(), rel=1e-9)
    # The paper's equidistant nodes are measured beside ours, on the same grid.
    paper_nodes = [r for r in result["results"] if r["spacing"] == "equidistant"]
    assert [(r["run"], r["targets"]) for r in paper_nodes] == [("grid", 60)]
    assert paper_nodes[0]["max_error"] != grid["max_error"]
    assert result["goals"][2]["measured"] == grid["max_error"]  # judged on ours
    circles = [r for r in result["results"] if r["run"] == "circle"]
    assert [r["constraint"] for r in circles] == list(redundant_arm.CONSTRAINTS)
    for r in circles:
        assert r["met_where_feasible"] == 1.0
    # The middle link cannot stay horizontal near the base: not every point is feasible.
    assert circles[1]["feasible_fraction"] < 1.0


def test_feasibility_of_constraints_matches_geometry():
    near = np.array([[0.0, 0.7, 0.0]])  # too close to the base for a horizontal middle link
    far = np.array([[0.0, 1.8, 0.0]])  # too far for a vertical distal link
    assert not redundant_arm.feasible(near, "middle_elevation")[0]
    assert redundant_arm.feasible(far, "middle_elevation")[0]
    assert not redundant_arm.feasible(far, "distal_from_vertical")[0]
    assert redundant_arm.feasible(near, "distal_from_vertical")[0]


@pytest.mark.parametrize("method", regression_peers.PEER_METHODS)
def test_peers_learn_a_smooth_map_and_report_timings(method):
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, size=(60, 2))
    Y = np.c_[np.sin(2 * X[:, 0]) + X[:, 1], X[:, 0] * X[:, 1]]
    Xt = rng.uniform(-0.8, 0.8, size=(30, 2))
    Yt = np.c_[np.sin(2 * Xt[:, 0]) + Xt[:, 1], Xt[:, 0] * Xt[:, 1]]
    pred = regression_peers.fit_predict(method, X, Y, Xt, seed=0)
    assert pred.Y_pred.shape == (30, 2) and pred.train_samples == 60
    rmse = np.sqrt(((pred.Y_pred - Yt) ** 2).mean())
    assert rmse < 0.5 * Yt.std()
    assert pred.fit_seconds > 0 and pred.predict_seconds_per_query > 0


def test_peers_refuse_mismatched_shapes():
    with pytest.raises(regression_peers.InvalidInputError):
        regression_peers.fit_predict("knn", np.zeros((5, 2)), np.zeros((4, 1)), np.zeros((1, 2)))
    with pytest.raises(regression_peers.InvalidInputError, match="unknown peer"):
        regression_peers.fit_predict("svm", np.zeros((5, 2)), np.zeros((5, 1)), np.zeros((1, 2)))
