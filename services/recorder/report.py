"""The result of a replay: one outcome per exchange or stream, printable, as JSON and as
JUnit XML (the test report format CI systems show: one test case per replayed exchange)."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import Any, Literal

from sensorimotor.recording.compare import Difference, Tolerance

Status = Literal["match", "differ", "error"]
MAX_SHOWN = 8
"""Differences printed per exchange (the JSON report has them all)."""
_NOT_XML = re.compile("[^\t\n\r\x20-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")


def _xml(text: str) -> str:
    """``text`` with the characters XML 1.0 cannot hold (control characters, lone
    surrogates: a recorded payload may have any) written as ``\\uXXXX``."""
    return _NOT_XML.sub(lambda m: f"\\u{ord(m.group()):04x}", text)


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
    seconds: float = 0.0
    """How long its replay took (asking again while ``not_ready`` included)."""

    def as_dict(self) -> dict[str, Any]:
        return {"label": self.label, "kind": self.kind, "status": self.status,
                "detail": self.detail, "log_time": self.log_time, "seconds": self.seconds,
                "differences": [d.as_dict() for d in self.differences]}


@dataclass
class ReplayReport:
    """Everything a replay found; :meth:`exit_code` is 0 only when all matched in an
    undamaged recording (a damaged part's lost exchanges cannot be vouched for)."""

    source: str
    tolerance: Tolerance
    outcomes: list[Outcome] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    damaged: dict[str, str] = field(default_factory=dict)
    """Damaged parts of the recording (paths, kept as text) and what is wrong with each."""

    def __post_init__(self) -> None:
        self.damaged = {str(part): text for part, text in self.damaged.items()}

    def count(self, status: Status) -> int:
        return sum(o.status == status for o in self.outcomes)

    def exit_code(self) -> int:
        matched = self.outcomes and all(o.status == "match" for o in self.outcomes)
        return 0 if matched and not self.damaged else 1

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
            "damaged": [{"part": part, "problem": text} for part, text in self.damaged.items()],
        }

    def as_junit(self) -> str:
        """The report as JUnit XML: a test suite named for the recording, one test case per
        outcome (a failure where it differs, an error where it could not be replayed), one
        skipped case per exchange left out, and an error case per damaged part."""
        suite = ET.Element("testsuite", name=_xml(f"replay {self.source}"))
        for outcome in self.outcomes:
            case = ET.SubElement(suite, "testcase", classname=f"replay.{outcome.kind}",
                                 name=_xml(outcome.label), time=f"{outcome.seconds:.3f}")
            if outcome.status != "match":
                tag = "failure" if outcome.status == "differ" else "error"
                first = str(outcome.differences[0]) if outcome.differences else outcome.detail
                problem = ET.SubElement(case, tag, message=_xml(first or outcome.status))
                problem.text = _xml("\n".join([outcome.detail] * bool(outcome.detail)
                                              + [str(d) for d in outcome.differences]))
        for label, reason in self.skipped:
            ET.SubElement(ET.SubElement(suite, "testcase", classname="replay.skipped",
                                        name=_xml(label)), "skipped", message=_xml(reason))
        for part, text in self.damaged.items():
            case = ET.SubElement(suite, "testcase", classname="replay.recording",
                                 name=_xml(f"{part} is whole"))
            ET.SubElement(case, "error", message=_xml(f"{part} is damaged: {text}"))
        if not self.outcomes:
            case = ET.SubElement(suite, "testcase", classname="replay.recording",
                                 name="something to replay")
            ET.SubElement(case, "failure", message="nothing to replay in this recording")
        cases = suite.findall("testcase")
        for case in cases:  # some readers (test-reporter, surefire's) require a time
            case.set("time", case.get("time", "0.000"))
        suite.set("tests", str(len(cases)))
        suite.set("time", f"{sum(o.seconds for o in self.outcomes):.3f}")
        for tag, attribute in (("failure", "failures"), ("error", "errors"),
                               ("skipped", "skipped")):
            suite.set(attribute, str(sum(c.find(tag) is not None for c in cases)))
        if self.warnings:
            ET.SubElement(suite, "system-out").text = _xml("\n".join(
                f"warning: {w}" for w in self.warnings))
        tree = ET.ElementTree(ET.Element("testsuites"))
        tree.getroot().append(suite)
        ET.indent(tree)
        return ET.tostring(tree.getroot(), encoding="unicode", xml_declaration=True) + "\n"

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
