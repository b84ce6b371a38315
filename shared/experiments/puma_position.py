"""PUMA 3-D positioning with PSOMs of 3^3 and 5^3 nodes (paper section 6).

A PSOM over the first three joints (home +- 45 deg) embeds ``(theta1, theta2, theta3, x, y,
z)``; given a target wrist-centre position it completes the three angles, and the error is the
distance between the target and the forward kinematics of the completed angles. Three node
spacings per size: equidistant (the paper), Chebyshev (the later C-PSOM) and our equidistant
inset (border nodes moved inward by a fraction chosen on validation targets of another seed).

Gross failures are counted twice: for the naive search (one start at the best node, search box
= node hull + 10 % margin) and for ours (box = the training box, ``n_starts`` starts).
Peers: kNN, MLP, GP and GMR trained on exactly each PSOM's samples (x, y, z -> angles), and
pybullet's model-based ``calculateInverseKinematics`` on the generated URDF.
"""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from sensorimotor.experiments.regression_peers import PEER_METHODS
from sensorimotor.experiments.robot_common import (
    format_report,
    ik_params,
    position_stats,
    pybullet_variants,
    run_peers,
    search_rows,
    selected_row,
)
from sensorimotor.kinematics import puma
from sensorimotor.kinematics.bullet import BulletArm
from sensorimotor.models.builtin import PUMA_POSITION_INSETS, puma_position
from sensorimotor.psom import PSOM

DESCRIPTION = "PUMA 3-D positioning: 3^3 and 5^3 PSOMs (equidistant, Chebyshev, inset) vs peers"
N_TARGETS = 200
N_STARTS = 3
GROSS_FLOOR_M = 1e-3
GROSS_RULE = ("error > 2x and residual above those of the same PSOM started at the true "
              "angles, and error > 1 mm; 'before' = one start, node hull + 10 % box")
PAPER = {
    "source": "paper section 6; later C-PSOM figures from the PSOM monograph (1996-97)",
    "27": {"rms_mm": 26.0, "nrms": 0.05},
    "125": {"rms_mm": 5.0, "nrms": 0.0097},
    "later": {
        "27 equidistant": {"mean_mm": 17.0, "nrms": 0.041},
        "27 chebyshev": {"mean_mm": 11.0, "nrms": 0.027},
        "125 equidistant": {"mean_mm": 0.11, "nrms": 0.00027},
        "125 chebyshev": {"mean_mm": 0.091, "nrms": 0.00023},
    },
    "goals": "3^3 mean <= 11 mm; 5^3 mean <= 0.1 mm and max <= 1 mm; PSOM error below half "
             "of the best learned peer's",
}


def _complete(psom: PSOM, targets: np.ndarray, n_starts: int,
              S0=None) -> tuple[np.ndarray, np.ndarray]:
    """Completed angles (B, 3) and residuals (B,)."""
    X = np.full((len(targets), 6), np.nan)
    X[:, 3:] = targets
    b = psom.complete_batch(X, S0=S0, n_starts=n_starts)
    return b.x[:, :3], b.residual


def _errors(q: np.ndarray, targets: np.ndarray) -> np.ndarray:
    return np.linalg.norm(puma.position(q) - targets, axis=1)


def _psom_row(n: int, spacing: str, q_true: np.ndarray, targets: np.ndarray,
              n_starts: int) -> tuple[dict, PSOM]:
    psom = puma_position(n=n, spacing=spacing)
    q, search = search_rows(psom, _complete, _errors, q_true, targets, n_starts, GROSS_FLOOR_M)
    row = {
        "nodes": int(n**3), "spacing": spacing, **position_stats(_errors(q, targets), targets),
        "inset": PUMA_POSITION_INSETS.get(n) if spacing == "inset" else None,
        "n_starts": n_starts, **search,
    }
    return row, psom


def pybullet_rows(targets: np.ndarray) -> list[dict]:
    """pybullet position IK from the home pose: tuned (:class:`IKSettings`) and default
    arguments."""
    rows = []
    with BulletArm("puma560") as arm:
        for method, settings in pybullet_variants():
            q, per_solve = arm.ik(targets, puma.HOME, settings=settings)
            err = _errors(q[:, :3], targets)
            rows.append({
                "method": method, "label": "pybullet calculateInverseKinematics (knows the model)",
                "train_samples": 0, **position_stats(err, targets),
                "failures": int(np.sum(err > GROSS_FLOOR_M)),
                "failure_threshold_mm": GROSS_FLOOR_M * 1e3,
                "seconds_per_query": per_solve, "params": ik_params(settings),
            })
    return rows


def _goals(results: list[dict], peers: list[dict]) -> list[dict]:
    chosen = {n: selected_row([r for r in results if r["nodes"] == n])
              for n in sorted({r["nodes"] for r in results})}
    goals = []
    if 27 in chosen:
        goals.append({"goal": "3^3 mean_mm <= 11", "measured": chosen[27]["mean_mm"],
                      "spacing": chosen[27]["spacing"], "met": chosen[27]["mean_mm"] <= 11.0})
    if 125 in chosen:
        b = chosen[125]
        goals.append({"goal": "5^3 mean_mm <= 0.1 and max_mm <= 1", "measured": b["mean_mm"],
                      "max_mm": b["max_mm"], "spacing": b["spacing"],
                      "met": b["mean_mm"] <= 0.1 and b["max_mm"] <= 1.0})
    for n, b in chosen.items():
        learned = [p for p in peers if p["train_samples"] == n]
        if learned:
            peer = min(learned, key=lambda p: p["mean_mm"])
            goals.append({"goal": f"{n} nodes: PSOM mean below half of best learned peer",
                          "measured": b["mean_mm"], "peer": peer["method"],
                          "peer_mean_mm": peer["mean_mm"],
                          "met": b["mean_mm"] < 0.5 * peer["mean_mm"]})
    return goals


