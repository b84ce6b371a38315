"""Trained models a service needs before it can work: loaded from a cache, or trained once.

A service that learns at start (the vision classifier, the zoom cascade) does it on a
background thread, so that it is alive (liveliness token) at once and says "still
training" instead of hanging; the result is saved under the cache folder, keyed by a
hash of everything that shapes it (the settings that matter and the sensorimotor
version), so the next start loads it in milliseconds.

Cache folder: ``$SENSORIMOTOR_CACHE_DIR``, else ``$XDG_CACHE_HOME/sensorimotor``, else
``~/.cache/sensorimotor``.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import logging
import os
import shutil
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Generic, TypeVar

from sensorimotor import __version__
from sensorimotor.errors import SensorimotorError
from sensorimotor.service.errors import NotReadyError, ServiceUnavailableError

CACHE_ENV = "SENSORIMOTOR_CACHE_DIR"
log = logging.getLogger("sensorimotor.service.trained")
M = TypeVar("M")


def cache_root() -> Path:
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "sensorimotor"


def code_digest(*modules: str) -> str:
    """A hash of the source files of ``modules`` (dotted names): the code that trains a model
    is part of its recipe, so a changed training code never loads a stale cached model."""
    digest = hashlib.sha256()
    for name in modules:
        spec = importlib.util.find_spec(name)
        if spec is None or spec.origin is None:
            raise ModuleNotFoundError(f"no module {name}")
        digest.update(name.encode() + b"\0" + Path(spec.origin).read_bytes())
    return digest.hexdigest()[:16]


def cache_path(kind: str, recipe: dict[str, Any]) -> Path:
    """The cache folder of a model of ``kind`` made from ``recipe`` (JSON-able)."""
    text = json.dumps({"kind": kind, "version": __version__, "recipe": recipe}, sort_keys=True)
    return cache_root() / kind / hashlib.sha256(text.encode()).hexdigest()[:16]


class Trained(Generic[M]):
    """A model obtained on a background thread: from ``path`` if given, else from the cache,
    else by ``train()`` (then saved to the cache).

    Parameters
    ----------
    kind : a word for logs and the cache folder (``vision``, ``attention``).
    recipe : what shapes the model (its cache key).
    train : builds the model (long).
    save, load : write the model into a folder / read it from one.
    path : a folder to load from instead (no training, no cache).
    """

    def __init__(self, kind: str, recipe: dict[str, Any], train: Callable[[], M],
                 save: Callable[[M, Path], None], load: Callable[[Path], M],
                 path: Path | None = None) -> None:
        self.kind = kind
        self.recipe = recipe
        self._train, self._save, self._load = train, save, load
        self.path = path
        self.model: M | None = None
        self.source = ""
        self.seconds = 0.0
        self.error: str | None = None
        self.ready = threading.Event()
        self._started = time.monotonic()
        self._thread: threading.Thread | None = None
        self._start_lock = threading.Lock()

    def start(self, on_ready: Callable[[M], None] | None = None) -> None:
        """Obtain the model on a background thread (once; later calls do nothing)."""
        with self._start_lock:
            if self._thread is not None:
                return

            def work() -> None:
                self._obtain()
                if self.model is not None and on_ready is not None:
                    on_ready(self.model)
            self._started = time.monotonic()  # "so far" counts from here, not from __init__
            self._thread = threading.Thread(target=work, name=f"{self.kind}-training",
                                            daemon=True)
            self._thread.start()

    def get(self) -> M:
        """The model; :class:`NotReadyError` while it is made, :class:`ServiceUnavailableError`
        if making it failed."""
        if self.model is not None:
            return self.model
        if self._thread is None:
            raise NotReadyError(f"the {self.kind} model is made on the first request or "
                                "frame; it has just begun: retry shortly")
        if self.error is not None:
            raise ServiceUnavailableError(f"the {self.kind} model could not be made: "
                                          f"{self.error}")
        raise NotReadyError(
            f"the {self.kind} service is still training its model "
            f"({time.monotonic() - self._started:.0f} s so far); retry shortly")

    def _obtain(self) -> None:
        started = time.monotonic()
        try:
            if self.path is not None:
                self.model, self.source = self._load(self.path), str(self.path)
            else:
                folder = cache_path(self.kind, self.recipe)
                if folder.is_dir():
                    try:
                        self.model, self.source = self._load(folder), f"cache {folder}"
                    except (OSError, ValueError, KeyError, SensorimotorError) as exc:
                        log.warning("the cached %s model %s is unusable (%s); training again",
                                    self.kind, folder, exc)
                if self.model is None:
                    self.model = self._train()
                    self.source = f"trained, cached in {folder}"
                    self._store(folder)
        except (OSError, ValueError, SensorimotorError) as exc:
            self.error = f"{type(exc).__name__}: {exc}"
            log.error("the %s model could not be made: %s", self.kind, self.error)
        finally:
            self.seconds = time.monotonic() - started
            self.ready.set()
        if self.model is not None:
            log.info("%s model ready in %.1f s (%s)", self.kind, self.seconds, self.source)

    def _store(self, folder: Path) -> None:
        """Save atomically: into a temporary sibling, then rename (a rival start may win)."""
        folder.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}."))
        try:
            self._save(self.model, tmp)
            os.replace(tmp, folder)
        except OSError as exc:
            log.warning("could not cache the %s model in %s: %s", self.kind, folder, exc)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
