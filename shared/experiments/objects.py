"""Object recognition from toy pieces: Gabor jets + LLM classifier (paper section 3, Fig. 2b).

Training views: ``train_views_per_class`` rendered views of each of the 10 toy classes
(dealt into scenes of five); test views: every object of ``n_test_scenes`` other scenes
(3-5 objects, unseen yaw, tilt, scale, position and lighting).  Each object counts once:
it is recognised when the blob overlapping it most is given its class (an object the
segmentation misses counts as wrong).  The LLM and every peer see the same features and
split; hyperparameters of all of them are chosen by the same stratified cross-validation
on the training views only.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from itertools import product
from pathlib import Path

import cv2
import numpy as np
from sklearn.base import clone
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import StratifiedKFold
from sklearn.neighbors import KNeighborsClassifier
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from sensorimotor.experiments.goals import goal_lines
from sensorimotor.llm import AdaptiveSchedule, LLMClassifier
from sensorimotor.scenes import CLASS_NAMES, ToySceneGenerator
from sensorimotor.vision.features import JetFeatureConfig, blob_features
from sensorimotor.vision.gabor import GaborBank, GaborBankConfig, gabor_pair
from sensorimotor.vision.optimize import fisher_criterion, optimise_bank
from sensorimotor.vision.pipeline import PipelineConfig, RecognitionPipeline, match_blobs

DESCRIPTION = ("toy-piece recognition in pybullet scenes: Gabor jets + LLM classifier "
               "beside kNN / logistic regression / SVM (paper sec. 3, Fig. 2b)")

PAPER = {
    "setup": "wooden toy pieces, multiple views per object, Gabor jets + LLM network",
    "frames_per_s": 10.0,
    "note": "the paper gives no accuracy figure; about 10 frames/s with preprocessing "
            "on special image hardware",
}

GOALS = {"accuracy": 0.95, "frames_per_s": 100.0}
"""Accuracy on colour and grey frames, frames/s of the whole pipeline on one core; and the
LLM at least as accurate as the best peer."""


@dataclass(frozen=True)
class ObjectsConfig:
    """Sizes of the experiment."""

    train_views_per_class: int = 20
    n_test_scenes: int = 250
    cv_folds: int = 4
    raw_window: int = 32  # ROI side (px) for the raw-pixel peers
    raw_size: int = 16  # ... downsampled to raw_size x raw_size
    sheet_scenes: int = 12
    optimise_gabor: bool = True  # section 5 of the issue: Fisher-optimised masks
    optimise_starts: int = 3
    optimise_evals: int = 30
    optimise_grid: dict = field(default_factory=lambda: {
        "nodes_per_class": (1, 2, 4), "beta_train": (1.0, 2.0), "ridge": (0.1, 1.0)})
    # The LLM grid spans beta 1/8..16 and ridge 0.003..10 because cross-validation chose
    # the edge of narrower grids (beta 0.5, ridge 0.03 on grey in 0.5..4 x 0.03..10). Its
    # accuracy is flat near the top (many settings tie at 0.99 on grey; ties keep the first).
    llm_grid: dict = field(default_factory=lambda: {
        "nodes_per_class": (1, 2, 4),
        "beta_train": (0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0),
        "ridge": (0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0)})


# ----------------------------------------------------------------------------- models
def _llm(n_classes: int, nodes_per_class: int, beta_train: float, ridge: float,
         fit_method: str = "lstsq", seed: int = 0) -> LLMClassifier:
    sched = AdaptiveSchedule(n_epochs=40, batch_size=8, eps_start=(0.02, 0.3, 0.3),
                             eps_end=(0.0005, 0.003, 0.03))
    return LLMClassifier(n_nodes=n_classes * nodes_per_class, beta_train=beta_train,
                         ridge=ridge, fit_method=fit_method, schedule=sched, random_state=seed)


SVM_GAMMA_FACTORS = (0.01, 0.03, 0.1, 0.3, 1.0, 3.0)
"""The SVM's RBF width, as multiples of scikit-learn's ``gamma="scale"`` (1 / n_features on
standardised features), searched beside C: the width is the SVM's counterpart of the LLM's
``beta_train``, which is searched too; a fixed width would leave the peer at a default."""


def _peer_grids(seed: int, n_features: int) -> dict[str, list[tuple[dict, object]]]:
    def scaled(model):
        return make_pipeline(StandardScaler(), model)

    return {
        "kNN": [({"k": k}, scaled(KNeighborsClassifier(k))) for k in (1, 3, 5, 7)],
        "logistic regression": [({"C": c}, scaled(LogisticRegression(C=c, max_iter=5000)))
                                for c in (0.01, 0.03, 0.1, 0.3, 1.0, 10.0, 100.0)],
        "SVM (RBF)": [({"C": c, "gamma_x_scale": g},
                       scaled(SVC(C=c, gamma=g / n_features, random_state=seed)))
                      for c in (0.3, 1.0, 3.0, 10.0, 30.0, 100.0) for g in SVM_GAMMA_FACTORS],
    }


def _cv_score(make, X, y, folds: int, seed: int) -> float:
    skf = StratifiedKFold(folds, shuffle=True, random_state=seed)
    scores = []
    for tr, va in skf.split(X, y):
        model = make()
        model.fit(X[tr], y[tr])
        scores.append(float(np.mean(model.predict(X[va]) == y[va])))
    return float(np.mean(scores))


def _select(candidates, X, y, folds: int, seed: int):
    """Best (params, factory) by cross-validated accuracy; ties keep the first."""
    best = None
    for params, make in candidates:
        s = _cv_score(make, X, y, folds, seed)
        if best is None or s > best[0] + 1e-12:
            best = (s, params, make)
    return best


# ----------------------------------------------------------------------------- data
def raw_roi(image: np.ndarray, blobs, window: int, size: int) -> np.ndarray:
    """Raw pixels of each blob's ROI (isolated, centred on the fixation), shape (n, size^2 c)."""
    img = np.asarray(image, np.float32)
    h, w = img.shape[:2]
    half = window // 2
    rows = []
    for b in blobs:
        cx, cy = int(round(b.fixation[0])), int(round(b.fixation[1]))
        win = np.zeros((window, window) + img.shape[2:], np.float32)
        x0, y0 = cx - half, cy - half
        sx0, sy0, sx1, sy1 = max(x0, 0), max(y0, 0), min(x0 + window, w), min(y0 + window, h)
        if sx1 > sx0 and sy1 > sy0:
            m = b.mask[sy0:sy1, sx0:sx1]
            part = img[sy0:sy1, sx0:sx1] * (m[..., None] if img.ndim == 3 else m)
            win[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0] = part
        rows.append(cv2.resize(win, (size, size), interpolation=cv2.INTER_AREA).ravel() / 255.0)
    return np.asarray(rows)


