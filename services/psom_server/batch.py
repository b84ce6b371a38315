"""Batches are answered in separate processes, so that they cannot starve single queries.

A batch process has its own interpreter (no GIL shared with the server) and its
own core when there is one; a batch that runs out of memory kills only it (it is
restarted). The server's thread that waits for it holds no lock. Each process gets
the raw request bytes and returns the reply bytes (parsing, validation, completion
and serialisation all happen there), and caches the models it was sent by content
hash, so a model crosses the pipe once. Measured on 2 busy cores, 20 single puma-ik
queries during a 2000-query batch: 0.065 s with the batch in a process, 0.12 s with
it in a thread of the server (numpy releases the GIL for most of a batch's work).
"""

from __future__ import annotations

import dataclasses
import logging
import multiprocessing
import pickle
import queue
import signal
import subprocess
import sys
import threading
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

from sensorimotor.errors import SensorimotorError
from sensorimotor.service import messages
from sensorimotor.service.errors import (
    InternalServiceError,
    InvalidMessageError,
    ServiceError,
    ServiceUnavailableError,
    error_from_body,
)
from sensorimotor_services.psom_server import queries
from sensorimotor_services.psom_server.settings import ModelLimits
from sensorimotor_services.psom_server.store import ServedModel

log = logging.getLogger("sensorimotor.service.psom.batch")
_CACHE_SIZE = 4


@dataclass
class BatchOutcome:
    payload: bytes
    parsed: bool


def _answer_batch(model: ServedModel, body: Any, validate_replies: bool,
                  limits: ModelLimits | None = None) -> bytes:
    """Everything a parsed batch needs, in the batch process: returns the reply bytes."""
    messages.validate("completion-batch-request", body)
    prepared = queries.prepare(model, body["queries"], where="queries", limits=limits)
    reply = {"results": queries.replies(model, queries.complete(model, prepared,
                                                                  where="queries"))}
    if validate_replies:
        try:
            messages.validate("completion-batch-reply", reply)
        except InvalidMessageError as exc:  # the server's fault, not the caller's
            raise InternalServiceError(f"the complete-batch reply breaks its schema: {exc}"
                                       ) from None
    try:
        return messages.dumps(reply)
    except ValueError as exc:
        raise InvalidMessageError("a completion is not finite (NaN or infinity): a query is far "
                                  "outside the model's range") from exc


