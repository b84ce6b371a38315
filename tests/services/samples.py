"""A subscription that keeps every JSON sample on a key expression, with a condition to wait
on: the one way the service tests wait for something a service publishes (no sleeps).

Subscribe *before* causing what is to be published, then :meth:`Samples.wait` for it.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable


class Samples:
    """Every sample on ``key_expr`` (parsed JSON), in arrival order."""

    def __init__(self, session, key_expr: str) -> None:
        self.messages: list[dict] = []
        self.cond = threading.Condition()
        self.sub = session.declare_subscriber(key_expr, self._on)

    def _on(self, sample) -> None:
        raw = sample.payload.to_bytes()
        try:
            document = json.loads(raw)
        except ValueError:  # kept, so that a predicate sees it (and fails on it) too
            document = {"raw": raw.decode("utf-8", "replace")}
        with self.cond:
            self.messages.append(document)
            self.cond.notify_all()

    def mark(self) -> int:
        """How many samples arrived so far (for ``wait(..., since=mark)``)."""
        with self.cond:
            return len(self.messages)

    def wait(self, predicate: Callable[[dict], bool] = lambda _m: True,
             timeout: float = 120.0, since: int = 0) -> dict:
        """The newest sample (from index ``since`` on) satisfying ``predicate``; fails the
        test if none arrives within ``timeout`` s."""
        with self.cond:
            found: list[dict] = []

            def ready() -> bool:
                found[:] = [m for m in self.messages[since:] if predicate(m)]
                return bool(found)
            assert self.cond.wait_for(ready, timeout), "no such message in time"
            return found[-1]

    def wait_count(self, n: int, timeout: float = 120.0) -> list[dict]:
        """All samples so far, once there are at least ``n``."""
        with self.cond:
            assert self.cond.wait_for(lambda: len(self.messages) >= n, timeout), \
                f"{len(self.messages)} of {n} messages in {timeout} s"
            return list(self.messages)

    def close(self) -> None:
        self.sub.undeclare()

    def __enter__(self) -> Samples:
        return self

    def __exit__(self, *_exc) -> None:
        self.close()
