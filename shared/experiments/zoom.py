"""Neural zooming: a cascade of LLM networks locates fingertips in hand images (paper §4, Fig. 6).

The paper's protocol on rendered hands (:mod:`sensorimotor.hand`, 80 x 80 monochrome, black
background, random posture, rotation, position and size): 50 training images and an
independent test set of 50 further images, the index fingertip (its tip must be visible), a
three-stage cascade (whole image, 40 x 40, 20 x 20). The paper's 36 Gabor wavelets per stage
(:func:`~sensorimotor.zoom.paper_config`) run as a peer; the cascade itself uses the
measured default (a second wavelength at every lattice point and 8 orientations, 144
features, histograms of oriented gradients beside them in the 40 x 40 stage, and rotation
augmentation; see :mod:`sensorimotor.zoom.config`). Then the same with 200 and 1000 training
images, and the cascade alone at sizes between (a learning curve: how many training images
the within-3-px goal needs). Every figure is also given on a larger test set of 500 images
(50 images make a noisy p90), and split into tips on the hand's silhouette (background
around the tip) and tips seen in front of the hand.

Peers on the same images: a single LLM on the whole image (no zooming), OpenCV template
matching (the best normalised correlation with any training tip patch), and the same
cascade with k-nearest neighbours or with RBF kernel ridge regression in place of the
LLMs. Kernel ridge is the strong learner of the comparison: it asks whether a better
regressor on the same features and windows would meet the goals the LLM misses. All
fingertips: five cascades (one per fingertip) against a shared first stage, per fingertip.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace

import cv2
import numpy as np
from sklearn.kernel_ridge import KernelRidge
from sklearn.neighbors import KNeighborsRegressor
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from sensorimotor.experiments.goals import goal_lines
from sensorimotor.hand import FINGERS, HandRenderer, RenderedBatch, render_dataset
from sensorimotor.zoom import StageConfig, ZoomCascade, ZoomConfig, paper_config

DESCRIPTION = ("neural zooming: a 3-stage LLM cascade locates fingertips in rendered 80x80 "
               "hand images, beside no-zoom LLM, template matching, kNN and kernel ridge "
               "(paper sec. 4, Fig. 6)")

PAPER = {
    "setup": "80x80 monochrome camera images of a real hand before a black background; "
             "stages 80x80, 40x40, 20x20; 36 Gabor wavelets (3x3 lattice, 4 orientations); "
             "index fingertip",
    "train_images": 50,
    "test_images": 50,
    "result": "mostly within a few pixels",
}

GOALS = {"train_images": 50, "median_px": 1.5, "within_3px": 0.9, "images_per_s": 300.0,
         "render_images_per_s": 500.0}


@dataclass(frozen=True)
class ZoomExperimentConfig:
    """Sizes of the experiment.

    Attributes
    ----------
    train_sizes : training set sizes (nested: the first n of one training set).
    curve_sizes : further training sizes for the LLM cascade alone, between the others: a
        learning curve that finds how many training images the within-3-px goal needs
        (peers run at ``train_sizes`` only).
    test_images, large_test_images : the paper's test set and a larger one.
    finger : the landmark of the protocol (1 = index).
    fingertip_train_sizes : training sizes of the all-fingertips comparison.
    sheet_images : test images drawn on the Fig. 6-style sheet.
    template_half : template matching: patch half size (px).
    template_max : at most this many training patches are matched.
    knn_neighbors : k of the kNN peer, chosen on validation images of other seeds (training
        sets 9101-9103, 500 images of seed 9200, within 3 px): k 1 0.689, 3 0.714, 5 0.707,
        9 0.701, 15 0.695, 25 0.673; 3 and 5 are within the spread between training sets.
    kernel_ridge_alpha, kernel_ridge_gamma : the kernel-ridge peer's ridge and RBF width
        (``gamma / n_features`` on standardised features), chosen on validation images
        of other seeds (training sets 9101-9102, 500 images of seed 9200: alpha 0.01 /
        gamma 0.5 gave 0.83 within 3 px, alpha 0.1 0.81, 1.0 0.78; gamma 0.2-1.0 0.79-0.81).
    silhouette_fraction : a tip is "on the silhouette" when at least this fraction of
        the 9 x 9 pixels around it is background.
    cascade : the cascade's :class:`ZoomConfig`.
    """

    train_sizes: tuple[int, ...] = (50, 200, 1000)
    curve_sizes: tuple[int, ...] = (75, 100, 125, 150)
    test_images: int = 50
    large_test_images: int = 500
    finger: int = 1
    fingertip_train_sizes: tuple[int, ...] = (50, 1000)
    sheet_images: int = 24
    template_half: int = 7
    template_max: int = 200
    knn_neighbors: int = 5
    kernel_ridge_alpha: float = 0.01
    kernel_ridge_gamma: float = 0.5
    silhouette_fraction: float = 0.2
    cascade: ZoomConfig = field(default_factory=ZoomConfig)


# ----------------------------------------------------------------------------- metrics
def error_stats(errors: np.ndarray) -> dict:
    """Median, mean, p90, max (px) and the fraction within 3 px of pixel errors (n,)."""
    e = np.asarray(errors, dtype=float)
    if e.size == 0:
        return {"n": 0}
    return {"median_px": float(np.median(e)), "mean_px": float(e.mean()),
            "p90_px": float(np.percentile(e, 90)), "max_px": float(e.max()),
            "within_3px": float(np.mean(e <= 3.0))}


def on_silhouette(images: np.ndarray, points: np.ndarray, fraction: float) -> np.ndarray:
    """Whether at least ``fraction`` of the 9 x 9 pixels around each point is background, (n,)."""
    padded = np.pad(images, ((0, 0), (4, 4), (4, 4)))
    xy = np.rint(points).astype(int) + 4
    out = np.empty(len(images), dtype=bool)
    for i, (x, y) in enumerate(xy):
        x, y = np.clip(x, 4, padded.shape[2] - 5), np.clip(y, 4, padded.shape[1] - 5)
        out[i] = np.mean(padded[i, y - 4:y + 5, x - 4:x + 5] == 0) >= fraction
    return out


def _row(errors: np.ndarray, silhouette: np.ndarray) -> dict:
    row = error_stats(errors)
    row["silhouette"] = {"tips": int(silhouette.sum()), **_brief(errors[silhouette])}
    row["in_front_of_hand"] = {"tips": int((~silhouette).sum()), **_brief(errors[~silhouette])}
    return row


POSTURE_BREAKDOWN = (("open", 0, False), ("fist", 1, False), ("grip", 2, False),
                     ("|roll|", 3, True), ("|pitch|", 4, True), ("scale", 5, False))
"""Parameters whose terciles split the large test set in :func:`by_posture`: (name,
column of ``RenderedBatch.params``, whether its magnitude is what matters)."""


def by_posture(errors: np.ndarray, params: np.ndarray) -> dict:
    """Within 3 px per tercile of each posture parameter: where the misses are.

    Parameters
    ----------
    errors : shape (n,), pixel errors.
    params : shape (n, 8), the rendered parameters (:mod:`sensorimotor.hand.postures`).

    Returns
    -------
    ``{name: {"bounds": [lo, t1, t2, hi], "within_3px": [low, middle, high third]}}``;
    a third without images (a parameter with few distinct values) is None, not NaN (which
    JSON cannot hold).
    """
    out = {}
    for name, col, magnitude in POSTURE_BREAKDOWN:
        v = np.abs(params[:, col]) if magnitude else params[:, col]
        bounds = np.quantile(v, [0.0, 1 / 3, 2 / 3, 1.0])
        third = np.digitize(v, bounds[1:3])
        out[name] = {"bounds": bounds.tolist(),
                     "within_3px": [float(np.mean(errors[third == k] <= 3.0))
                                    if np.any(third == k) else None for k in range(3)]}
    return out


def _brief(errors: np.ndarray) -> dict:
    s = error_stats(errors)
    return {k: s[k] for k in ("median_px", "within_3px")} if errors.size else {}


def _rate(predict, images: np.ndarray, repeats: int = 3) -> float:
    """Images per second of ``predict(images)``, best of up to ``repeats`` (after a warm-up).

    Repeats stop once the calls have taken 3 s in all.
    """
    predict(images[:5])
    best, spent = np.inf, 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        predict(images)
        dt = time.perf_counter() - t0
        best, spent = min(best, dt), spent + dt
        if spent > 3.0:
            break
    return float(len(images) / best)


# ----------------------------------------------------------------------------- peers
def single_llm_config(config: ZoomConfig) -> ZoomConfig:
    """The cascade's first stage alone, predicting the landmark directly: no zooming."""
    first = replace(config.stages[0], interpolation=1.0)
    return replace(config, stages=(first,))


