"""The zoom cascade's validation protocol: the baseline the variants in
``docs/zoom-validation.md`` were compared with (the default of their time: the figures
before the 40 x 40 stage's HOG are those of the four-deviation default).

The defaults of :class:`~sensorimotor.zoom.ZoomConfig` were chosen on hands that
``reproduce zoom`` never sees: training sets of 50 rendered hands from seeds 9101-9103,
scored on 500 validation hands of seed 9200 (index fingertip, visible), and a learning
curve on nested training sets of seeds 9111-9113 (the first n hands of each, n = 50 to
200). The spread between training sets (about +-0.03 within 3 px) is why a variant had to
gain more than that to be adopted. ``seed`` is the cascade's own seed (training jitter,
augmentation, k-means); the data seeds are the protocol's and stay fixed.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from sensorimotor.experiments.goals import goal_lines
from sensorimotor.experiments.zoom import GOALS, PAPER, error_stats
from sensorimotor.hand import render_dataset
from sensorimotor.zoom import ZoomCascade, ZoomConfig

DESCRIPTION = ("the zoom cascade's validation protocol (the baseline of docs/zoom-validation.md):"
               " 3 training sets of 50 hands and 3 nested learning curves up to 200 hands, on "
               "500 validation hands")


@dataclass(frozen=True)
class ZoomValidationConfig:
    """Seeds and sizes of the protocol.

    Attributes
    ----------
    train_seeds : seeds of the training sets of ``train_images`` hands each.
    curve_seeds : seeds of the nested training sets of the learning curve.
    curve_sizes : training sizes of the learning curve (the first n hands of each set).
    validation_seed, validation_images : the validation hands.
    finger : the landmark (1 = index).
    cascade : the :class:`ZoomConfig` under test.
    """

    train_seeds: tuple[int, ...] = (9101, 9102, 9103)
    curve_seeds: tuple[int, ...] = (9111, 9112, 9113)
    curve_sizes: tuple[int, ...] = (50, 75, 100, 125, 150, 200)
    train_images: int = 50
    validation_seed: int = 9200
    validation_images: int = 500
    finger: int = 1
    cascade: ZoomConfig = field(default_factory=ZoomConfig)


def run(*, seed: int = 0, progress: bool = True,
        config: ZoomValidationConfig | None = None) -> dict:
    """Run the protocol with cascade seed ``seed``; returns the result document."""
    cfg = config or ZoomValidationConfig()
    with threadpool_limits(limits=1):  # as reproduce zoom: one core, no BLAS oversubscription
        return _run(seed, progress, cfg)


def _run(seed: int, progress: bool, cfg: ZoomValidationConfig) -> dict:
    need = (cfg.finger,)
    validation = render_dataset(cfg.validation_images, cfg.validation_seed,
                                require_visible=need, progress=progress)
    jobs = [("training set", s, cfg.train_images) for s in cfg.train_seeds]
    jobs += [("learning curve", s, n) for s in cfg.curve_seeds for n in cfg.curve_sizes]
    sets = {s: render_dataset(max(n for _, t, n in jobs if t == s), s, require_visible=need,
                              progress=progress)
            for s in dict.fromkeys(t for _, t, _ in jobs)}
    rows = []
    for kind, s, n in tqdm(jobs, disable=not progress, desc="zoom validation", leave=False):
        train = sets[s]
        t0 = time.perf_counter()
        cascade = ZoomCascade(cfg.cascade, random_state=seed).fit(
            train.images[:n], train.tips[:n, cfg.finger])
        fit_s = time.perf_counter() - t0
        errors = np.linalg.norm(cascade.predict(validation.images)
                                - validation.tips[:, cfg.finger], axis=1)
        rows.append({"kind": kind, "train_seed": s, "train_images": n,
                     "validation_images": len(validation.images), **error_stats(errors),
                     "fit_s": fit_s})
    summary = summarise(rows)
    return {
        "experiment": "zoom-validation",
        "results": rows,
        "peers": [],
        "summary": summary,
        "goals": _goals(summary, cfg.train_images),
        "paper": PAPER,
        "config": {**asdict(cfg), "cascade_seed": seed},
    }


def summarise(rows: list[dict]) -> dict:
    """Means over the training sets: at the training-set size, and per learning-curve size
    (with the smallest size whose mean meets the within-3-px goal, or None)."""
    sets = [r for r in rows if r["kind"] == "training set"]
    sizes = sorted({r["train_images"] for r in rows if r["kind"] == "learning curve"})
    curve = {"train_images": sizes, "within_3px": [], "median_px": [], "per_set": []}
    for n in sizes:
        at = [r for r in rows if r["kind"] == "learning curve" and r["train_images"] == n]
        curve["within_3px"].append(float(np.mean([r["within_3px"] for r in at])))
        curve["median_px"].append(float(np.mean([r["median_px"] for r in at])))
        curve["per_set"].append([r["within_3px"] for r in at])
    meets = [n for n, w in zip(sizes, curve["within_3px"], strict=True)
             if w >= GOALS["within_3px"]]
    curve["first_train_size_meeting_goal"] = meets[0] if meets else None
    return {
        "training_sets": {
            "within_3px": float(np.mean([r["within_3px"] for r in sets])) if sets else None,
            "median_px": float(np.mean([r["median_px"] for r in sets])) if sets else None,
            "per_set": [r["within_3px"] for r in sets],
        },
        "learning_curve": curve,
    }


def _goals(summary: dict, n: int) -> list[dict]:
    """The zoom goals on the validation hands: the mean over the training sets."""
    sets = summary["training_sets"]
    if sets["within_3px"] is None:
        return []
    return [
        {"goal": f"median <= {GOALS['median_px']} px ({n} train, validation mean)",
         "measured": sets["median_px"], "met": sets["median_px"] <= GOALS["median_px"]},
        {"goal": f">= {GOALS['within_3px']:.0%} within 3 px ({n} train, validation mean)",
         "measured": sets["within_3px"], "met": sets["within_3px"] >= GOALS["within_3px"]},
    ]


def format_table(result: dict) -> str:
    """Plain text: each training set, the mean learning curve with its spread, the goals."""
    lines = ["zoom cascade, validation protocol (index fingertip, "
             f"{result['results'][0]['validation_images']} validation hands, seed "
             f"{result['config']['validation_seed']}; cascade seed "
             f"{result['config']['cascade_seed']})",
             f"{'':<16}{'seed':>6}{'train':>7}{'median':>8}{'p90':>7}{'<=3px':>7}{'fit s':>7}"]
    for r in result["results"]:
        lines.append(f"{r['kind']:<16}{r['train_seed']:>6}{r['train_images']:>7}"
                     f"{r['median_px']:>8.2f}{r['p90_px']:>7.2f}{r['within_3px']:>7.3f}"
                     f"{r['fit_s']:>7.1f}")
    sets, curve = result["summary"]["training_sets"], result["summary"]["learning_curve"]
    if sets["within_3px"] is not None:
        lines.append(f"training sets: within 3 px {sets['within_3px']:.3f} (per set "
                     + " ".join(f"{w:.2f}" for w in sets["per_set"])
                     + f"), median {sets['median_px']:.2f} px")
    for n, w, m, per in zip(curve["train_images"], curve["within_3px"], curve["median_px"],
                            curve["per_set"], strict=True):
        lines.append(f"learning curve {n:>4} train: within 3 px {w:.3f} ("
                     + " ".join(f"{p:.2f}" for p in per) + f"), median {m:.2f} px")
    first = curve["first_train_size_meeting_goal"]
    lines.append("the 90 % goal is first met (mean of the sets) at "
                 + (f"{first} training images" if first else "none of these sizes"))
    lines += goal_lines(result["goals"])
    return "\n".join(lines)


def plot(result: dict, path: str) -> None:
    """Within 3 px against training size: each learning curve, their mean, the goal."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    curves = [r for r in result["results"] if r["kind"] == "learning curve"]
    for s in dict.fromkeys(r["train_seed"] for r in curves):
        rs = [r for r in curves if r["train_seed"] == s]
        ax.plot([r["train_images"] for r in rs], [r["within_3px"] for r in rs], "o-", ms=3,
                lw=0.8, alpha=0.6, label=f"training set {s}")
    curve = result["summary"]["learning_curve"]
    ax.plot(curve["train_images"], curve["within_3px"], "k-", lw=2, label="mean")
    sets = [r for r in result["results"] if r["kind"] == "training set"]
    ax.plot([r["train_images"] for r in sets], [r["within_3px"] for r in sets], "s",
            color="tab:red", ms=5,
            label="training sets " + ", ".join(str(r["train_seed"]) for r in sets))
    ax.axhline(GOALS["within_3px"], color="gray", ls=":", lw=0.8)
    ax.set_xlabel("training images")
    ax.set_ylabel("within 3 px of the index tip (goal dotted)")
    ax.set_title("zoom cascade on validation hands", fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