def _features(pipe: RecognitionPipeline, frames, colour: bool, cfg: ObjectsConfig, train: bool):
    X, y, raw, per_frame, per_raw, matches = [], [], [], [], [], []
    for f in frames:
        img = f.rgb if colour else f.grey
        blobs = pipe.blobs(img)
        feats = pipe.features(img, blobs)
        rawf = raw_roi(img, blobs, cfg.raw_window, cfg.raw_size)
        if train:
            idx = match_blobs(blobs, [o.mask for o in f.objects])
            for i, k in enumerate(idx):
                if k >= 0:
                    X.append(feats[i])
                    raw.append(rawf[i])
                    y.append(f.objects[k].class_name)
        else:
            per_frame.append(feats)
            per_raw.append(rawf)
            matches.append(_object_blobs(blobs, f.objects))
    if train:
        return np.asarray(X), np.asarray(y), np.asarray(raw)
    return per_frame, per_raw, matches


def _object_blobs(blobs, objects) -> list[int]:
    """For each object, the blob that overlaps it most (-1 if none)."""
    out = []
    for o in objects:
        ov = [int(np.count_nonzero(b.mask & o.mask)) for b in blobs]
        k = int(np.argmax(ov)) if ov else -1
        out.append(k if k >= 0 and ov[k] > 0 else -1)
    return out


def _object_predictions(model, per_frame, matches) -> list[list[str | None]]:
    preds = []
    for feats, match in zip(per_frame, matches, strict=True):
        labels = model.predict(feats) if len(feats) else []
        preds.append([str(labels[k]) if k >= 0 else None for k in match])
    return preds


