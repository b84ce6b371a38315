"""Hand posture from four fingertips by a 3^5 PSOM in the reverse direction (paper §7, Fig. 10).

500 random test hands, posture parameters drawn uniformly from the hand model's range (the
box the grid spans). The PSOM (:mod:`sensorimotor.posture`, 243 samples of the forward
transform, 13-D) estimates each posture from the four fingertips thumb, index, middle and
little, given three ways: exactly; with 1 px Gaussian noise per coordinate; and as located
by the neural-zooming cascade (:mod:`sensorimotor.zoom`) in the rendered 80 x 80 image,
the full image-to-posture pipeline.

Measures per hand: the reprojection error (the estimated posture through the hand model's
projection, mean distance of its four tips to the observed ones, px; the projection agrees
with the rendered images, see the hand tests), the same against the true tips, the 3-D
error of all five fingertips (mm) and the parameter errors. Gross failures by the issue's
rule: mean reprojection error > 5 px (``outlier_rate``). Because the near-mirror posture
(pitch tilted the other way) projects almost the same tips, a wrong posture can reproject
within 1-2 px; ``wrong_posture_rate`` counts hands whose five fingertips are more than
20 mm off in 3-D, and ``search_failure_rate`` (PSOM only) the wrong postures whose
residual is worse than that of the same PSOM started at the true posture: the local
minima the paper blames for its outliers. Both rules are the same for every method.

Peers on the same 243 samples, trained directly in the inverse direction (8 tip
coordinates -> 5 parameters): Gaussian mixture regression and k-nearest neighbours; and
the PSOM with a single start. Floors: the same PSOM started at the true posture, and the
hand model itself fitted by least squares from the true posture (what four tips allow).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.optimize import least_squares
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from sensorimotor.experiments.regression_peers import METHOD_LABELS, fit_predict
from sensorimotor.hand import HandRenderer, sample_params
from sensorimotor.posture import (
    DIMS,
    ENSEMBLE_INSETS,
    INSET,
    PARAM_DIMS,
    TIP_FINGERS,
    TIP_NAMES,
    WRONG_POSTURE_MM,
    PostureEstimator,
    grid_nodes,
    hand_posture_psom,
    observed_tips,
    param_errors,
    posture_box,
    reprojection_error,
    tip_error_3d,
)
from sensorimotor.psom import PSOM
from sensorimotor.zoom import ZoomCascade, ZoomConfig

DESCRIPTION = ("hand posture from four fingertips: 3^5 PSOM in 13-D, reverse direction, "
               "exact / noisy / zoom-located tips, multi-start vs local minima (Fig. 10)")
OUTLIER_PX = 5.0
INPUTS = ("exact", "noise_1px", "zoom_locator")
PAPER = {
    "source": "paper section 7 / Fig. 10",
    "setup": "5-D manifold (3 basis-posture weights, 2 rotations), 13-D embedding with four "
             "fingertips, 3^5 = 243 rendered samples",
    "accuracy": "a few pixel positions",
    "gross_outliers": 0.03,
    "remedy_suggested": "several PSOMs trained on different data sets",
}
GOALS = {"exact": {"outlier_rate": 0.005, "median_px": 1.0}, "zoom_locator": {"outlier_rate": 0.01}}


@dataclass(frozen=True)
class HandPostureConfig:
    """Sizes and choices of the experiment.

    Attributes
    ----------
    tests : test hands.
    noise_px : standard deviation of the Gaussian noise per tip coordinate (px).
    remedy, n_starts : the estimator of the ``results`` (see :mod:`sensorimotor.posture`).
    remedies : ``(remedy, n_starts)`` pairs compared in ``remedies``.
    locator_train_images : rendered hands the fingertip cascade is trained on.
    cascade : the cascade's configuration.
    peers : learned peers (names of :mod:`~sensorimotor.experiments.regression_peers`).
    sheet_typical : typical cases on the Fig. 10 sheet.
    """

    tests: int = 500
    noise_px: float = 1.0
    remedy: str = "multistart"
    n_starts: int = 8
    remedies: tuple[tuple[str, int], ...] = (("single", 1), ("multistart", 2), ("multistart", 4),
                                             ("multistart", 8), ("restart", 8),
                                             ("ensemble", 1))
    locator_train_images: int = 1000
    cascade: ZoomConfig = field(default_factory=ZoomConfig)
    peers: tuple[str, ...] = ("gmr", "knn")
    sheet_typical: int = 5


# ----------------------------------------------------------------------------- data
def _data(seed: int, cfg: HandPostureConfig, progress: bool) -> dict:
    """Test postures, their tips three ways, rendered test images, and the locator's output."""
    base = seed * 1000 + 800
    truth = sample_params(cfg.tests, rng=base + 1, placement=False)
    train_params = sample_params(cfg.locator_train_images, rng=base + 2, placement=False)
    with HandRenderer() as renderer:
        test = renderer.render_batch(truth, progress=progress)
        train = renderer.render_batch(train_params, progress=progress)
    tips = observed_tips(truth)
    noise = np.random.default_rng(base + 3).normal(scale=cfg.noise_px, size=tips.shape)
    t0 = time.perf_counter()
    # No visibility mask: the posture needs every tip, so the cascade also learns where a
    # hidden tip is from the rest of the hand (labels are exact either way).
    cascade = ZoomCascade(cfg.cascade, random_state=seed, progress=progress).fit(
        train.images, train.tips[:, list(TIP_FINGERS)])
    fit_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    located = cascade.predict(test.images)
    rate = len(test.images) / (time.perf_counter() - t0)
    visible = test.visible[:, list(TIP_FINGERS)]
    err = np.linalg.norm(located - tips, axis=2)
    locator = {"train_images": cfg.locator_train_images, "fit_s": fit_s, "images_per_s": rate,
               "train_seed": base + 2,
               "per_tip": [{"finger": name, "median_px": float(np.median(err[:, j])),
                            "p90_px": float(np.percentile(err[:, j], 90)),
                            "over_5px": float(np.mean(err[:, j] > 5)),
                            "visible": float(visible[:, j].mean()),
                            "hidden_median_px": (float(np.median(err[~visible[:, j], j]))
                                                 if (~visible[:, j]).any() else None)}
                           for j, name in enumerate(TIP_NAMES)]}
    return {"truth": truth, "tips": tips, "images": test.images, "locator": locator,
            "inputs": {"exact": tips, "noise_1px": tips + noise, "zoom_locator": located},
            "seeds": {"test": base + 1, "locator_train": base + 2, "noise": base + 3}}