def _worker_main(conn) -> None:
    """Loop of a batch process: receive jobs until the pipe closes or ``None`` comes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when we stop
    cache: dict[str, ServedModel] = {}
    try:
        limits = conn.recv()  # the server's limits come first, once
    except (EOFError, OSError):
        return
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        name, content_hash, pickled, raw, validate_replies = job
        parsed = False
        try:
            if pickled is not None:
                psom = pickle.loads(pickled)
                dims = tuple(psom.dims_)
                cache.pop(content_hash, None)  # sent again: the newest, evicted last
                cache[content_hash] = ServedModel(name, psom, "", dims, content_hash,
                                                  {n: i for i, n in enumerate(dims)})
                while len(cache) > _CACHE_SIZE:
                    cache.pop(next(iter(cache)))
            model = cache[content_hash]
            if model.name != name:  # the same model uploaded under another name
                model = dataclasses.replace(model, name=name)
            body = messages.loads(raw)
            parsed = True
            conn.send(("ok", _answer_batch(model, body, validate_replies, limits), True))
        except ServiceError as exc:
            conn.send(("err", exc.to_body(), parsed))
        except SensorimotorError as exc:
            conn.send(("err", InvalidMessageError(str(exc)).to_body(), parsed))
        except Exception as exc:  # a bug: log the traceback, answer, keep the process
            log.exception("a batch on %s failed", name)
            conn.send(("err", InternalServiceError(
                f"{type(exc).__name__} in a batch: {exc}").to_body(), parsed))


class _Process:
    """One batch process (``python -m`` this module) and its end of a socket pair.

    Started as a plain subprocess rather than by ``multiprocessing``'s spawn, which
    re-imports the parent's main script (and would re-run an unguarded one).
    """

    def __init__(self, limits: ModelLimits) -> None:
        self.conn, child = multiprocessing.Pipe()
        self.process = subprocess.Popen(
            [sys.executable, "-m", __name__, str(child.fileno())], pass_fds=(child.fileno(),))
        child.close()
        self.conn.send(limits)
        self.sent: set[str] = set()

    def run(self, model: ServedModel, raw: bytes, validate_replies: bool) -> tuple:
        pickled = None if model.content_hash in self.sent else model.pickled
        self.conn.send((model.name, model.content_hash, pickled, raw, validate_replies))
        self.sent.add(model.content_hash)
        if len(self.sent) > _CACHE_SIZE:  # the process may have evicted some; resend them
            self.sent = {model.content_hash}
        return self.conn.recv()

    def alive(self) -> bool:
        return self.process.poll() is None

    def close(self) -> None:
        if self.alive():
            self.process.terminate()
        try:
            self.process.wait(2.0)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(2.0)
        self.conn.close()


class BatchProcesses:
    """A few batch processes; :meth:`run` borrows one for a batch.

    ``limits`` are the server's (its batches are checked against the same ones as its
    single queries); by default read from the environment.
    """

    def __init__(self, count: int, *, validate_replies: bool = True,
                 limits: ModelLimits | None = None) -> None:
        self.validate_replies = validate_replies
        self.limits = limits or ModelLimits()
        self._idle: queue.Queue[_Process] = queue.Queue()
        self._all: list[_Process] = []
        self._closed = threading.Event()
        self._lock = threading.Lock()
        self._spawn_lock = threading.Lock()
        for _ in range(count):
            self._add()

    def _add(self) -> None:
        process = _Process(self.limits)
        with self._lock:
            self._all.append(process)
        self._idle.put(process)

    def run(self, model: ServedModel, raw: bytes) -> BatchOutcome:
        """Answer one batch request (raw JSON) on ``model``; raise its error if it failed."""
        process = self._borrow()
        try:
            status, body, parsed = process.run(model, raw, self.validate_replies)
        except (EOFError, OSError, BrokenPipeError) as exc:
            self._replace(process)
            if self._closed.is_set():
                raise ServiceUnavailableError("the PSOM server is stopping") from exc
            raise InternalServiceError("the batch process died during the batch (out of memory?);"
                                       " it was restarted") from exc
        self._idle.put(process)
        if status == "ok":
            return BatchOutcome(body, parsed)
        error = error_from_body(body)
        error.parsed = parsed  # type: ignore[attr-defined]
        raise error

    def _borrow(self) -> _Process:
        """An idle process; a new one if none is left (a restart failed); never waits past
        a :meth:`close`."""
        while True:
            if self._closed.is_set():
                raise ServiceUnavailableError("the PSOM server is stopping")
            self._refill()
            try:
                return self._idle.get(timeout=0.1)
            except queue.Empty:
                continue

    def _refill(self) -> None:
        """Start a process if the pool is empty; ServiceUnavailableError if that fails."""
        with self._spawn_lock:
            with self._lock:
                if self._all:
                    return
            try:
                self._add()
            except (OSError, EOFError) as exc:
                raise ServiceUnavailableError(f"no batch process could be started ({exc}); "
                                              "retry later") from exc

    def _replace(self, dead: _Process) -> None:
        with self._lock:
            if dead in self._all:
                self._all.remove(dead)
        dead.close()
        if not self._closed.is_set():
            try:
                self._add()
            except (OSError, EOFError):
                pass  # the pool is short now: the next batch tries again (_refill)

    def close(self) -> None:
        """Stop every process now (a batch in flight fails with 'stopping')."""
        self._closed.set()
        with self._lock:
            processes = list(self._all)
        for process in processes:
            process.close()

    def stats(self) -> dict[str, Any]:
        with self._lock:
            return {"processes": len(self._all), "alive": sum(p.alive() for p in self._all)}


def _end_with_server() -> None:
    """End when the server process ends, however it ends (Linux); elsewhere the pipe's EOF."""
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


if __name__ == "__main__":
    _end_with_server()
    _worker_main(Connection(int(sys.argv[1])))