def knn_regressor(k: int):
    """A stage regressor factory: standardised features, distance-weighted kNN."""
    def make(stage: StageConfig, seed: int):
        return make_pipeline(StandardScaler(), KNeighborsRegressor(n_neighbors=k,
                                                                   weights="distance"))
    return make


class PerFeatureKernelRidge:
    """Standardised features, RBF kernel ridge regression with ``gamma`` per feature.

    The kernel is ``exp(-gamma / L * |z - z'|^2)`` for ``L`` standardised features, so one
    ``gamma`` suits every stage's feature count (sklearn's ``gamma`` is absolute).
    """

    def __init__(self, alpha: float, gamma: float) -> None:
        self.alpha = alpha
        self.gamma = gamma

    def fit(self, X: np.ndarray, Y: np.ndarray) -> PerFeatureKernelRidge:
        self.model_ = make_pipeline(StandardScaler(), KernelRidge(
            alpha=self.alpha, kernel="rbf", gamma=self.gamma / X.shape[1])).fit(X, Y)
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        return self.model_.predict(X)


def kernel_ridge_regressor(alpha: float, gamma: float):
    """A stage regressor factory: :class:`PerFeatureKernelRidge` for every stage."""
    def make(stage: StageConfig, seed: int) -> PerFeatureKernelRidge:
        return PerFeatureKernelRidge(alpha, gamma)
    return make