def _accuracy(preds, test_frames) -> float:
    hits = [p == o.class_name for ps, f in zip(preds, test_frames, strict=True)
            for p, o in zip(ps, f.objects, strict=True)]
    return float(np.mean(hits))


# ----------------------------------------------------------------------------- run
def _bar(iterable, progress: bool, desc: str, total=None):
    if not progress:
        return iterable
    return tqdm(iterable, desc=desc, total=total, leave=False)


def _render(seed: int, cfg: ObjectsConfig, progress: bool):
    n_classes = len(CLASS_NAMES)
    n_train_scenes = math.ceil(n_classes * cfg.train_views_per_class / 5)
    with ToySceneGenerator(seed=seed * 1000 + 1) as gen:
        train = list(_bar(gen.balanced_scenes(cfg.train_views_per_class), progress,
                          "train scenes", n_train_scenes))
    with ToySceneGenerator(seed=seed * 1000 + 2) as gen:
        test = list(_bar(gen.scenes(cfg.n_test_scenes), progress, "test scenes",
                         cfg.n_test_scenes))
    return train, test


def _frames_per_s(pipe: RecognitionPipeline, images) -> dict:
    """Whole pipeline (frame -> labels) on one core, after a warm-up.

    Returns wall-clock frames/s, frames per CPU second of this process (independent of
    other load on the machine) and the 1-minute load average during the measurement.
    """
    # threadpoolctl does not reach OpenCV's own thread pool (segmentation, filtering): left
    # at its default the "one core" pipeline used 1.35 cores of a quiet 2-core machine
    # (frames per CPU second below frames per second).
    cv_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        with threadpool_limits(limits=1):
            for img in images[:10]:
                pipe.detect(img)
            t0, c0 = time.perf_counter(), time.process_time()
            for img in images:
                pipe.detect(img)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        cv2.setNumThreads(cv_threads)
    return {"wall": len(images) / wall, "cpu": len(images) / max(cpu, 1e-9),
            "load_average": os.getloadavg()[0]}


def run(*, seed: int = 0, progress: bool = True, config: ObjectsConfig | None = None) -> dict:
    """Run the experiment; returns the result document."""
    cfg = config or ObjectsConfig()
    with threadpool_limits(limits=1):  # one core, and no BLAS/OpenMP oversubscription
        return _run(seed, progress, cfg)


