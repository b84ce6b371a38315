"""The redundant 4-DOF arm of paper section 6 (Fig. 8 and 9): soft constraints on a PSOM.

A 5^4-node PSOM in the 10-D embedding (angles, tip x y z, joint_variance, middle_elevation,
distal_from_vertical) is queried with the target position (weight 1) and one cost feature set
to 0 with a small weight, a soft constraint that resolves the redundancy and yields where it
cannot be met.

1. A 3x4x5 cartesian grid of targets (:data:`GRID_AXES`, all reachable with joint variance 0,
   checked like the circle's), soft constraint ``joint_variance = 0`` at weight 0.01 as in the
   paper: max error (Fig. 8a) and where the constraint is met. Our nodes are inset from the
   joint box (:data:`~sensorimotor.models.builtin.REDUNDANT_ARM_INSET`); the same grid is also
   run on the paper's equidistant 5^4 nodes, shown beside (the goals are judged on ours).
2. A circle in the ground plane z = 0 (:data:`CIRCLE`) traversed three times, once per
   constraint (joint variance 0; middle link horizontal; distal link vertical), at weight
   :data:`CIRCLE_WEIGHT` and at the paper's 0.01: max error and the fraction of path points
   where the constraint is met to 1 deg, beside the fraction where it can be met at all
   (exact kinematics, joint box; Fig. 8b, 9a, 9b).

"Met to 1 deg": joint variance as ``sqrt(variance) = |theta2 - theta3| / 2 <= 1 deg``; the
middle link's elevation ``|phi2| <= 1 deg``; the distal link's angle to the downward vertical
``|phi3 + 90 deg| <= 1 deg``, all from the completed angles. Errors by forward kinematics.
Peers (kNN, MLP, GP, GMR) learn ``(x, y, z, feature) -> angles`` from the same 625 samples and
are queried with the feature at 0; and, where the PSOM's samples contain an exactly
constrained subset, ``(x, y, z) -> angles`` from that subset (see :func:`_peer_rows`).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares
from tqdm import tqdm

from sensorimotor.experiments.regression_peers import METHOD_LABELS, PEER_METHODS, fit_predict
from sensorimotor.experiments.robot_common import format_report, timed
from sensorimotor.kinematics import redundant_arm as ra
from sensorimotor.models.builtin import REDUNDANT_ARM_INSET, redundant_arm_psom
from sensorimotor.psom import PSOM

DESCRIPTION = "Redundant 4-link arm: 5^4 PSOM, soft constraints on a 3x4x5 grid and a circle"
GRID_AXES = {"x": [-0.8, 0.0, 0.8], "y": [0.8, 1.2, 1.6, 2.0], "z": [-0.8, -0.4, 0.0, 0.4, 0.8]}
CIRCLE = {"centre": [0.0, 1.25, 0.0], "radius": 0.6, "points": 60}
GRID_WEIGHT = 0.01
CIRCLE_WEIGHT = 0.001
N_STARTS = 3
MET_DEG = 1.0
GOAL_ERROR = 0.004
GROSS_ERROR = 0.008
CONSTRAINTS = ("joint_variance", "middle_elevation", "distal_from_vertical")
PAPER = {
    "source": "paper section 6, Fig. 8 and 9",
    "grid": {"max_error": 0.008, "note": "positioning error < 0.008 at all 3x4x5 targets"},
    "circle": "constraints hold where they can; graceful degradation elsewhere (qualitative)",
    "goals": "max error < 0.004 everywhere while each constraint holds wherever it can; PSOM "
             "error below half of the best learned peer's",
}


def grid_targets() -> np.ndarray:
    """The 60 grid targets, shape (60, 3), x slowest, z fastest."""
    g = np.meshgrid(GRID_AXES["x"], GRID_AXES["y"], GRID_AXES["z"], indexing="ij")
    return np.stack([a.ravel() for a in g], axis=1)


def circle_targets(points: int = CIRCLE["points"]) -> np.ndarray:
    """``points`` equally spaced points of the ground-plane circle, shape (points, 3)."""
    ang = np.linspace(0.0, 2 * np.pi, points, endpoint=False)
    c, r = np.asarray(CIRCLE["centre"]), CIRCLE["radius"]
    return c + r * np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=1)


def constraint_deviation_deg(q: np.ndarray, constraint: str) -> np.ndarray:
    """How far the completed angles (B, 4) are from the constraint, in degrees (B,)."""
    f = ra.features(q)
    if constraint == "joint_variance":
        return np.rad2deg(np.sqrt(f[:, 0]))
    return np.rad2deg(np.abs(f[:, CONSTRAINTS.index(constraint)]))


def _constraint_residual(q: np.ndarray, constraint: str) -> float:
    f = ra.features(q)
    if constraint == "joint_variance":
        return q[2] - q[3]
    return f[CONSTRAINTS.index(constraint)]


def feasible(targets: np.ndarray, constraint: str, seed: int = 0) -> np.ndarray:
    """Whether each target (B, 3) can be reached exactly with the constraint met, (B,) bool.

    Exact kinematics inside the joint box: bounded least squares on position and constraint
    from 20 starts (a fixed grid of seeds); reachable if the residual vanishes (< 1e-5).
    """
    rng = np.random.default_rng(seed)
    starts = ra.sample_joints(20, rng)
    lo, hi = ra.RANGES[:, 0], ra.RANGES[:, 1]
    out = np.zeros(len(targets), dtype=bool)
    for i, t in enumerate(targets):
        def fun(q, t=t):
            return np.r_[ra.fk(q) - t, _constraint_residual(q, constraint)]
        for s in starts:
            sol = least_squares(fun, s, bounds=(lo, hi), xtol=1e-12, ftol=1e-12)
            if np.linalg.norm(sol.fun) < 1e-5:
                out[i] = True
                break
    return out


def _query(psom: PSOM, targets: np.ndarray, constraint: str, weight: float,
           n_starts: int) -> tuple[np.ndarray, float]:
    x, c = psom.named_query(given={"x": 0.0, "y": 0.0, "z": 0.0, constraint: 0.0},
                            weights={"x": 1.0, "y": 1.0, "z": 1.0, constraint: weight})
    X = np.tile(x, (len(targets), 1))
    X[:, 4:7] = targets
    b, seconds = timed(psom.complete_batch, X, c, None, n_starts)
    return b.x[:, :4], seconds / len(targets)


def _score(q: np.ndarray, targets: np.ndarray, constraint: str,
           can: np.ndarray | None = None) -> dict:
    err = np.linalg.norm(ra.fk(q) - targets, axis=1)
    dev = constraint_deviation_deg(q, constraint)
    met = dev <= MET_DEG
    row = {"max_error": float(err.max()), "mean_error": float(err.mean()),
           "met_fraction": float(met.mean()), "max_deviation_deg": float(dev.max()),
           "gross_failures": int(np.sum(err > GROSS_ERROR))}
    if can is not None:
        row["feasible_fraction"] = float(can.mean())
        row["met_where_feasible"] = float(met[can].mean()) if can.any() else None
        row["max_deviation_deg_where_feasible"] = float(dev[can].max()) if can.any() else None
    return row


def _peer_rows(psom: PSOM, runs: list[tuple[str, str, np.ndarray, np.ndarray | None]],
               peers, seed: int, progress: bool) -> list[dict]:
    """Learned peers in two formulations, per constraint feature, queried at feature 0.

    ``all samples``: ``(x, y, z, feature) -> angles`` from all 625 samples. ``constraint
    subset``: ``(x, y, z) -> angles`` from the samples where the constraint holds exactly (125
    for joint variance and middle elevation with our symmetric node sets; none exist for the
    distal link), a well-posed regression without redundancy. One model per feature, method and
    formulation; runs sharing a feature share it (predicted in one batch, scored separately).
    """
    rows = []
    W = psom.prototypes_
    for constraint in dict.fromkeys(c for _, c, _, _ in runs):
        mine = [r for r in runs if r[1] == constraint]
        targets = np.vstack([t for _, _, t, _ in mine])
        j = ra.ARM_DIMS.index(constraint)
        variants = [("all samples", np.c_[W[:, 4:7], W[:, j]], W[:, :4],
                     np.c_[targets, np.zeros(len(targets))])]
        subset = np.abs(W[:, j]) < 1e-9
        if subset.sum() >= 10:
            variants.append(("constraint subset", W[subset, 4:7], W[subset, :4], targets))
        for formulation, X, Y, X_test in variants:
            for method in tqdm(peers, desc=f"peers {constraint}", disable=not progress,
                               leave=False):
                pred = fit_predict(method, X, Y, X_test, seed)
                start = 0
                for run_name, _, t, can in mine:
                    q = pred.Y_pred[start:start + len(t)]
                    start += len(t)
                    rows.append({"method": method, "label": METHOD_LABELS[method],
                                 "train_samples": pred.train_samples,
                                 "formulation": formulation, "run": run_name,
                                 "constraint": constraint, **_score(q, t, constraint, can),
                                 "fit_seconds": pred.fit_seconds,
                                 "seconds_per_query": pred.predict_seconds_per_query,
                                 "params": pred.params})
    return rows


def run(*, seed: int = 0, progress: bool = True, n_starts: int = N_STARTS,
        circle_weights=(CIRCLE_WEIGHT, GRID_WEIGHT), peers=PEER_METHODS,
        circle_points: int = CIRCLE["points"]) -> dict:
    """Run the experiment; see the module docstring. Returns the result document."""
    psom = redundant_arm_psom(n_starts=n_starts)
    naive = PSOM(psom.nodes).fit(psom.prototypes_, dims=psom.dims_)
    grid = grid_targets()
    circle = circle_targets(circle_points)
    results, figure = [], {"grid_targets": grid.tolist(), "circle_targets": circle.tolist()}

    q, per_query = _query(psom, grid, "joint_variance", GRID_WEIGHT, n_starts)
    q_naive, _ = _query(naive, grid, "joint_variance", GRID_WEIGHT, 1)
    naive_err = np.linalg.norm(ra.fk(q_naive) - grid, axis=1)
    outside = np.any((q_naive < ra.RANGES[:, 0] - 1e-9) | (q_naive > ra.RANGES[:, 1] + 1e-9), 1)
    grid_feasible = feasible(grid, "joint_variance", seed)  # measured, not assumed
    results.append({"run": "grid", "spacing": "inset", "constraint": "joint_variance",
                    "weight": GRID_WEIGHT, "targets": len(grid),
                    **_score(q, grid, "joint_variance", grid_feasible),
                    "gross_failures_before": int(np.sum(naive_err > GROSS_ERROR)),
                    "max_error_before": float(naive_err.max()),
                    "outside_joint_box_before": int(outside.sum()),
                    "seconds_per_query": per_query})
    figure["grid_q"] = q.tolist()
    results.append(_paper_nodes_grid_row(grid, grid_feasible, n_starts))

    feasible_by = {c: feasible(circle, c, seed) for c in
                   tqdm(CONSTRAINTS, desc="feasibility", disable=not progress, leave=False)}
    figure["circle_q"] = {}
    for constraint in tqdm(CONSTRAINTS, desc="redundant-arm circles", disable=not progress):
        for weight in circle_weights:
            q, per_query = _query(psom, circle, constraint, weight, n_starts)
            q_naive, _ = _query(naive, circle, constraint, weight, 1)
            naive_err = np.linalg.norm(ra.fk(q_naive) - circle, axis=1)
            results.append({"run": "circle", "spacing": "inset", "constraint": constraint,
                            "weight": weight, "targets": len(circle),
                            **_score(q, circle, constraint, feasible_by[constraint]),
                            "gross_failures_before": int(np.sum(naive_err > GROSS_ERROR)),
                            "max_error_before": float(naive_err.max()),
                            "seconds_per_query": per_query})
            if weight == circle_weights[0]:
                figure["circle_q"][constraint] = q.tolist()

    peer_runs = [("grid", "joint_variance", grid, grid_feasible)] + [
        ("circle", c, circle, feasible_by[c]) for c in CONSTRAINTS]
    peer_rows = _peer_rows(psom, peer_runs, peers, seed, progress)
    return {
        "experiment": "redundant-arm",
        "setup": {"seed": seed, "nodes": "5^4", "joint_box_deg": np.rad2deg(ra.RANGES).tolist(),
                  "node_inset": list(REDUNDANT_ARM_INSET), "grid_axes": GRID_AXES,
                  "circle": {**CIRCLE, "points": circle_points}, "grid_weight": GRID_WEIGHT,
                  "circle_weights": list(circle_weights), "n_starts": n_starts,
                  "met_deg": MET_DEG, "gross_failure": f"error > {GROSS_ERROR}; 'before' = "
                  "one start, node hull + 10 % box (angles may leave the joint box)",
                  "error": "|fk(completed angles) - target|, link lengths 1.0, 0.8, 0.7"},
        "results": results, "peers": peer_rows, "paper": PAPER,
        "goals": _goals(results, peer_rows, circle_weights[0]), "figure": figure,
    }


def _paper_nodes_grid_row(grid: np.ndarray, can: np.ndarray, n_starts: int) -> dict:
    """The grid run on the paper's own nodes (equidistant over the joint box), shown beside
    ours; the goals are judged on the inset nodes."""
    psom = redundant_arm_psom(spacing="equidistant", n_starts=n_starts)
    q, per_query = _query(psom, grid, "joint_variance", GRID_WEIGHT, n_starts)
    return {"run": "grid", "spacing": "equidistant", "constraint": "joint_variance",
            "weight": GRID_WEIGHT, "targets": len(grid),
            **_score(q, grid, "joint_variance", can), "seconds_per_query": per_query}


def _goals(results: list[dict], peers: list[dict], circle_weight: float) -> list[dict]:
    main = [r for r in results if r["spacing"] == "inset"
            and (r["run"] == "grid" or r["weight"] == circle_weight)]
    worst = max(r["max_error"] for r in main)
    # Every run counts, the grid too; a row without a feasibility check counts every target
    # (a missing figure must not pass as 1.0), and a run with no feasible target has nothing
    # to meet.
    met = [r.get("met_where_feasible", r["met_fraction"]) for r in main]
    met = [m for m in met if m is not None]
    measured = min(met) if met else 1.0
    goals = [{"goal": f"max error < {GOAL_ERROR} on grid and circles", "measured": worst,
              "met": worst < GOAL_ERROR},
             {"goal": "each constraint met to 1 deg wherever it can be met",
              "measured": measured, "met": measured == 1.0},
             {"goal": "grid max error < 0.008 (paper)", "measured": main[0]["max_error"],
              "met": main[0]["max_error"] < 0.008}]
    learned = [p for p in peers if p["train_samples"] > 0]
    if learned:
        best = min(learned, key=lambda p: p["max_error"])
        goals.append({"goal": "PSOM max error below half of the best learned peer's",
                      "measured": worst, "peer": best["method"],
                      "peer_max_error": best["max_error"],
                      "met": worst < 0.5 * best["max_error"]})
    return goals


COLUMNS = [("run", "run", "s"), ("spacing", "nodes", "s"), ("constraint", "constraint", "s"),
           ("weight", "weight", "g"),
           ("targets", "targets", "d"), ("max_error", "max_error", ".5f"),
           ("mean_error", "mean_error", ".5f"), ("met_fraction", "met<=1deg", ".2f"),
           ("feasible_fraction", "feasible", ".2f"), ("max_deviation_deg", "max_dev_deg", ".1f"),
           ("gross_failures_before", "gross(1 start)", "d"),
           ("gross_failures", f"gross({N_STARTS} starts)", "d"), ("paper", "paper", "s")]
PEER_COLUMNS = [("method", "peer", "s"), ("train_samples", "samples", "d"),
                ("formulation", "formulation", "s"), ("run", "run", "s"),
                ("constraint", "constraint", "s"), ("max_error", "max_error", ".4f"),
                ("mean_error", "mean_error", ".4f"), ("met_fraction", "met<=1deg", ".2f"),
                ("fit_seconds", "fit_s", ".1f")]


def format_table(result: dict) -> str:
    """Our rows beside the paper's bound, then the peers and the goals."""
    return format_report(
        result, "redundant-arm: 5^4 PSOM, 10-D; errors by forward kinematics of completed angles",
        lambda r: "< 0.008" if r["run"] == "grid" else "qualitative (Fig. 8b/9)", COLUMNS,
        PEER_COLUMNS)