class TemplateMatcher:
    """OpenCV template matching: the best TM_CCOEFF_NORMED match over training tip patches.

    Every training image gives one patch of ``2 half + 1`` px around its (rounded)
    landmark (at most ``max_templates``, a seeded random choice); a test image's estimate
    is the position of the highest correlation with any patch, plus that patch's own
    sub-pixel landmark offset, refined by a parabola through the neighbouring scores.
    Near-constant windows (the black background) are ignored.
    """

    def __init__(self, half: int = 7, max_templates: int = 200, random_state: int = 0) -> None:
        self.half = half
        self.max_templates = max_templates
        self.random_state = random_state

    def fit(self, images: np.ndarray, points: np.ndarray) -> TemplateMatcher:
        h = self.half
        rng = np.random.default_rng(self.random_state)
        idx = np.arange(len(images))
        if len(idx) > self.max_templates:
            idx = np.sort(rng.choice(idx, self.max_templates, replace=False))
        padded = np.pad(images.astype(np.float32), ((0, 0), (h, h), (h, h)))
        xy = np.rint(points).astype(int)
        keep = []
        for i in idx:
            x, y = xy[i] + h
            patch = padded[i, y - h:y + h + 1, x - h:x + h + 1]
            if patch.std() > 0:
                keep.append((patch, points[i] - xy[i]))
        self.templates_ = [t for t, _ in keep]
        self.residuals_ = np.array([r for _, r in keep]).reshape(-1, 2)  # landmark - patch centre
        return self

    def predict(self, images: np.ndarray) -> np.ndarray:
        h = self.half
        out = np.empty((len(images), 2))
        for i, img in enumerate(images.astype(np.float32)):
            padded = np.pad(img, h)
            each = np.stack([cv2.matchTemplate(padded, t, cv2.TM_CCOEFF_NORMED)
                             for t in self.templates_])
            best = each.argmax(axis=0)
            scores = each.max(axis=0)
            scores[_local_std(padded, 2 * h + 1) < 1e-3 * (padded.std() + 1e-12)] = -1.0
            y, x = np.unravel_index(int(np.argmax(scores)), scores.shape)
            dx, dy = self.residuals_[best[y, x]]
            out[i] = (x + dx + _parabola(scores, y, x, 1), y + dy + _parabola(scores, y, x, 0))
        return out


def _local_std(image: np.ndarray, k: int) -> np.ndarray:
    """Standard deviation of every ``k x k`` window (valid positions), like matchTemplate's map.

    Windows of (almost) constant intensity make the normalised correlation 0 / 0, which
    OpenCV answers with arbitrary values; the matcher ignores them.
    """
    mean = cv2.blur(image, (k, k), borderType=cv2.BORDER_CONSTANT)
    sq = cv2.blur(image * image, (k, k), borderType=cv2.BORDER_CONSTANT)
    var = np.maximum(sq - mean * mean, 0.0)
    r = k // 2
    return np.sqrt(var[r:image.shape[0] - r, r:image.shape[1] - r])