def _run(seed: int, progress: bool, cfg: ObjectsConfig) -> dict:
    train, test = _render(seed, cfg, progress)
    n_classes = len(CLASS_NAMES)
    grid = list(product(*cfg.llm_grid.values()))
    out = {"colour": {}, "grey": {}}
    peers: dict[tuple[str, str], dict] = {}
    pipes = {}
    for kind in ("colour", "grey"):
        colour = kind == "colour"
        pipe = RecognitionPipeline(PipelineConfig(use_colour=colour))
        X, y, raw = _features(pipe, train, colour, cfg, train=True)
        per_frame, per_raw, matches = _features(pipe, test, colour, cfg, train=False)
        cands = [(dict(zip(cfg.llm_grid, vals, strict=True)),
                  (lambda v=vals: _llm(n_classes, *v, seed=seed))) for vals in grid]
        cv, params, _ = _select(_bar(cands, progress, f"LLM CV ({kind})", len(cands)),
                                X, y, cfg.cv_folds, seed)
        # second stage: the fit method, by the same cross-validation (ties keep lstsq)
        hyper = tuple(params.values())
        methods = [({"fit_method": m}, (lambda m=m, h=hyper: _llm(n_classes, *h, fit_method=m,
                                                                   seed=seed)))
                   for m in ("lstsq", "adaptive", "both")]
        method_cv = {m["fit_method"]: _cv_score(make, X, y, cfg.cv_folds, seed)
                     for m, make in methods}
        chosen = max(method_cv, key=lambda m: (method_cv[m], m == "lstsq"))
        variants = {}
        for method in ("lstsq", "adaptive", "both"):
            t0 = time.perf_counter()
            model = _llm(n_classes, *params.values(), fit_method=method, seed=seed).fit(X, y)
            fit_s = time.perf_counter() - t0
            preds = _object_predictions(model, per_frame, matches)
            variants[method] = {"accuracy": _accuracy(preds, test), "fit_s": fit_s,
                                "cv": method_cv[method]}
            if method == chosen:
                best_model, best_preds = model, preds
        # The LLM on raw pixels gets its own cross-validation on the raw features, like
        # every peer there (the Gabor choice does not carry over to another input).
        raw_cv, raw_params, raw_make = _select(
            _bar(cands, progress, f"LLM CV raw ({kind})", len(cands)), raw, y, cfg.cv_folds,
            seed)
        raw_model = raw_make().fit(raw, y)
        out[kind] = {"cv": cv, "params": {**params, "fit_method": chosen},
                     "variants": variants, "preds": best_preds,
                     "accuracy": variants[chosen]["accuracy"], "X_shape": list(X.shape),
                     "llm_raw": _accuracy(_object_predictions(raw_model, per_raw, matches),
                                          test),
                     "llm_raw_params": raw_params, "llm_raw_cv": raw_cv}
        pipe.fit_features(X, y)
        pipe.classifier = best_model
        pipes[kind] = pipe
        for feat_name, Xtr, tests in (("gabor", X, per_frame), ("raw", raw, per_raw)):
            for name, cands_p in _peer_grids(seed, Xtr.shape[1]).items():
                facts = [(p, (lambda m=m: _clone(m))) for p, m in cands_p]
                pcv, pparams, make = _select(facts, Xtr, y, cfg.cv_folds, seed)
                model = make().fit(Xtr, y)
                acc = _accuracy(_object_predictions(model, tests, matches), test)
                entry = peers.setdefault((name, feat_name), {
                    "name": name, "features": "gabor jets" if feat_name == "gabor"
                    else f"raw ROI pixels {cfg.raw_size}x{cfg.raw_size}"})
                key = "accuracy" if colour else "accuracy_grey"
                entry[key] = acc
                entry[f"params{'' if colour else '_grey'}"] = pparams
                entry[f"cv{'' if colour else '_grey'}"] = pcv
    doc = _document(seed, cfg, train, test, out, peers, pipes)
    if cfg.optimise_gabor:
        doc["gabor_optimisation"] = _gabor_optimisation(train, test, seed, cfg, progress)
    return doc


# ----------------------------------------------------------------------------- section 5
def _annotated_blobs(pipe: RecognitionPipeline, frames):
    """Per frame: (grey float32, blobs matched to objects, their labels); and the labels."""
    data, labels = [], []
    for f in frames:
        grey = f.grey
        blobs = pipe.blobs(grey)
        idx = match_blobs(blobs, [o.mask for o in f.objects])
        keep = [(b, f.objects[k].class_name) for b, k in zip(blobs, idx, strict=True) if k >= 0]
        data.append((grey.astype(np.float32), [b for b, _ in keep]))
        labels.extend(lab for _, lab in keep)
    return data, np.asarray(labels)


def _bank_features(data, feat: JetFeatureConfig, bank_cfg: GaborBankConfig) -> np.ndarray:
    fc = JetFeatureConfig(**{**feat.__dict__, "bank": bank_cfg, "colour": False})
    bank = GaborBank(bank_cfg)
    return np.vstack([blob_features(g, b, fc, bank) for g, b in data if b])


def _bank_dict(b: GaborBankConfig) -> dict:
    return {"wavelengths": [round(w, 3) for w in b.wavelengths],
            "n_orientations": b.n_orientations,
            "sigma_per_wavelength": round(b.sigma_per_wavelength, 4), "gamma": round(b.gamma, 4)}