# ----------------------------------------------------------------------------- scoring
def score(estimate: np.ndarray, truth: np.ndarray, observed: np.ndarray, tips: np.ndarray,
          residual: np.ndarray | None = None,
          attainable_residual: np.ndarray | None = None) -> tuple[dict, dict]:
    """Row keys for estimated postures (B, 5) and per-hand errors.

    Parameters
    ----------
    estimate, truth : arrays, shape (B, 5)
    observed, tips : arrays, shape (B, 4, 2), the observation and the true tips.
    residual, attainable_residual : arrays, shape (B,), optional (PSOM only): the search's
        residual and that of the same PSOM started at the true posture.
    """
    rep = reprojection_error(estimate, observed)
    rep_true = reprojection_error(estimate, tips)
    e3 = tip_error_3d(estimate, truth)
    pe = param_errors(estimate, truth)
    wrong = e3 > WRONG_POSTURE_MM
    row = {
        "tests": len(truth),
        "median_px": float(np.median(rep)), "mean_px": float(rep.mean()),
        "p90_px": float(np.percentile(rep, 90)), "max_px": float(rep.max()),
        "outlier_rate": float(np.mean(rep > OUTLIER_PX)),
        "param_rmse": float(np.sqrt(np.mean(pe**2))),
        "param_rmse_by_name": _natural_rmse(estimate, truth),
        "true_tips_median_px": float(np.median(rep_true)),
        "true_tips_p90_px": float(np.percentile(rep_true, 90)),
        "true_tips_outlier_rate": float(np.mean(rep_true > OUTLIER_PX)),
        "tip_error_3d_median_mm": float(np.median(e3)),
        "tip_error_3d_p90_mm": float(np.percentile(e3, 90)),
        "wrong_posture_rate": float(np.mean(wrong)),
    }
    if residual is not None and attainable_residual is not None:
        worse = residual > attainable_residual * (1 + 1e-6) + 1e-9
        row["search_failure_rate"] = float(np.mean(wrong & worse))
    return row, {"reprojection": rep, "tip_error_3d": e3}