def _parabola(s: np.ndarray, y: int, x: int, axis: int) -> float:
    """Sub-pixel offset of a peak along ``axis`` (0 rows, 1 columns) from three samples."""
    lo, hi = (y, x), (y, x)
    if axis == 0:
        if not 0 < y < s.shape[0] - 1:
            return 0.0
        lo, hi = (y - 1, x), (y + 1, x)
    else:
        if not 0 < x < s.shape[1] - 1:
            return 0.0
        lo, hi = (y, x - 1), (y, x + 1)
    a, b, c = s[lo], s[y, x], s[hi]
    den = a - 2 * b + c
    return float(0.5 * (a - c) / den) if den < 0 else 0.0


# ----------------------------------------------------------------------------- run
def _data(seed: int, cfg: ZoomExperimentConfig, progress: bool) -> dict[str, RenderedBatch]:
    need = (cfg.finger,)
    base = seed * 1000 + 700
    return {
        "train": render_dataset(max(cfg.train_sizes + cfg.curve_sizes
                                    + cfg.fingertip_train_sizes), base + 1,
                                require_visible=need, progress=progress),
        "test": render_dataset(cfg.test_images, base + 2, require_visible=need,
                               progress=progress),
        "large": render_dataset(cfg.large_test_images, base + 3, require_visible=need,
                                progress=progress),
    }


def run(*, seed: int = 0, progress: bool = True,
        config: ZoomExperimentConfig | None = None) -> dict:
    """Run the experiment; returns the result document."""
    cfg = config or ZoomExperimentConfig()
    with threadpool_limits(limits=1):  # one core, and no BLAS oversubscription
        return _run(seed, progress, cfg)


def _evaluate(name: str, fit, data: dict, cfg: ZoomExperimentConfig, n: int) -> list[dict]:
    """Fit ``fit(images, points)`` on the first ``n`` training images; one row per test set."""
    f = cfg.finger
    train = data["train"]
    t0 = time.perf_counter()
    model = fit(train.images[:n], train.tips[:n, f])
    fit_s = time.perf_counter() - t0
    rows = []
    for key in ("test", "large"):
        test = data[key]
        est = model.predict(test.images)
        err = np.linalg.norm(est - test.tips[:, f], axis=1)
        sil = on_silhouette(test.images, test.tips[:, f], cfg.silhouette_fraction)
        rows.append({"method": name, "train_images": n, "test_images": len(test.images),
                     **_row(err, sil), "fit_s": fit_s})
        if key == "large":
            rows[-1]["by_posture"] = by_posture(err, test.params)
    rate = _rate(model.predict, data["large"].images)
    for r in rows:
        r["images_per_s"] = rate
    return rows


def _run(seed: int, progress: bool, cfg: ZoomExperimentConfig) -> dict:
    t0 = time.perf_counter()
    data = _data(seed, cfg, progress)
    rendered = sum(len(b.images) for b in data.values())
    render_rate = rendered / (time.perf_counter() - t0)
    zc = cfg.cascade
    methods = {
        "zoom cascade (LLM)": lambda X, y: ZoomCascade(zc, random_state=seed).fit(X, y),
        "zoom cascade, paper's 36 feat.": lambda X, y: ZoomCascade(
            paper_config(), random_state=seed).fit(X, y),
        "single LLM, whole image": lambda X, y: ZoomCascade(
            single_llm_config(zc), random_state=seed).fit(X, y),
        "template matching (OpenCV)": lambda X, y: TemplateMatcher(
            cfg.template_half, cfg.template_max, seed).fit(X, y),
        "zoom cascade, kNN": lambda X, y: ZoomCascade(
            zc, regressor=knn_regressor(cfg.knn_neighbors), random_state=seed).fit(X, y),
        "zoom cascade, kernel ridge": lambda X, y: ZoomCascade(
            zc, regressor=kernel_ridge_regressor(cfg.kernel_ridge_alpha,
                                                 cfg.kernel_ridge_gamma),
            random_state=seed).fit(X, y),
    }
    results, peers = [], []
    ours = "zoom cascade (LLM)"
    jobs = [(ours, n) for n in sorted(set(cfg.train_sizes + cfg.curve_sizes))]
    jobs += [(name, n) for name in methods if name != ours for n in cfg.train_sizes]
    for name, n in tqdm(jobs, disable=not progress, desc="zoom experiment", leave=False):
        rows = _evaluate(name, methods[name], data, cfg, n)
        (results if name == ours else peers).extend(rows)
    return {
        "experiment": "zoom",
        "results": results,
        "peers": peers,
        "learning_curve": learning_curve(results, GOALS["within_3px"]),
        "goals": goal_checks(results, render_rate),
        "fingertips": _fingertips(data, cfg, seed, progress),
        "sheet": _sheet(data, cfg, seed),
        "paper": PAPER,
        "goal_thresholds": GOALS,
        "config": _config_dict(cfg),
        "data": {"train_seed": seed * 1000 + 701, "test_seed": seed * 1000 + 702,
                 "large_test_seed": seed * 1000 + 703,
                 "index_fingertip_visible_in_every_image": True,
                 # all images of the experiment, renderer start and visibility filter included
                 "render_images_per_s": render_rate},
    }


