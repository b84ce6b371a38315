"""The picture of a reach demo run: what the camera saw, what vision found, where the arms went.

Top left: the first camera frame with each detection's ROI, fixation point and class.
Top right: the table seen from above, turned like the camera image (world x up, y to
the left): true positions (x), vision's estimates (o), the tools reached (+) and the
arms' links at each reached pose, drawn from the joints by the kinematic model placed
like the simulator's arm (base pose, scale).
Bottom: camera frames taken with the arm settled above each object.
"""

from __future__ import annotations

from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sensorimotor.kinematics import puma, redundant_arm  # noqa: E402

ARM_COLOURS = {"puma": "tab:orange", "redundant": "tab:purple"}


def link_points(arm: Any, joints: list[float]) -> np.ndarray:
    """Joint origins and tool of ``arm`` (an :class:`~.reach.ArmFrame`) in the world, (k, 3)."""
    q = np.asarray(joints, float)
    if arm.urdf == "puma560":
        local = puma.dh_transforms(q)[:, :3, 3]
    else:
        local = redundant_arm.link_points(q)
    return (local * arm.scale) @ arm.rotation.T + arm.base


def plot(result: dict[str, Any], demo: Any, path: str) -> None:
    snaps = demo.snapshots[:10]
    cols = max(len(snaps), 2)
    fig = plt.figure(figsize=(max(12, 1.6 * cols), 9.5))
    grid = fig.add_gridspec(2, cols, height_ratios=[3.2, 1])
    _camera_panel(fig.add_subplot(grid[0, :cols // 2]), demo.first_view)
    _top_view(fig.add_subplot(grid[0, cols // 2:]), result, demo)
    for i, snap in enumerate(snaps):
        ax = fig.add_subplot(grid[1, i])
        ax.imshow(snap["image"])
        r = next((r for r in result["results"] if r["arm"] == snap["arm"]
                  and r["object"] == snap["object"]), {})
        ax.set_title(f"{snap['arm']}: {r.get('class', '?')}\n"
                     f"{r.get('reach_error_mm') or float('nan'):.1f} mm", fontsize=8)
        ax.axis("off")
    s = result["summary"]
    fig.suptitle(f"reach demo: {s['named_correctly']}/{s['completed']} named, "
                 f"{s['reached_within_10mm']}/{s['completed']} within 10 mm (max "
                 f"{s['reach_error_mm_max'] or float('nan'):.1f} mm), latency p50 "
                 f"{s['latency_ms_p50']:.0f} ms")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _camera_panel(ax, view: dict[str, Any] | None) -> None:
    if view is None or view.get("image") is None:
        ax.text(0.5, 0.5, "no camera frame", ha="center")
        ax.axis("off")
        return
    ax.imshow(view["image"])
    for d in view["vision"]["objects"]:
        x0, y0, x1, y1 = d["roi"]
        ax.add_patch(plt.Rectangle((x0 - 0.5, y0 - 0.5), x1 - x0 + 1, y1 - y0 + 1, fill=False,
                                   ec="white", lw=1))
        ax.plot(d["fixation"]["u"], d["fixation"]["v"], "w+", ms=8)
        ax.text(x0, y0 - 2, f"{d['class']} {d['confidence']:.2f}", color="white", fontsize=8)
    ax.set_title(f"camera frame {view['vision']['sequence']}: vision's detections")
    ax.axis("off")


def _top_view(ax, result: dict[str, Any], demo: Any) -> None:
    truth = np.array([t["position"] for t in result["scene"]])
    ax.add_patch(plt.Rectangle((-0.5, -0.25), 1.0, 1.5, color="0.85", zorder=0))
    ax.plot(truth[:, 1], truth[:, 0], "kx", ms=9, label="true position")
    for t in result["scene"]:
        ax.annotate(t["class"], t["position"][1::-1], xytext=(6, 6), textcoords="offset points",
                    fontsize=8)
    for name, arm in demo.arms.items():
        colour = ARM_COLOURS.get(name, "tab:blue")
        rows = [r for r in result["results"] if r["arm"] == name and r.get("tool")]
        for k, r in enumerate(rows):
            pts = link_points(arm, r["joints"])
            ax.plot(pts[:, 1], pts[:, 0], "-", color=colour, alpha=0.5, lw=1.5,
                    label=f"{name} reached poses" if k == 0 else None)
            ax.plot(*r["tool"][1::-1], "+", color=colour, ms=10, mew=2)
            ax.plot(*r["estimate"][1::-1], "o", mfc="none", mec="tab:green", ms=8,
                    label="vision estimate" if (k == 0 and name == next(iter(demo.arms)))
                    else None)
        ax.plot(*arm.base[1::-1], "s", color=colour, ms=8, label=f"{name} base")
    ax.set_aspect("equal")
    ax.set_xlim(0.35, -0.45)  # y grows to the left, as in the camera image
    ax.set_ylim(-0.2, 0.8)
    ax.set_xlabel("y (m)")
    ax.set_ylabel("x (m)")
    ax.set_title("table from above: truth, estimates, tools (+) and links")
    ax.legend(loc="upper left", fontsize=7)