def run(*, seed: int = 0, progress: bool = True, n_targets: int = N_TARGETS,
        node_counts=(3, 5), spacings=("equidistant", "chebyshev", "inset"),
        n_starts: int = N_STARTS, peers=PEER_METHODS, pybullet: bool = True) -> dict:
    """Run the experiment; see the module docstring. Returns the result document."""
    rng = np.random.default_rng(seed)
    q_true = puma.sample_joints(n_targets, rng, 3)
    targets = puma.position(q_true)
    results, peer_rows = [], []
    configs = [(n, s) for n in node_counts for s in spacings]
    for n, spacing in tqdm(configs, desc="puma-position", disable=not progress):
        row, psom = _psom_row(n, spacing, q_true, targets, n_starts)
        results.append(row)
        W = psom.prototypes_
        peer_rows += run_peers(W[:, 3:], W[:, :3], targets,
                               lambda q: position_stats(_errors(q, targets), targets),
                               peers, seed, {"spacing": spacing}, progress)
    if pybullet:
        peer_rows += pybullet_rows(targets)
    return {
        "experiment": "puma-position",
        "setup": {"seed": seed, "targets": n_targets, "target_box_deg": np.rad2deg(
            puma.RANGES[:3]).tolist(), "n_starts": n_starts,
            "search_box": "training box (home +- 45 deg)",
            "gross_failure": GROSS_RULE,
            "error": "|fk(completed angles) - target| of the wrist centre; NRMS = RMS error / "
                     "RMS distance of targets from their mean"},
        "results": results, "peers": peer_rows, "paper": PAPER,
        "goals": _goals(results, peer_rows),
    }


COLUMNS = [("nodes", "nodes", "d"), ("spacing", "spacing", "s"), ("mean_mm", "mean_mm", ".3f"),
           ("rms_mm", "rms_mm", ".3f"), ("max_mm", "max_mm", ".3f"), ("nrms", "nrms", ".5f"),
           ("gross_failures_before", "gross(1 start)", "d"),
           ("gross_failures", f"gross({N_STARTS} starts)", "d"), ("paper", "paper", "s")]
PEER_COLUMNS = [("method", "peer", "s"), ("train_samples", "samples", "d"),
                ("spacing", "sample set", "s"), ("mean_mm", "mean_mm", ".3f"),
                ("rms_mm", "rms_mm", ".3f"), ("max_mm", "max_mm", ".3f"), ("nrms", "nrms", ".5f"),
                ("failures", "fails>1mm", "d"), ("seconds_per_query", "s/query", ".2e")]


def _paper_cell(row: dict) -> str:
    n, s = row["nodes"], row["spacing"]
    base = PAPER.get(str(n))
    text = f"RMS {base['rms_mm']:g} mm, NRMS {base['nrms']:g}" if base else ""
    later = PAPER["later"].get(f"{n} {s}")
    if later:
        text += f"; later {later['mean_mm']:g} mm mean, NRMS {later['nrms']:g}"
    return text


def format_table(result: dict) -> str:
    """Our PSOM rows beside the paper's figures, then the peers and the goals."""
    title = (f"puma-position: {result['setup']['targets']} random targets, seed "
             f"{result['setup']['seed']} (errors by forward kinematics of completed angles)")
    return format_report(result, title, _paper_cell, COLUMNS, PEER_COLUMNS)


def plot(result: dict, path: str) -> None:
    """Mean and max error per PSOM and per learned peer (log scale), one panel per node count."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    counts = sorted({r["nodes"] for r in result["results"]})
    fig, axes = plt.subplots(1, len(counts), figsize=(6 * len(counts), 4.5), squeeze=False)
    for ax, n in zip(axes[0], counts, strict=True):
        rows = [r for r in result["results"] if r["nodes"] == n]
        labels = [f"PSOM {r['spacing']}" for r in rows]
        means, maxes = [r["mean_mm"] for r in rows], [r["max_mm"] for r in rows]
        for method in dict.fromkeys(p["method"] for p in result["peers"]):
            cand = [p for p in result["peers"] if p["method"] == method
                    and p["train_samples"] in (n, 0)]
            if cand:
                best = min(cand, key=lambda p: p["mean_mm"])
                labels.append(method)
                means.append(best["mean_mm"])
                maxes.append(best["max_mm"])
        x = np.arange(len(labels))
        ax.bar(x - 0.2, means, 0.4, label="mean")
        ax.bar(x + 0.2, maxes, 0.4, label="max")
        ax.set_yscale("log")
        ax.set_xticks(x, labels, rotation=35, ha="right")
        ax.set_ylabel("positioning error [mm]")
        ax.set_title(f"{n} samples ({round(n ** (1 / 3))}^3 PSOM) vs peers")
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