def goal_checks(results: list[dict], render_rate: float) -> list[dict]:
    """Each goal (:data:`GOALS`) on each test set, as ``{goal, measured, met}`` like the other
    experiments' goals: at the goals' training size, else the smallest one measured."""
    def check(goal: str, measured: float, met: bool) -> dict:
        return {"goal": goal, "measured": measured, "met": bool(met)}

    g = GOALS
    sizes = sorted({r["train_images"] for r in results})
    n = g["train_images"] if g["train_images"] in sizes else sizes[0]
    goals = []
    for row in (r for r in results if r["train_images"] == n):
        where = f"({n} train, {row['test_images']} test images)"
        median, within, rate = row["median_px"], row["within_3px"], row["images_per_s"]
        goals += [check(f"median <= {g['median_px']} px {where}", median,
                        median <= g["median_px"]),
                  check(f">= {g['within_3px']:.0%} within 3 px {where}", within,
                        within >= g["within_3px"]),
                  check(f">= {g['images_per_s']:.0f} images/s {where}", rate,
                        rate >= g["images_per_s"])]
    goals.append(check(f"rendering >= {g['render_images_per_s']:.0f} images/s", render_rate,
                       render_rate >= g["render_images_per_s"]))
    return goals


def learning_curve(results: list[dict], goal: float) -> dict:
    """Within 3 px and median per training size on the largest test set, and the smallest
    training size that meets ``goal`` within 3 px there (``None`` if none does).

    The sizes are nested draws of one training set, so neighbouring sizes share most of
    their images and one size's figure carries the draw's luck (about +-0.03).
    """
    big = max(r["test_images"] for r in results)
    rows = sorted((r for r in results if r["test_images"] == big),
                  key=lambda r: r["train_images"])
    meets = [r["train_images"] for r in rows if r["within_3px"] >= goal]
    return {"test_images": big, "train_images": [r["train_images"] for r in rows],
            "within_3px": [r["within_3px"] for r in rows],
            "median_px": [r["median_px"] for r in rows],
            "goal_within_3px": goal, "first_train_size_meeting_goal": meets[0] if meets else None}


def _fingertips(data: dict, cfg: ZoomExperimentConfig, seed: int, progress: bool) -> list[dict]:
    """All five fingertips: one cascade per fingertip vs a shared first stage."""
    train, test = data["train"], data["large"]
    rows = []
    for n in cfg.fingertip_train_sizes:
        for shared in (False, True):
            zc = replace(cfg.cascade, share_first_stage=shared)
            t0 = time.perf_counter()
            model = ZoomCascade(zc, random_state=seed, progress=progress).fit(
                train.images[:n], train.tips[:n], mask=train.visible[:n])
            fit_s = time.perf_counter() - t0
            est = model.predict(test.images)
            rate = _rate(model.predict, test.images, repeats=1)
            for f, finger in enumerate(FINGERS):
                vis = test.visible[:, f]
                err = np.linalg.norm(est[vis, f] - test.tips[vis, f], axis=1)
                sil = on_silhouette(test.images[vis], test.tips[vis, f], cfg.silhouette_fraction)
                rows.append({"finger": finger, "mode": "shared first stage" if shared
                             else "one cascade per fingertip", "train_images": n,
                             "train_tips_visible": int(train.visible[:n, f].sum()),
                             "test_images": int(vis.sum()), **_row(err, sil),
                             "fit_s_all_fingertips": fit_s,
                             "images_per_s_all_fingertips": rate})
    return rows


