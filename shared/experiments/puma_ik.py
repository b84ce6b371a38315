"""PUMA 6-axis inverse kinematics with orientation: the 3^6-node PSOM of paper section 6.

The PSOM embeds the 15-D ``(theta1..theta6, x, y, z, ax, ay, az, nx, ny, nz)``; given the 9
pose components (weight 1 each, eq. 11) it completes the 6 angles. 200 random poses inside
the training box (home +- 45 deg). Errors by forward kinematics of the completed angles:
wrist-centre position (mm, NRMS), approach and normal vectors (NRMS of the vector error).

Spacings: equidistant (paper), Chebyshev (C-PSOM) and our inset (10 % per side, chosen on
validation poses of another seed). Peers: kNN, MLP, GP and GMR trained on the 729 samples of
one PSOM (pose -> angles), and pybullet's ``calculateInverseKinematics`` with target position
and orientation on the generated URDF.
"""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from sensorimotor.experiments.regression_peers import PEER_METHODS
from sensorimotor.experiments.robot_common import (
    format_report,
    ik_params,
    nrms,
    pybullet_variants,
    run_peers,
    search_rows,
    selected_row,
)
from sensorimotor.kinematics import puma
from sensorimotor.kinematics.bullet import BulletArm
from sensorimotor.models.builtin import PUMA_IK_INSET, puma_ik
from sensorimotor.psom import PSOM

DESCRIPTION = "PUMA 6-axis IK with orientation: 3^6 PSOM in 15-D (Fig. 7) vs peers and pybullet"
N_TARGETS = 200
N_STARTS = 3
GROSS_FLOOR_M = 1e-3
GROSS_RULE = ("position error > 2x and residual above those of the same PSOM started at the "
              "true angles, and error > 1 mm; 'before' = one start, node hull + 10 % box")
ORIENTATION_FAILURE = 1e-2  # |delta a| or |delta n| above this counts as a pybullet failure
PAPER = {
    "source": "paper section 6 / Fig. 7; later figures from the PSOM monograph (1996-97)",
    "729": {"position_nrms": 0.06},
    "later": {
        "equidistant": {"position_mean_mm": 19.0, "position_nrms": 0.055,
                        "approach_nrms": 0.055, "normal_nrms": 0.057},
        "chebyshev": {"position_mean_mm": 12.0, "position_nrms": 0.033,
                      "approach_nrms": 0.035, "normal_nrms": 0.035},
    },
    "goals": "position NRMS <= 0.03 with 729 samples; PSOM error below half of the best "
             "learned peer's",
}


def pose_stats(q: np.ndarray, targets: np.ndarray) -> tuple[dict, np.ndarray]:
    """Row keys for completed angles ``q`` (B, 6) against 15-D targets (B, 15).

    Returns the dict and the position errors (B,) in metres.
    """
    pose = puma.fk(q)
    ep = np.linalg.norm(pose.position - targets[:, 6:9], axis=1)
    ea = np.linalg.norm(pose.approach - targets[:, 9:12], axis=1)
    en = np.linalg.norm(pose.normal - targets[:, 12:15], axis=1)
    stats = {
        "position_mean_mm": float(ep.mean() * 1e3),
        "position_rms_mm": float(np.sqrt(np.mean(ep**2)) * 1e3),
        "position_nrms": nrms(ep, targets[:, 6:9]),
        "approach_nrms": nrms(ea, targets[:, 9:12]),
        "normal_nrms": nrms(en, targets[:, 12:15]),
        "max_mm": float(ep.max() * 1e3),
        "orientation_max": float(np.maximum(ea, en).max()),
    }
    return stats, ep


def _complete(psom: PSOM, targets: np.ndarray, n_starts: int,
              S0=None) -> tuple[np.ndarray, np.ndarray]:
    """Completed angles (B, 6) and residuals (B,)."""
    X = targets.copy()
    X[:, :6] = np.nan
    b = psom.complete_batch(X, S0=S0, n_starts=n_starts)
    return b.x[:, :6], b.residual


