"""The paper's experiments, each reproduced beside the paper's figure and real peers.

Each experiment is a module of this package with:

- ``DESCRIPTION``: one line for ``--help``;
- ``run(*, seed: int = 0, progress: bool = True) -> dict``: the result document
  ``{"experiment": name, "results": [...], "peers": [...], "paper": {...}}``;
- ``format_table(result: dict) -> str``: a plain-text table, ours beside the paper's;
- ``plot(result: dict, path: str) -> None``: the picture (PNG).

Experiments are listed here by module path and imported only when run, so that
``sensorimotor --help`` stays fast and one broken experiment cannot break another.
"""

from __future__ import annotations

import importlib
from types import ModuleType

EXPERIMENTS: dict[str, str] = {
    "puma-position": "sensorimotor.experiments.puma_position",
    "puma-ik": "sensorimotor.experiments.puma_ik",
    "redundant-arm": "sensorimotor.experiments.redundant_arm",
    "objects": "sensorimotor.experiments.objects",
    "zoom": "sensorimotor.experiments.zoom",
    "zoom-validation": "sensorimotor.experiments.zoom_validation",
    "hand-posture": "sensorimotor.experiments.hand_posture",
}


def load(name: str) -> ModuleType:
    """Import the module of experiment ``name`` (a key of :data:`EXPERIMENTS`)."""
    return importlib.import_module(EXPERIMENTS[name])


def available() -> list[str]:
    """Names of the experiments whose module exists in this installation."""
    names = []
    for name, module in EXPERIMENTS.items():
        if importlib.util.find_spec(module) is not None:
            names.append(name)
    return names