def _gabor_optimisation(train, test, seed: int, cfg: ObjectsConfig, progress: bool) -> dict:
    """Fisher-optimised Gabor banks on grey images, for the fixation jet alone and for the
    full descriptor (fixation + rings); accuracies of a CV-chosen LLM before and after.

    Objects missed by the segmentation are left out here (same for both banks).
    """
    pipe = RecognitionPipeline(PipelineConfig(use_colour=False))
    tr_data, y_tr = _annotated_blobs(pipe, train)
    te_data, y_te = _annotated_blobs(pipe, test)
    n_classes = len(CLASS_NAMES)
    grid = list(product(*cfg.optimise_grid.values()))
    full = pipe.config.features
    settings = {"fixation jet": JetFeatureConfig(bank=full.bank, rings=()),
                "fixation + rings": full}
    out = {"criterion": "trace((S_w + I)^-1 S_b) / (C - 1) on standardised training features",
           "images": "grey", "settings": {}}

    def accuracy(feat, bank_cfg):
        X = _bank_features(tr_data, feat, bank_cfg)
        cands = [(dict(zip(cfg.optimise_grid, v, strict=True)),
                  (lambda v=v: _llm(n_classes, *v, seed=seed))) for v in grid]
        _, params, make = _select(cands, X, y_tr, cfg.cv_folds, seed)
        model = make().fit(X, y_tr)
        acc = float(np.mean(model.predict(_bank_features(te_data, feat, bank_cfg)) == y_te))
        return acc, params, fisher_criterion(X, y_tr)

    for name, feat in _bar(settings.items(), progress, "Gabor optimisation", len(settings)):
        res = optimise_bank(lambda b, feat=feat: _bank_features(tr_data, feat, b), y_tr,
                            feat.bank, n_starts=cfg.optimise_starts,
                            max_evals=cfg.optimise_evals, random_state=seed)
        acc0, params0, j0 = accuracy(feat, feat.bank)
        acc1, params1, j1 = accuracy(feat, res.config)
        out["settings"][name] = {
            "features": int(_bank_features(tr_data[:1], feat, feat.bank).shape[1]),
            "default": {"bank": _bank_dict(feat.bank), "fisher": j0,
                        "accuracy_grey": acc0, "llm_params": params0},
            "optimised": {"bank": _bank_dict(res.config), "fisher": j1,
                          "accuracy_grey": acc1, "llm_params": params1},
            "evaluations": res.evaluations,
            "accuracy_gain": acc1 - acc0,
        }
    out["test_objects"] = int(len(y_te))
    return out


def _clone(model):
    return clone(model)


def _per_class(preds, test) -> dict[str, float]:
    hits: dict[str, list[bool]] = {c: [] for c in CLASS_NAMES}
    for ps, f in zip(preds, test, strict=True):
        for p, o in zip(ps, f.objects, strict=True):
            hits[o.class_name].append(p == o.class_name)
    return {c: float(np.mean(h)) if h else float("nan") for c, h in hits.items()}


