"""The robot experiments' goals: judged on the configuration chosen before the test set, and
on every run (methodology checks; fast, no experiment is run in full)."""

from __future__ import annotations

import numpy as np

from sensorimotor.experiments import puma_ik, puma_position, redundant_arm
from sensorimotor.experiments.robot_common import SELECTED_SPACING, selected_row


def _position_row(nodes: int, spacing: str, mean_mm: float) -> dict:
    return {"nodes": nodes, "spacing": spacing, "mean_mm": mean_mm, "max_mm": 3 * mean_mm}


def test_puma_position_goals_use_the_validation_chosen_spacing_not_the_test_best():
    # Chebyshev happens to be best on these test targets; the goals must still judge the
    # spacing chosen on validation targets (inset), not pick the luckiest on the test set.
    results = [_position_row(27, "chebyshev", 8.0), _position_row(27, "inset", 12.0),
               _position_row(125, "chebyshev", 0.05), _position_row(125, "inset", 0.2)]
    peers = [{"method": "gp", "train_samples": 27, "mean_mm": 20.0},
             {"method": "gp", "train_samples": 125, "mean_mm": 1.0}]
    goals = puma_position._goals(results, peers)
    assert {g["spacing"] for g in goals if "spacing" in g} == {SELECTED_SPACING}
    by_goal = {g["goal"]: g for g in goals}
    three = by_goal["3^3 mean_mm <= 11"]
    assert three["measured"] == 12.0 and not three["met"]
    five = by_goal["5^3 mean_mm <= 0.1 and max_mm <= 1"]
    assert five["measured"] == 0.2 and not five["met"]
    assert not by_goal["27 nodes: PSOM mean below half of best learned peer"]["met"]


def test_puma_ik_goals_use_the_validation_chosen_spacing_not_the_test_best():
    results = [{"nodes": 729, "spacing": "chebyshev", "position_nrms": 0.025},
               {"nodes": 729, "spacing": "inset", "position_nrms": 0.031}]
    goals = puma_ik._goals(results, [])
    assert goals[0]["spacing"] == "inset"
    assert goals[0]["measured"] == 0.031 and not goals[0]["met"]


def test_selected_row_falls_back_to_the_callers_first_spacing():
    rows = [{"spacing": "equidistant", "v": 2}, {"spacing": "chebyshev", "v": 1}]
    assert selected_row(rows)["spacing"] == "equidistant"


def test_redundant_arm_constraint_goal_counts_the_grid_run():
    # The grid's soft constraint missed at 10 % of its (feasible) targets: the goal "each
    # constraint met wherever it can be met" must not pass because the grid row has no
    # separate feasibility figure.
    grid = {"run": "grid", "spacing": "inset", "constraint": "joint_variance", "weight": 0.01,
            "max_error": 0.002, "met_fraction": 0.9}
    circle = {"run": "circle", "spacing": "inset", "constraint": "joint_variance",
              "weight": 0.001, "max_error": 0.002, "met_fraction": 1.0, "met_where_feasible": 1.0}
    paper_nodes = {**grid, "spacing": "equidistant", "max_error": 0.007, "met_fraction": 0.5}
    goals = redundant_arm._goals([grid, paper_nodes, circle], [], 0.001)
    held = next(g for g in goals if g["goal"].startswith("each constraint"))
    assert held["measured"] == 0.9 and not held["met"]
    # the paper's nodes are shown beside, not judged
    assert max(g["measured"] for g in goals if g["goal"].startswith("max error")) == 0.002


def test_redundant_arm_grid_is_feasible_with_joint_variance_zero():
    # The module's claim the grid row's met fraction rests on.
    assert redundant_arm.feasible(redundant_arm.grid_targets(), "joint_variance").all()


def test_redundant_arm_constraint_goal_skips_runs_with_nothing_feasible():
    circle = {"run": "circle", "spacing": "inset", "constraint": "distal_from_vertical",
              "weight": 0.001, "max_error": 0.002, "met_fraction": 0.0, "met_where_feasible": None}
    grid = {"run": "grid", "spacing": "inset", "constraint": "joint_variance", "weight": 0.01,
            "max_error": 0.002, "met_fraction": 1.0, "met_where_feasible": 1.0}
    held = next(g for g in redundant_arm._goals([grid, circle], [], 0.001)
                if g["goal"].startswith("each constraint"))
    assert held["met"] and np.isclose(held["measured"], 1.0)