def plot(result: dict, path: str, magnify: float = 100.0) -> None:
    """Fig. 8a (grid errors x100), 8b, 9a, 9b (stroboscopic arm on the circle) in one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_data = result["figure"]
    fig = plt.figure(figsize=(13, 11))
    ax = fig.add_subplot(2, 2, 1, projection="3d")
    t = np.asarray(fig_data["grid_targets"])
    a = ra.fk(np.asarray(fig_data["grid_q"]))
    tip = t + magnify * (a - t)
    ax.scatter(*t.T, marker="+", color="tab:blue", s=40, label="target")
    ax.scatter(*tip.T, marker="x", color="tab:red", s=20, label=f"reached (error x{magnify:g})")
    for k in range(len(t)):
        ax.plot(*np.c_[t[k], tip[k]], color="tab:red", lw=0.8)
    grid_row = result["results"][0]
    ax.set_title(f"Fig. 8a: 3x4x5 grid, max error {grid_row['max_error']:.4f}")
    ax.legend(loc="upper left", fontsize=8)
    titles = {"joint_variance": "Fig. 8b: joint variance 0",
              "middle_elevation": "Fig. 9a: middle link horizontal",
              "distal_from_vertical": "Fig. 9b: distal link vertical"}
    circle = np.asarray(fig_data["circle_targets"])
    for i, constraint in enumerate(CONSTRAINTS):
        ax = fig.add_subplot(2, 2, i + 2, projection="3d")
        q = np.asarray(fig_data["circle_q"][constraint])
        pts = ra.link_points(q)
        met = constraint_deviation_deg(q, constraint) <= MET_DEG
        for k in range(0, len(q), max(1, len(q) // 30)):
            ax.plot(*pts[k].T, color="tab:green" if met[k] else "tab:orange", lw=1.0,
                    marker="o", ms=2)
        ax.plot(*np.vstack([circle, circle[:1]]).T, color="k", lw=1.5)
        row = next(r for r in result["results"] if r["run"] == "circle"
                   and r["constraint"] == constraint)
        ax.set_title(f"{titles[constraint]} (w={row['weight']:g})\nmax error "
                     f"{row['max_error']:.4f}, met {row['met_fraction']:.0%} "
                     f"(feasible {row['feasible_fraction']:.0%}); orange = violated")
    for ax in fig.axes:
        ax.plot([0, 0], [0, 0], [-1.2, 0], color="0.4", lw=3)  # the base pedestal
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        ax.set_zlabel("z")
        ax.set_xlim(-1.3, 1.3)
        ax.set_ylim(-0.3, 2.3)
        ax.set_zlim(-1.2, 1.4)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=20, azim=-50)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