def _sheet(preds, test, n: int) -> list[dict]:
    """Scenes for the Fig. 2b-style sheet: those with errors first, then the first ones."""
    wrong = [i for i, (ps, f) in enumerate(zip(preds, test, strict=True))
             if any(p != o.class_name for p, o in zip(ps, f.objects, strict=True))]
    chosen = wrong[: n // 2]
    chosen += [i for i in range(len(test)) if i not in chosen][: n - len(chosen)]
    sheet = []
    for i in sorted(chosen):
        f = test[i]
        sheet.append({"scene": f.index, "objects": [
            {"true": o.class_name, "pred": p, "x": float(o.centroid[0]),
             "y": float(o.centroid[1])} for p, o in zip(preds[i], f.objects, strict=True)]})
    return sheet


def _document(seed, cfg, train, test, out, peers, pipes) -> dict:
    fps = _frames_per_s(pipes["colour"], [f.rgb for f in test])
    fps_grey = _frames_per_s(pipes["grey"], [f.grey for f in test])
    n_test = sum(len(f.objects) for f in test)
    n_blobs = sum(len(p) for p in out["colour"]["preds"])
    missed = sum(p is None for ps in out["colour"]["preds"] for p in ps)
    results = {
        "classes": list(CLASS_NAMES),
        "train_views_per_class": cfg.train_views_per_class,
        "test_views": n_test,
        "accuracy": out["colour"]["accuracy"],
        "accuracy_grey": out["grey"]["accuracy"],
        "per_class": _per_class(out["colour"]["preds"], test),
        "frames_per_s": fps["wall"],
    }
    llm = {kind: {k: out[kind][k] for k in ("cv", "params", "variants", "llm_raw",
                                             "llm_raw_params", "llm_raw_cv", "X_shape")}
           for kind in ("colour", "grey")}
    return {
        "experiment": "objects",
        "seed": seed,
        "results": results,
        "peers": list(peers.values()),
        "paper": PAPER,
        "details": {
            "llm": llm,
            "frames_per_s_grey": fps_grey["wall"],
            "frames_per_cpu_s": fps["cpu"],
            "frames_per_cpu_s_grey": fps_grey["cpu"],
            "load_average_during_timing": fps["load_average"],
            "frame_size": [int(test[0].rgb.shape[1]), int(test[0].rgb.shape[0])],
            "objects_per_frame": [min(len(f.objects) for f in test),
                                  max(len(f.objects) for f in test)],
            "test_scenes": len(test),
            "train_scenes": len(train),
            "objects_missed_by_segmentation": missed,
            "test_objects_scored": n_blobs,
            "per_class_grey": _per_class(out["grey"]["preds"], test),
            "scene_seeds": {"train": seed * 1000 + 1, "test": seed * 1000 + 2},
        },
        "sheet": _sheet(out["colour"]["preds"], test, cfg.sheet_scenes),
        "goals": goal_checks(results, list(peers.values())),
    }


def goal_checks(results: dict, peers: list[dict]) -> list[dict]:
    """The goals as ``{goal, measured, met}`` (see :mod:`sensorimotor.experiments.goals`)."""
    goals = []
    for key, kind in (("accuracy", "colour"), ("accuracy_grey", "grey")):
        goals.append({"goal": f"accuracy >= {GOALS['accuracy']} ({kind})",
                      "measured": results[key], "met": bool(results[key] >= GOALS["accuracy"])})
        if peers:
            best = max(peers, key=lambda p: p[key])
            goals.append({"goal": f"LLM at least as accurate as the best peer ({kind}: "
                                  f"{best['name']} on {best['features']}, {best[key]:.3f})",
                          "measured": results[key], "met": bool(results[key] >= best[key])})
    goals.append({"goal": f">= {GOALS['frames_per_s']:.0f} frames/s on one core (colour)",
                  "measured": results["frames_per_s"],
                  "met": bool(results["frames_per_s"] >= GOALS["frames_per_s"])})
    return goals


# ----------------------------------------------------------------------------- report
def format_table(result: dict) -> str:
    """Plain-text table: ours, the peers and the paper."""
    r = result["results"]
    chosen = {k: v["params"].get("fit_method", "lstsq")
              for k, v in result.get("details", {}).get("llm", {}).items()}
    lines = [
        f"objects: {len(r['classes'])} classes, {r['train_views_per_class']} training views "
        f"per class, {r['test_views']} test views",
        f"{'method':<34}{'features':<26}{'colour':>8}{'grey':>8}",
        f"{'LLM (ours), fit by CV choice':<34}{'gabor jets':<26}{r['accuracy']:>8.3f}"
        f"{r['accuracy_grey']:>8.3f}   (fit: {chosen.get('colour')}, {chosen.get('grey')})",
    ]
    d = result.get("details", {}).get("llm", {})
    for method in ("lstsq", "adaptive", "both"):
        if d:
            c, g = d["colour"]["variants"][method], d["grey"]["variants"][method]
            lines.append(f"{'LLM, fit ' + method:<34}{'gabor jets':<26}"
                         f"{c['accuracy']:>8.3f}{g['accuracy']:>8.3f}")
    if d:
        lines.append(f"{'LLM':<34}{'raw ROI pixels':<26}{d['colour']['llm_raw']:>8.3f}"
                     f"{d['grey']['llm_raw']:>8.3f}")
    for p in result["peers"]:
        lines.append(f"{p['name']:<34}{p['features'][:25]:<26}{p['accuracy']:>8.3f}"
                     f"{p['accuracy_grey']:>8.3f}")
    det = result.get("details", {})
    fps_grey = det.get("frames_per_s_grey", float("nan"))
    lines.append(f"frames/s, whole pipeline, one core: {r['frames_per_s']:.0f} (colour), "
                 f"{fps_grey:.0f} (grey); per CPU second {det.get('frames_per_cpu_s', 0):.0f}, "
                 f"{det.get('frames_per_cpu_s_grey', 0):.0f} (load average "
                 f"{det.get('load_average_during_timing', 0):.1f}); paper about "
                 f"{result['paper']['frames_per_s']:.0f}")
    lines.append("per class: " + ", ".join(f"{k} {v:.2f}" for k, v in r["per_class"].items()))
    for name, s in result.get("gabor_optimisation", {}).get("settings", {}).items():
        lines.append(f"Fisher-optimised Gabor masks ({name}, grey): accuracy "
                     f"{s['default']['accuracy_grey']:.3f} -> {s['optimised']['accuracy_grey']:.3f}"
                     f", criterion {s['default']['fisher']:.2f} -> {s['optimised']['fisher']:.2f}")
    lines += goal_lines(result.get("goals", []))
    return "\n".join(lines)


def plot(result: dict, path: str) -> None:
    """Fig. 2b-style sheet: test scenes with predicted labels, wrong ones marked in red."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sheet = result["sheet"]
    seed = result["details"]["scene_seeds"]["test"]
    cols = 4
    rows = math.ceil(len(sheet) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.0 * cols, 3.2 * rows))
    with ToySceneGenerator(seed=seed) as gen:
        for ax, entry in zip(np.ravel(axes), sheet, strict=False):
            frame = gen.scene(entry["scene"])
            ax.imshow(frame.rgb, interpolation="nearest")
            for obj in entry["objects"]:
                ok = obj["pred"] == obj["true"]
                text = obj["pred"] or "missed"
                if not ok:
                    text = f"{text}\n(is {obj['true']})"
                ax.text(obj["x"], obj["y"], text, color="white" if ok else "red",
                        fontsize=7, ha="center", va="center", weight="bold",
                        bbox=None if ok else {"facecolor": "black", "edgecolor": "red",
                                              "alpha": 0.7, "pad": 1})
            ax.set_title(f"test scene {entry['scene']}", fontsize=8)
    for ax in np.ravel(axes):
        ax.axis("off")
    r = result["results"]
    fig.suptitle(f"Gabor jets + LLM: {r['accuracy']:.3f} correct on {r['test_views']} unseen "
                 f"views (red: wrong), {r['train_views_per_class']} training views per class",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    if "gabor_optimisation" in result:
        _plot_masks(result["gabor_optimisation"], _masks_path(path))


def _masks_path(path: str) -> str:
    p = Path(path)
    return str(p.with_name(p.stem + "_masks" + (p.suffix or ".png")))


def _plot_masks(opt: dict, path: str) -> None:
    """Even (cosine) masks per scale at orientations 0 and 45 degrees: default vs optimised."""
    import matplotlib.pyplot as plt

    banks = [("default", opt["settings"]["fixation jet"]["default"]["bank"])]
    banks += [(f"optimised, {name}", s["optimised"]["bank"]) for name, s in opt["settings"].items()]
    n_sc = len(banks[0][1]["wavelengths"])
    fig, axes = plt.subplots(len(banks), 2 * n_sc, figsize=(1.6 * 2 * n_sc, 1.9 * len(banks)))
    for row, (label, b) in enumerate(banks):
        for i, lam in enumerate(b["wavelengths"]):
            sigma = b["sigma_per_wavelength"] * lam
            half = int(np.ceil(2.5 * sigma))
            for j, theta in enumerate((0.0, np.pi / 4)):
                even, _ = gabor_pair(lam, theta, sigma, b["gamma"], half)
                ax = axes[row, 2 * i + j]
                ax.imshow(even, cmap="RdBu_r", interpolation="nearest")
                ax.set_xticks([])
                ax.set_yticks([])
                ax.set_title(f"lambda {lam:.1f}", fontsize=7)
        axes[row, 0].set_ylabel(label, fontsize=7)
    gains = ", ".join(f"{n}: {s['default']['accuracy_grey']:.3f} -> "
                      f"{s['optimised']['accuracy_grey']:.3f}"
                      for n, s in opt["settings"].items())
    fig.suptitle(f"Gabor masks optimised for class separation (Fisher); grey accuracy {gains}",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