def _psom_row(spacing: str, q_true: np.ndarray, targets: np.ndarray, n_starts: int,
              n: int = 3) -> tuple[dict, PSOM, np.ndarray]:
    psom = puma_ik(n=n, spacing=spacing)
    q, search = search_rows(psom, _complete, lambda q, t: pose_stats(q, t)[1], q_true, targets,
                            n_starts, GROSS_FLOOR_M)
    row = {
        "nodes": int(n**6), "spacing": spacing, **pose_stats(q, targets)[0],
        "inset": PUMA_IK_INSET if spacing == "inset" else None, "n_starts": n_starts,
        **search,
    }
    return row, psom, q


def pybullet_rows(q_true: np.ndarray, targets: np.ndarray) -> list[dict]:
    """pybullet IK to position and orientation from the home pose (tuned and default)."""
    rotations = puma.rotation(q_true)
    rows = []
    with BulletArm("puma560") as arm:
        for method, settings in pybullet_variants():
            q, per_solve = arm.ik(targets[:, 6:9], puma.HOME, rotations, settings)
            stats, ep = pose_stats(q, targets)
            pose = puma.fk(q)
            eo = np.maximum(np.linalg.norm(pose.approach - targets[:, 9:12], axis=1),
                            np.linalg.norm(pose.normal - targets[:, 12:15], axis=1))
            rows.append({
                "method": method, "label": "pybullet calculateInverseKinematics (knows the model)",
                "train_samples": 0, **stats,
                "failures": int(np.sum((ep > GROSS_FLOOR_M) | (eo > ORIENTATION_FAILURE))),
                "failure_rule": "position error > 1 mm or |delta a|, |delta n| > 0.01",
                "seconds_per_query": per_solve, "params": ik_params(settings),
            })
    return rows


def _goals(results: list[dict], peers: list[dict]) -> list[dict]:
    chosen = selected_row(results)
    goals = [{"goal": "position NRMS <= 0.03 with 729 samples",
              "measured": chosen["position_nrms"], "spacing": chosen["spacing"],
              "met": chosen["nodes"] <= 729 and chosen["position_nrms"] <= 0.03}]
    learned = [p for p in peers if p["train_samples"] > 0]
    if learned:
        peer = min(learned, key=lambda p: p["position_nrms"])
        goals.append({"goal": "PSOM position NRMS below half of the best learned peer's",
                      "measured": chosen["position_nrms"], "peer": peer["method"],
                      "peer_position_nrms": peer["position_nrms"],
                      "met": chosen["position_nrms"] < 0.5 * peer["position_nrms"]})
    return goals


def run(*, seed: int = 0, progress: bool = True, n_targets: int = N_TARGETS, n: int = 3,
        spacings=("equidistant", "chebyshev", "inset"), n_starts: int = N_STARTS,
        peers=PEER_METHODS, peer_sample_sets=("inset",), pybullet: bool = True) -> dict:
    """Run the experiment; see the module docstring. Returns the result document.

    ``peer_sample_sets`` names the spacings whose samples the learned peers are trained on
    (default: the inset set of our best PSOM; each set costs a few minutes of GP and MLP).
    """
    rng = np.random.default_rng(seed)
    q_true = puma.sample_joints(n_targets, rng)
    targets = puma.embed(q_true)
    results, peer_rows, completed = [], [], {}
    for spacing in tqdm(spacings, desc="puma-ik", disable=not progress):
        row, psom, q = _psom_row(spacing, q_true, targets, n_starts, n)
        results.append(row)
        completed[spacing] = q
        if spacing in peer_sample_sets:
            W = psom.prototypes_
            peer_rows += run_peers(W[:, 6:], W[:, :6], targets[:, 6:],
                                   lambda q: pose_stats(q, targets)[0], peers, seed,
                                   {"spacing": spacing}, progress)
    if pybullet:
        peer_rows += pybullet_rows(q_true, targets)
    chosen = selected_row(results)["spacing"]  # chosen on validation poses, not on these
    achieved = puma.fk(completed[chosen]).position
    return {
        "experiment": "puma-ik",
        "setup": {"seed": seed, "targets": n_targets, "nodes_per_axis": n,
                  "target_box_deg": np.rad2deg(puma.RANGES).tolist(), "n_starts": n_starts,
                  "weights": "1 on x, y, z, ax..nz; 0 on the angles",
                  "search_box": "training box (home +- 45 deg)",
                  "gross_failure": GROSS_RULE,
                  "error": "forward kinematics of the completed angles against the target "
                           "pose; NRMS = RMS error / RMS distance of targets from their mean"},
        "results": results, "peers": peer_rows, "paper": PAPER,
        "goals": _goals(results, peer_rows),
        "figure": {"spacing": chosen, "targets": targets[:, 6:9].tolist(),
                   "achieved": achieved.tolist()},
    }