def _sheet(data: dict, cfg: ZoomExperimentConfig, seed: int) -> list[dict]:
    """Estimates and windows of the 50-image cascade on the first test images."""
    f, n = cfg.finger, cfg.train_sizes[0]
    train, test = data["train"], data["test"]
    model = ZoomCascade(cfg.cascade, random_state=seed).fit(train.images[:n], train.tips[:n, f])
    k = min(cfg.sheet_images, len(test.images))
    est, path = model.predict(test.images[:k], return_path=True)
    sizes = [s.size for s in cfg.cascade.stages]
    return [{"params": test.params[i].tolist(), "truth": test.tips[i, f].tolist(),
             "estimate": est[i].tolist(),
             "windows": [{"centre": path[i, 0, s].tolist(), "size": sizes[s]}
                         for s in range(len(sizes))]} for i in range(k)]


def _config_dict(cfg: ZoomExperimentConfig) -> dict:
    d = asdict(cfg)
    d["cascade"] = asdict(cfg.cascade)
    return d


# ----------------------------------------------------------------------------- output
def format_table(result: dict) -> str:
    """Plain-text table: the cascade and its peers per training size, the paper, the goals."""
    head = (f"{'method':<28}{'train':>6}{'test':>6}{'median':>8}{'mean':>7}{'p90':>7}"
            f"{'max':>7}{'<=3px':>7}{'img/s':>8}{'  silhouette / in front: median, <=3px'}")
    lines = ["neural zooming, index fingertip, 80x80 rendered hands (px)", head]
    for r in result["results"] + result["peers"]:
        s, h = r["silhouette"], r["in_front_of_hand"]
        lines.append(
            f"{r['method'][:27]:<28}{r['train_images']:>6}{r['test_images']:>6}"
            f"{r['median_px']:>8.2f}{r['mean_px']:>7.2f}{r['p90_px']:>7.2f}{r['max_px']:>7.1f}"
            f"{r['within_3px']:>7.2f}{r['images_per_s']:>8.0f}"
            f"  {s.get('median_px', float('nan')):.2f}, {s.get('within_3px', float('nan')):.2f}"
            f" / {h.get('median_px', float('nan')):.2f}, {h.get('within_3px', float('nan')):.2f}")
    lines.append(_curve_line(result["learning_curve"]))
    lines.append(_posture_line(result["results"]))
    lines.append("all fingertips (large test set, visible tips):")
    for r in result["fingertips"]:
        lines.append(f"  {r['mode']:<27}{r['train_images']:>6} {r['finger']:<7}"
                     f"{r['test_images']:>5}  median {r['median_px']:.2f}  <=3px "
                     f"{r['within_3px']:.2f}  p90 {r['p90_px']:.2f}")
    g, p = result["goal_thresholds"], result["paper"]
    lines.append(f"rendering the hands: {result['data']['render_images_per_s']:.0f} images/s "
                 f"(goal {g['render_images_per_s']:.0f})")
    lines.append(f"paper: {p['train_images']} train / {p['test_images']} test images, "
                 f"\"{p['result']}\"; goals at {g['train_images']} train images: median <= "
                 f"{g['median_px']} px, >= {g['within_3px']:.0%} within 3 px, "
                 f">= {g['images_per_s']:.0f} images/s")
    lines += goal_lines(result["goals"])
    return "\n".join(lines)


def _posture_line(results: list[dict]) -> str:
    """The smallest training set's within 3 px per tercile of each posture parameter."""
    row = min((r for r in results if "by_posture" in r), key=lambda r: r["train_images"])
    parts = [f"{name} " + "/".join("-" if w is None else f"{w:.2f}" for w in v["within_3px"])
             for name, v in row["by_posture"].items()]
    return (f"within 3 px by posture ({row['train_images']} train, {row['test_images']} test; "
            f"low/middle/high third of each parameter): " + ", ".join(parts))


