"""The result of a replay: one outcome per exchange or stream, printable and as JSON."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from sensorimotor.recording.compare import Difference, Tolerance

Status = Literal["match", "differ", "error"]
MAX_SHOWN = 8
"""Differences printed per exchange (the JSON report has them all)."""


@dataclass
class Outcome:
    """How one replayed exchange (or one output stream) compared with the recording."""

    label: str
    kind: str
    status: Status
    differences: list[Difference] = field(default_factory=list)
    detail: str = ""
    log_time: int = 0
    not_ready: bool = False
    """Answered ``not_ready`` where the recording has another answer (a model being made)."""

    def as_dict(self) -> dict[str, Any]:
        return {"label": self.label, "kind": self.kind, "status": self.status,
                "detail": self.detail, "log_time": self.log_time,
                "differences": [d.as_dict() for d in self.differences]}


@dataclass
class ReplayReport:
    """Everything a replay found; :meth:`exit_code` is 0 only when all matched."""

    source: str
    tolerance: Tolerance
    outcomes: list[Outcome] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def count(self, status: Status) -> int:
        return sum(o.status == status for o in self.outcomes)

    def exit_code(self) -> int:
        return 0 if self.outcomes and all(o.status == "match" for o in self.outcomes) else 1

    def as_dict(self) -> dict[str, Any]:
        return {
            "recording": self.source,
            "tolerance": {"rtol": self.tolerance.rtol, "atol": self.tolerance.atol,
                          "ignored_fields": list(self.tolerance.ignore)},
            "replayed": len(self.outcomes), "matched": self.count("match"),
            "differed": self.count("differ"), "errors": self.count("error"),
            "ok": self.exit_code() == 0,
            "outcomes": [o.as_dict() for o in self.outcomes],
            "skipped": [{"label": label, "reason": reason} for label, reason in self.skipped],
            "warnings": self.warnings,
        }

    def format(self, verbose: bool = False) -> str:
        lines = [f"warning: {w}" for w in self.warnings]
        for outcome in self.outcomes:
            if outcome.status == "match" and not verbose:
                continue
            lines.append(f"{outcome.status.upper():6} {outcome.label}"
                         + (f": {outcome.detail}" if outcome.detail else ""))
            for diff in outcome.differences[:MAX_SHOWN]:
                lines.append(f"         {diff}")
            if len(outcome.differences) > MAX_SHOWN:
                lines.append(f"         ... {len(outcome.differences) - MAX_SHOWN} more "
                             "differences (see --json)")
        if verbose:
            lines += [f"skip   {label}: {reason}" for label, reason in self.skipped]
        if not self.outcomes:
            lines.append("nothing to replay in this recording")
        lines.append(f"replayed {len(self.outcomes)} from {self.source}: "
                     f"{self.count('match')} match, {self.count('differ')} differ, "
                     f"{self.count('error')} could not be replayed; "
                     f"{len(self.skipped)} left out (--verbose lists them)")
        return "\n".join(lines)
