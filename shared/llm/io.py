"""Save and load LLM networks as ``.npz`` files (arrays plus a JSON header, no pickles)."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from sensorimotor.errors import InvalidInputError
from sensorimotor.llm.adaptive import AdaptiveSchedule
from sensorimotor.llm.errors import InvalidParameterError, ModelFileError
from sensorimotor.llm.validation import as_labels

FORMAT = "sensorimotor.llm/1"


def save_model(model, path) -> None:
    """Write ``model`` (a fitted LLMRegressor or LLMClassifier) to ``path``.

    The header holds the constructor arguments and ``target_ndim`` (1 when the
    regressor was fitted on a 1-D target, so that its :meth:`predict` gives shape (n,)
    after loading too); the arrays hold the ``n_nodes_`` nodes actually trained.
    """
    header = {"format": FORMAT, "class": type(model).__name__,
              "params": model._json_params(), "target_ndim": 1 if model._y_1d else 2}
    arrays = model._arrays()
    with open(Path(path), "wb") as fh:
        np.savez(fh, header=np.array(json.dumps(header)), **arrays)


_NDIM = {"w_in": 2, "w_out": 2, "A": 3, "x_mean": 1, "x_std": 1, "scale": 0}
_FLAGS = ("activity_weighted", "standardize", "normalize_distance", "progress", "stratified")


def load_model(path):
    """Read a model written by :func:`save_model`; returns the estimator.

    The header and every array are checked before the model is built; anything a
    model file cannot hold raises :class:`ModelFileError` naming the fault.
    """
    from sensorimotor.llm.estimators import LLMClassifier, LLMRegressor

    classes = {"LLMRegressor": LLMRegressor, "LLMClassifier": LLMClassifier}
    arrays = _read_arrays(path)
    header = _read_header(arrays.pop("header", None), path, classes)
    model = _build(classes[header["class"]], header["params"], path)
    classifier = header["class"] == "LLMClassifier"
    _check_arrays(arrays, model, path, classifier)
    model._set_arrays(arrays)
    target_ndim = header.get("target_ndim", 2)  # files written before it was recorded: 2
    if target_ndim not in (1, 2) or isinstance(target_ndim, bool) or (
            target_ndim == 1 and (classifier or model.n_outputs_ != 1)):
        raise ModelFileError(f"{path}: 'target_ndim' must be 2, or 1 for a regressor with "
                             f"one output; got {target_ndim!r}")
    model._y_1d = target_ndim == 1
    return model


def _read_arrays(path) -> dict[str, np.ndarray]:
    try:
        data = np.load(Path(path), allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ModelFileError(f"cannot read LLM model file {path}: {exc}") from exc
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise ModelFileError(f"{path} holds a single array (.npy), not an .npz LLM model file")
    with data:
        try:
            return {k: data[k] for k in data.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise ModelFileError(f"cannot read the arrays of LLM model file {path}: {exc}") from exc


def _read_header(raw, path, classes) -> dict:
    if raw is None or raw.dtype.kind != "U" or raw.ndim != 0:
        raise ModelFileError(f"{path} is not an LLM model file (no JSON header string)")
    try:
        header = json.loads(str(raw))
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"{path} has a header that is not valid JSON: {exc}") from exc
    if not isinstance(header, dict):
        raise ModelFileError(f"{path} has a header that is a JSON {type(header).__name__}, "
                             "not an object")
    if header.get("format") != FORMAT:
        raise ModelFileError(f"{path} has format {header.get('format')!r}, expected {FORMAT!r}")
    if header.get("class") not in classes:
        raise ModelFileError(f"{path} holds class {header.get('class')!r}, expected one of "
                             f"{sorted(classes)}")
    if not isinstance(header.get("params"), dict):
        raise ModelFileError(f"{path} has no 'params' object in its header")
    return header


def _build(cls, params: dict, path):
    """The estimator for the header's ``params``, checked by the constructor's own checks."""
    params = dict(params)
    for flag in _FLAGS:
        if flag in params and not isinstance(params[flag], bool):
            raise ModelFileError(f"{path}: parameter {flag!r} must be true or false, "
                                 f"got {params[flag]!r}")
    try:
        params["schedule"] = _schedule(params.get("schedule"))
        topo = params.get("som_topology")
        if isinstance(topo, list) and topo and all(isinstance(v, int) for v in topo):
            params["som_topology"] = tuple(topo)
        model = cls(**params)
        model._validate_params()
    except TypeError as exc:  # an unknown keyword argument
        raise ModelFileError(f"{path} has an invalid parameter: {exc}") from exc
    except InvalidParameterError as exc:
        raise ModelFileError(f"{path} has an invalid parameter: {exc}") from exc
    return model


def _schedule(sched) -> AdaptiveSchedule | None:
    if sched is None:
        return None
    if not isinstance(sched, dict):
        raise InvalidParameterError(f"schedule must be an object or null, got {sched!r}")
    sched = {k: tuple(v) if isinstance(v, list) else v for k, v in sched.items()}
    return AdaptiveSchedule(**sched)


def _check_arrays(arrays: dict, model, path, classifier: bool) -> None:
    """Check each array's dtype and shape against the parameters of ``model``."""
    names = set(_NDIM) | ({"classes"} if classifier else set())
    missing, extra = sorted(names - arrays.keys()), sorted(arrays.keys() - names)
    if missing or extra:
        raise ModelFileError(f"{path}: missing arrays {missing}, unexpected arrays {extra}")
    for name, ndim in _NDIM.items():
        a = arrays[name]
        if a.dtype.kind != "f" or a.ndim != ndim or not np.all(np.isfinite(a)):
            raise ModelFileError(f"{path}: array {name!r} must be finite floats with {ndim} "
                                 f"dimensions, got dtype {a.dtype}, shape {a.shape}")
    n, n_in = arrays["w_in"].shape
    m_out = arrays["w_out"].shape[1]
    # a stratified classifier trains at most one node per sample of a class, so it may
    # hold fewer than n_nodes nodes, but at least one per class
    fewer = classifier and model.stratified and m_out <= n <= model.n_nodes
    if n != model.n_nodes and not fewer:
        allowed = (f"{m_out} to {model.n_nodes}" if classifier and model.stratified
                   else f"{model.n_nodes}")
        raise ModelFileError(f"{path}: array 'w_in' has {n} rows (nodes), expected "
                             f"{allowed} (n_nodes={model.n_nodes})")
    expected = {"w_in": (n, n_in), "w_out": (n, m_out),
                "A": (n, m_out, n_in), "x_mean": (n_in,), "x_std": (n_in,)}
    if classifier:
        expected["classes"] = (m_out,)
    for name, shape in expected.items():
        if arrays[name].shape != shape or 0 in shape:
            raise ModelFileError(f"{path}: array {name!r} has shape {arrays[name].shape}, "
                                 f"expected {shape} ({n} nodes, n_nodes={model.n_nodes})")
    if np.any(arrays["x_std"] <= 0) or not float(arrays["scale"]) > 0:
        raise ModelFileError(f"{path}: 'x_std' and 'scale' must be > 0")
    if classifier:
        _check_classes(arrays["classes"], path)


def _check_classes(classes: np.ndarray, path) -> None:
    try:
        labels = as_labels(classes, "classes")
    except InvalidInputError as exc:
        raise ModelFileError(f"{path}: array 'classes' is invalid: {exc}") from exc
    if len(np.unique(labels)) != len(labels):
        raise ModelFileError(f"{path}: array 'classes' repeats a label")