def _curve_line(curve: dict) -> str:
    points = ", ".join(f"{n} train {w:.2f}" for n, w in
                       zip(curve["train_images"], curve["within_3px"], strict=True))
    first = curve["first_train_size_meeting_goal"]
    where = f"{first} training images" if first else "none of these sizes"
    return (f"learning curve ({curve['test_images']} test images), within 3 px: {points}; "
            f"the {curve['goal_within_3px']:.0%} goal is first met at {where}")


def plot(result: dict, path: str) -> None:
    """Fig. 6-style sheet (truth dark, estimate bright, windows) beside error summaries."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sheet = result["sheet"]
    cols = 6
    rows = int(np.ceil(len(sheet) / cols))
    fig = plt.figure(figsize=(2.0 * cols + 5.5, 2.0 * max(rows, 3)))
    grid = fig.add_gridspec(max(rows, 3), cols + 3)
    with HandRenderer() as renderer:
        images = renderer.render_batch(np.array([e["params"] for e in sheet])).images
    for i, entry in enumerate(sheet):
        ax = fig.add_subplot(grid[i // cols, i % cols])
        ax.imshow(images[i], cmap="gray", vmin=0, vmax=255, interpolation="nearest")
        for w in entry["windows"][1:]:
            (x, y), s = w["centre"], w["size"]
            ax.add_patch(plt.Rectangle((x - s // 2 - 0.5, y - s // 2 - 0.5), s, s, fill=False,
                                       lw=0.6, ec="tab:cyan"))
        tx, ty = entry["truth"]
        ex, ey = entry["estimate"]
        ax.plot(tx, ty, "+", color="tab:red", ms=9, mew=1.6)
        ax.plot(ex, ey, "+", color="yellow", ms=7, mew=1.2)
        err = float(np.hypot(ex - tx, ey - ty))
        ax.set_title(f"{err:.1f} px", fontsize=7)
        ax.set_xlim(-0.5, images.shape[2] - 0.5)
        ax.set_ylim(images.shape[1] - 0.5, -0.5)
        ax.axis("off")
    n_rows = max(rows, 3)
    _plot_sizes(fig.add_subplot(grid[0, cols:]), result, "median_px")
    _plot_sizes(fig.add_subplot(grid[1, cols:]), result, "within_3px")
    _plot_fingers(fig.add_subplot(grid[2:n_rows, cols:]), result)
    fig.suptitle("neural zooming, index fingertip: red + truth, yellow + estimate (50 training "
                 "images), cyan 40x40 and 20x20 windows", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_sizes(ax, result: dict, key: str) -> None:
    """``key`` (``median_px`` or ``within_3px``) on the 500-image test per training size."""
    rows = [r for r in result["results"] + result["peers"] if r["test_images"] != 50]
    for method in dict.fromkeys(r["method"] for r in rows):
        rs = [r for r in rows if r["method"] == method]
        ax.plot([r["train_images"] for r in rs], [r[key] for r in rs], "o-",
                label=method, ms=3)
    ax.axhline(result["goal_thresholds"][key], color="gray", ls=":", lw=0.8)
    ax.set_xscale("log")
    if key == "median_px":
        ax.set_yscale("log")
        ax.set_ylabel("median error (px)", fontsize=8)
        ax.legend(fontsize=5.5, ncol=2)
    else:
        ax.set_ylim(0, 1.02)
        ax.set_ylabel("within 3 px (goal dotted)", fontsize=8)
    ax.set_xlabel("training images (500 test images)", fontsize=8)
    ax.tick_params(labelsize=7)


def _plot_fingers(ax, result: dict) -> None:
    rows = result["fingertips"]
    keys = list(dict.fromkeys((r["mode"], r["train_images"]) for r in rows))
    width = 0.8 / len(keys)
    for j, (mode, n) in enumerate(keys):
        rs = [r for r in rows if r["mode"] == mode and r["train_images"] == n]
        ax.bar(np.arange(len(rs)) + j * width, [r["median_px"] for r in rs], width,
               label=f"{mode}, {n} train")
    ax.set_xticks(np.arange(len(FINGERS)) + 0.4 - width / 2, FINGERS, fontsize=7)
    ax.set_ylabel("median error (px)", fontsize=8)
    ax.legend(fontsize=6)
    ax.tick_params(labelsize=7)