def _natural_rmse(estimate: np.ndarray, truth: np.ndarray) -> dict:
    """RMS error per parameter: weights as they are, roll and pitch in degrees."""
    err = np.asarray(estimate) - np.asarray(truth)
    err[:, 3:] = np.degrees(err[:, 3:])
    rms = np.sqrt(np.mean(err**2, axis=0))
    return {f"{n}{'_deg' if i >= 3 else ''}": float(v)
            for i, (n, v) in enumerate(zip(PARAM_DIMS, rms, strict=True))}


def _attainable(psom: PSOM, observed: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Residuals (B,) of the PSOM's search started at the true posture."""
    X = np.concatenate([np.full((len(truth), 5), np.nan), observed.reshape(len(truth), -1)], 1)
    return psom.complete_batch(X, S0=truth, n_starts=1).residual


# ----------------------------------------------------------------------------- methods
def _psom_rows(data: dict, cfg: HandPostureConfig, progress: bool) -> tuple[list, list, dict]:
    """Rows of every remedy on every input; the chosen one's estimates for the sheet."""
    psom = hand_posture_psom()
    attainable = {k: _attainable(psom, obs, data["truth"]) for k, obs in data["inputs"].items()}
    remedies, results, estimates = [], [], {}
    pairs = list(dict.fromkeys([*cfg.remedies, (cfg.remedy, cfg.n_starts), ("single", 1)]))
    for remedy, k in tqdm(pairs, desc="remedies", disable=not progress, leave=False):
        est = PostureEstimator(remedy, n_starts=k).fit(None if remedy == "ensemble" else psom)
        for name, obs in data["inputs"].items():
            t0 = time.perf_counter()
            out = est.estimate(obs)
            seconds = (time.perf_counter() - t0) / len(obs)
            row, _ = score(out.params, data["truth"], obs, data["tips"], out.residual,
                           attainable[name])
            row = {"input": name, "method": _label(remedy, k), "remedy": remedy,
                   "n_starts": k, "train_samples": est.samples, **row,
                   "searches_per_query": float(out.searches.mean()),
                   "seconds_per_query": seconds}
            remedies.append(row)
            if (remedy, k) == (cfg.remedy, cfg.n_starts):
                results.append(row)
                estimates[name] = out.params
            if (remedy, k) == ("single", 1):
                estimates[f"single:{name}"] = out.params
    return results, remedies, estimates


def _label(remedy: str, k: int) -> str:
    return {"single": "PSOM, single start", "multistart": f"PSOM, {k} starts",
            "restart": f"PSOM, residual check + restart from {k}",
            "ensemble": f"ensemble of {len(ENSEMBLE_INSETS)} PSOMs, insets "
                        + ", ".join(f"{i:g}" for i in ENSEMBLE_INSETS)}[remedy]


def _peer_rows(data: dict, cfg: HandPostureConfig, seed: int, progress: bool) -> list[dict]:
    """GMR and kNN trained on the PSOM's 243 samples in the inverse direction."""
    psom = hand_posture_psom()
    W = psom.prototypes_
    box = posture_box()
    rows = []
    for method in tqdm(cfg.peers, desc="peers", disable=not progress, leave=False):
        for name, obs in data["inputs"].items():
            pred = fit_predict(method, W[:, 5:], W[:, :5], obs.reshape(len(obs), -1), seed)
            est = np.clip(pred.Y_pred, box[:, 0], box[:, 1])  # the truth is inside the box
            row, _ = score(est, data["truth"], obs, data["tips"])
            rows.append({"input": name, "method": method, "label": METHOD_LABELS[method],
                         "train_samples": pred.train_samples, **row,
                         "fit_seconds": pred.fit_seconds,
                         "seconds_per_query": pred.predict_seconds_per_query,
                         "params": pred.params})
    return rows


def _floor_rows(data: dict) -> list[dict]:
    """What this PSOM and what the hand model itself reach when started at the truth."""
    psom = hand_posture_psom(n_starts=1)
    box = posture_box()
    rows = []
    for name, obs in data["inputs"].items():
        X = np.concatenate([np.full((len(obs), 5), np.nan), obs.reshape(len(obs), -1)], 1)
        b = psom.complete_batch(X, S0=data["truth"])
        row, _ = score(b.x[:, :5], data["truth"], obs, data["tips"])
        rows.append({"input": name, "method": "PSOM started at the true posture", **row})
        fitted = np.array([_model_fit(o, t, box) for o, t in zip(obs, data["truth"],
                                                                 strict=True)])
        row, _ = score(fitted, data["truth"], obs, data["tips"])
        rows.append({"input": name, "method": "hand model least squares from the true posture "
                     "(knows the model)", **row})
    return rows


def _model_fit(obs: np.ndarray, start: np.ndarray, box: np.ndarray) -> np.ndarray:
    r = least_squares(lambda s: (observed_tips(s[None])[0] - obs).ravel(), start,
                      bounds=(box[:, 0], box[:, 1]), x_scale=box[:, 1] - box[:, 0])
    return r.x


# ----------------------------------------------------------------------------- run
def run(*, seed: int = 0, progress: bool = True,
        config: HandPostureConfig | None = None) -> dict:
    """Run the experiment; returns the result document."""
    cfg = config or HandPostureConfig()
    with threadpool_limits(limits=1):  # one core, and no BLAS oversubscription
        return _run(seed, progress, cfg)


def _run(seed: int, progress: bool, cfg: HandPostureConfig) -> dict:
    data = _data(seed, cfg, progress)
    results, remedies, estimates = _psom_rows(data, cfg, progress)
    peers = _peer_rows(data, cfg, seed, progress)
    single = [{**r, "method": "psom-single"} for r in remedies if r["remedy"] == "single"]
    return {
        "experiment": "hand-posture",
        "setup": _setup(cfg, seed, data),
        "results": results,
        "peers": peers + single,
        "remedies": remedies,
        "floors": _floor_rows(data),
        "locator": data["locator"],
        "paper": PAPER,
        "goals": _goals(results),
        "sheet": _sheet(data, estimates, cfg),
    }


def _setup(cfg: HandPostureConfig, seed: int, data: dict) -> dict:
    return {
        "seed": seed, "seeds": data["seeds"], "tests": cfg.tests, "noise_px": cfg.noise_px,
        "dims": DIMS, "fingertips": list(TIP_NAMES), "nodes_per_axis": 3, "samples": 243,
        "node_inset": INSET, "nodes": [n.tolist() for n in grid_nodes()],
        "posture_box": posture_box().tolist(), "remedy": cfg.remedy, "n_starts": cfg.n_starts,
        "outlier_rule": f"mean reprojection error over the four tips > {OUTLIER_PX:g} px",
        "wrong_posture_rule": f"mean 3-D error of the five fingertips > {WRONG_POSTURE_MM:g} mm",
        "search_failure_rule": "wrong posture and residual above that of the same PSOM "
                               "started at the true posture",
        "param_rmse": "RMS over hands and the five parameters of the error as a fraction of "
                      "each parameter's range",
        "reprojection": "hand model projection (sensorimotor.hand.fingertips) of the estimate "
                        "vs the observed tips; true_tips_* against the true tips",
        "locator": "zoom cascade (default ZoomConfig) trained on rendered hands of the same "
                   "posture range, neutral placement, all four tips labelled (hidden too)",
        "peer_outputs": "clipped to the posture box",
        "config": {k: v for k, v in asdict(cfg).items() if k != "cascade"},
    }


def _goals(results: list[dict]) -> list[dict]:
    by = {r["input"]: r for r in results}
    goals = []
    if "exact" in by:
        r = by["exact"]
        goals.append({"goal": "exact tips: outlier rate <= 0.5 % and median <= 1 px",
                      "outlier_rate": r["outlier_rate"], "median_px": r["median_px"],
                      "wrong_posture_rate": r["wrong_posture_rate"],
                      "met": r["outlier_rate"] <= 0.005 and r["median_px"] <= 1.0,
                      "met_with_wrong_postures": max(r["outlier_rate"],
                                                     r["wrong_posture_rate"]) <= 0.005
                      and r["median_px"] <= 1.0})
    if "zoom_locator" in by:
        r = by["zoom_locator"]
        goals.append({"goal": "full image pipeline: outlier rate <= 1 %",
                      "outlier_rate": r["outlier_rate"],
                      "wrong_posture_rate": r["wrong_posture_rate"],
                      "met": r["outlier_rate"] <= 0.01,
                      "met_with_wrong_postures": max(r["outlier_rate"],
                                                     r["wrong_posture_rate"]) <= 0.01})
    return goals


def _sheet(data: dict, estimates: dict, cfg: HandPostureConfig) -> list[dict]:
    """Cases for the Fig. 10 sheet: typical ones through the image pipeline, the worst
    remaining one, and a single-start local minimum with the remedy's answer."""
    key = "zoom_locator" if "zoom_locator" in estimates else next(iter(data["inputs"]))
    est, truth = estimates[key], data["truth"]
    e3 = tip_error_3d(est, truth)
    cases = [{"kind": "typical", "input": key, "index": int(i)}
             for i in np.argsort(np.abs(e3 - np.median(e3)))[:cfg.sheet_typical]]
    worst = int(np.argmax(e3))
    cases.append({"kind": "worst remaining" + (" (wrong posture)" if e3[worst] >
                                               WRONG_POSTURE_MM else ""),
                  "input": key, "index": worst})
    pair = _local_minimum_case(data, estimates)
    if pair is not None:
        name, i = pair
        for kind, params in (("single start", estimates[f"single:{name}"]),
                             (f"{cfg.n_starts} starts", estimates[name])):
            cases.append({"kind": kind, "input": name, "index": i, "params": params})
    out = []
    for c in cases:
        i, p = c["index"], c.pop("params", estimates[c["input"]])
        o = data["inputs"][c["input"]][i]
        out.append({**c, "truth": truth[i].tolist(), "estimate": p[i].tolist(),
                    "observed": o.tolist(), "estimated_tips": observed_tips(p[i][None])[0].tolist(),
                    "reprojection_px": float(reprojection_error(p[i][None], o[None])[0]),
                    "tip_error_3d_mm": float(tip_error_3d(p[i][None], truth[i][None])[0])})
    return out


def _local_minimum_case(data: dict, estimates: dict) -> tuple[str, int] | None:
    """The hand where one start went most wrong and the remedy was right, if any."""
    best = None
    for name in data["inputs"]:
        truth = data["truth"]
        single = tip_error_3d(estimates[f"single:{name}"], truth)
        fixed = tip_error_3d(estimates[name], truth)
        ok = (single > WRONG_POSTURE_MM) & (fixed <= WRONG_POSTURE_MM)
        if ok.any():
            i = int(np.flatnonzero(ok)[np.argmax((single - fixed)[ok])])
            if best is None or single[i] - fixed[i] > best[0]:
                best = (single[i] - fixed[i], name, i)
    return None if best is None else (best[1], best[2])


# ----------------------------------------------------------------------------- output
COLUMNS = ("tests", "median_px", "mean_px", "p90_px", "outlier_rate", "wrong_posture_rate",
           "param_rmse", "true_tips_median_px")


def _line(r: dict, label: str) -> str:
    cells = [f"{r['tests']:>5d}"] + [f"{r[k]:>8.3f}" for k in COLUMNS[1:4]]
    cells += [f"{100 * r['outlier_rate']:>7.2f}%", f"{100 * r['wrong_posture_rate']:>7.2f}%",
              f"{r['param_rmse']:>7.3f}", f"{r['true_tips_median_px']:>8.3f}"]
    sf = r.get("search_failure_rate")
    cells.append(f"{100 * sf:>7.2f}%" if sf is not None else f"{'-':>8}")
    return f"{label[:46]:<46} {r['input']:<13}" + " ".join(cells)


def format_table(result: dict) -> str:
    """Ours, the remedies, the peers and the floors, then the paper and the goals."""
    head = (f"{'method':<46} {'input':<13}{'tests':>5} {'median':>8} {'mean':>8} {'p90':>8} "
            f"{'>5px':>8} {'wrong':>8} {'p_rmse':>7} {'true_med':>8} {'search':>8}")
    lines = [f"hand-posture: {result['setup']['tests']} test hands, 3^5 PSOM, tips "
             f"{', '.join(result['setup']['fingertips'])} (px; wrong = 3-D tips > 20 mm)", head]
    lines += [_line(r, r["method"]) for r in result["remedies"]]
    lines.append("peers (243 samples, inverse direction) and floors:")
    lines += [_line(r, r["method"]) for r in result["peers"] if r["method"] != "psom-single"]
    lines += [_line(r, r["method"]) for r in result["floors"]]
    loc = result["locator"]
    lines.append(f"zoom locator ({loc['train_images']} training images): " + ", ".join(
        f"{t['finger']} {t['median_px']:.2f}/{t['p90_px']:.2f}" for t in loc["per_tip"])
        + " px median/p90")
    p = result["paper"]
    lines.append(f"paper: \"{p['accuracy']}\", about {p['gross_outliers']:.0%} gross outliers")
    for g in result["goals"]:
        median = f", median {g['median_px']:.3f} px" if "median_px" in g else ""
        counted = "met" if g["met_with_wrong_postures"] else "missed"
        lines.append(f"goal {'MET ' if g['met'] else 'MISSED'}: {g['goal']} (outlier rate "
                     f"{100 * g['outlier_rate']:.2f} %, wrong postures "
                     f"{100 * g['wrong_posture_rate']:.2f} %{median}; with wrong postures "
                     f"counted: {counted})")
    return "\n".join(lines)


def plot(result: dict, path: str) -> None:
    """Fig. 10-style sheet: the estimated posture rendered, observed tips as crosses, the
    estimate's tips in grey squares; the true hand's outline in a small inset colour."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sheet = result["sheet"]
    with HandRenderer() as renderer:
        est_img = renderer.render_batch(np.array([c["estimate"] for c in sheet])).images
        true_img = renderer.render_batch(np.array([c["truth"] for c in sheet])).images
    cols = 4
    rows = int(np.ceil(len(sheet) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.0 * cols, 3.5 * rows + 0.6), squeeze=False)
    for ax, c, img, timg in zip(axes.ravel(), sheet, est_img, true_img, strict=False):
        rgb = np.stack([img, img, img], -1).astype(float) / 255
        edge = (timg > 0) & ~_eroded(timg > 0)
        rgb[edge] = [0.1, 0.8, 0.9]
        ax.imshow(rgb, interpolation="nearest")
        obs, tips = np.asarray(c["observed"]), np.asarray(c["estimated_tips"])
        for x, y in tips:
            ax.add_patch(plt.Rectangle((x - 2.5, y - 2.5), 5, 5, fill=False, ec="0.6", lw=1.0))
        ax.plot(obs[:, 0], obs[:, 1], "x", color="tab:red", ms=7, mew=1.6)
        ax.set_title(f"{c['kind']} ({c['input']})\nreproj. {c['reprojection_px']:.2f} px, "
                     f"3-D {c['tip_error_3d_mm']:.1f} mm", fontsize=8)
        ax.axis("off")
    for ax in axes.ravel()[len(sheet):]:
        ax.axis("off")
    r = {x["input"]: x for x in result["results"]}
    summary = ", ".join(f"{k}: median {v['median_px']:.2f} px, wrong "
                        f"{100 * v['wrong_posture_rate']:.1f} %" for k, v in r.items())
    fig.suptitle("hand posture by a 3^5 PSOM from four fingertips: red x observed tips, grey "
                 "squares estimated tips, image = estimated posture, cyan = true outline\n"
                 + summary, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _eroded(mask: np.ndarray) -> np.ndarray:
    m = mask.copy()
    m[1:] &= mask[:-1]
    m[:-1] &= mask[1:]
    m[:, 1:] &= mask[:, :-1]
    m[:, :-1] &= mask[:, 1:]
    return m