COLUMNS = [("nodes", "nodes", "d"), ("spacing", "spacing", "s"),
           ("position_mean_mm", "pos_mean_mm", ".2f"), ("position_nrms", "pos_nrms", ".4f"),
           ("approach_nrms", "a_nrms", ".4f"), ("normal_nrms", "n_nrms", ".4f"),
           ("max_mm", "max_mm", ".1f"), ("gross_failures_before", "gross(1 start)", "d"),
           ("gross_failures", f"gross({N_STARTS} starts)", "d"), ("paper", "paper", "s")]
PEER_COLUMNS = [("method", "peer", "s"), ("train_samples", "samples", "d"),
                ("position_mean_mm", "pos_mean_mm", ".3f"), ("position_nrms", "pos_nrms", ".4f"),
                ("approach_nrms", "a_nrms", ".4f"), ("normal_nrms", "n_nrms", ".4f"),
                ("max_mm", "max_mm", ".1f"), ("failures", "failures", "d"),
                ("seconds_per_query", "s/query", ".2e")]


def _paper_cell(row: dict) -> str:
    text = f"NRMS {PAPER['729']['position_nrms']:g}" if row["nodes"] == 729 else ""
    later = PAPER["later"].get(row["spacing"])
    if later:
        text += (f"; later {later['position_mean_mm']:g} mm / {later['position_nrms']:g}, "
                 f"a {later['approach_nrms']:g}, n {later['normal_nrms']:g}")
    return text


def format_table(result: dict) -> str:
    """Our PSOM rows beside the paper's figures, then the peers and the goals."""
    title = (f"puma-ik: {result['setup']['targets']} random poses, seed "
             f"{result['setup']['seed']} (errors by forward kinematics of completed angles)")
    return format_report(result, title, _paper_cell, COLUMNS, PEER_COLUMNS)


def plot(result: dict, path: str, magnify: float = 5.0) -> None:
    """Fig. 7: error crosses at the targets (top and side view), errors magnified."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_data = result["figure"]
    t = np.asarray(fig_data["targets"])
    a = np.asarray(fig_data["achieved"])
    tip = t + magnify * (a - t)
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    for ax, (i, j), name in zip(axes, ((0, 1), (0, 2)), ("top view (x, y)", "side view (x, z)"),
                                strict=True):
        ax.plot(t[:, i], t[:, j], "+", color="tab:blue", ms=7, label="target")
        ax.plot(tip[:, i], tip[:, j], "x", color="tab:red", ms=5,
                label=f"reached (error x{magnify:g})")
        for k in range(len(t)):
            ax.plot([t[k, i], tip[k, i]], [t[k, j], tip[k, j]], color="tab:red", lw=0.7)
        ax.set_xlabel("xyz"[i] + " [m]")
        ax.set_ylabel("xyz"[j] + " [m]")
        ax.set_aspect("equal")
        ax.set_title(name)
        ax.grid(alpha=0.3)
    shown = selected_row(result["results"], fig_data["spacing"])
    axes[0].legend(loc="best", fontsize=8)
    fig.suptitle(f"PUMA 6-axis IK, {shown['nodes']}-node PSOM ({shown['spacing']} nodes): "
                 f"position NRMS {shown['position_nrms']:.3f}, mean "
                 f"{shown['position_mean_mm']:.1f} mm, {len(t)} poses")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
