"""Save and load LLM networks as ``.npz`` files (arrays plus a JSON header, no pickles)."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from sensorimotor.llm.adaptive import AdaptiveSchedule
from sensorimotor.llm.errors import ModelFileError

FORMAT = "sensorimotor.llm/1"


def save_model(model, path) -> None:
    """Write ``model`` (a fitted LLMRegressor or LLMClassifier) to ``path``."""
    header = {"format": FORMAT, "class": type(model).__name__, "params": model.get_params()}
    arrays = model._arrays()
    with open(Path(path), "wb") as fh:
        np.savez(fh, header=np.array(json.dumps(header)), **arrays)


def load_model(path):
    """Read a model written by :func:`save_model`; returns the estimator."""
    from sensorimotor.llm.estimators import LLMClassifier, LLMRegressor

    classes = {"LLMRegressor": LLMRegressor, "LLMClassifier": LLMClassifier}
    try:
        with np.load(Path(path), allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise ModelFileError(f"cannot read LLM model file {path}: {exc}") from exc
    try:
        header = json.loads(str(arrays.pop("header")))
    except (KeyError, json.JSONDecodeError) as exc:
        raise ModelFileError(f"{path} is not an LLM model file (no header)") from exc
    if header.get("format") != FORMAT or header.get("class") not in classes:
        raise ModelFileError(f"{path} has format {header.get('format')!r}, expected {FORMAT!r}")
    params = dict(header["params"])
    if params.get("schedule") is not None:
        sched = params["schedule"]
        params["schedule"] = AdaptiveSchedule(
            n_epochs=sched["n_epochs"], batch_size=sched["batch_size"],
            eps_start=tuple(sched["eps_start"]), eps_end=tuple(sched["eps_end"]))
    if params.get("som_topology") is not None and isinstance(params["som_topology"][0], int):
        params["som_topology"] = tuple(params["som_topology"])
    model = classes[header["class"]](**params)
    model._set_arrays(arrays)
    return model
