"""The replay report (services/recorder/report.py): exit code, JSON and JUnit XML."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st

from sensorimotor.recording.compare import Difference, Tolerance
from sensorimotor_services.recorder.report import Outcome, ReplayReport

DIFF = Difference("$.body.x[3]", 0.5, 0.51, "value")


def report(*outcomes: Outcome, **fields) -> ReplayReport:
    return ReplayReport("run.mcap", Tolerance(), outcomes=list(outcomes), **fields)


def suite_of(rep: ReplayReport) -> ET.Element:
    root = ET.fromstring(rep.as_junit().encode("utf-8"))
    assert root.tag == "testsuites"
    [suite] = root.findall("testsuite")
    return suite


def counts(suite: ET.Element) -> tuple[int, ...]:
    return tuple(int(suite.get(a)) for a in ("tests", "failures", "errors", "skipped"))


def test_all_matching_is_one_passing_case_per_exchange():
    rep = report(Outcome("HTTP POST /v1/models/puma-ik/complete", "http", "match",
                         seconds=0.0125),
                 Outcome("zenoh psom/models", "zenoh", "match", seconds=0.25))
    suite = suite_of(rep)
    assert rep.exit_code() == 0 and counts(suite) == (2, 0, 0, 0)
    assert [c.get("time") for c in suite] == ["0.013", "0.250"] and suite.get("time") == "0.263"
    assert [c.get("name") for c in suite] == ["HTTP POST /v1/models/puma-ik/complete",
                                             "zenoh psom/models"]
    assert [c.get("classname") for c in suite] == ["replay.http", "replay.zenoh"]


def test_a_difference_is_a_failure_and_an_unreplayable_exchange_an_error():
    rep = report(Outcome("a", "http", "differ", [DIFF, DIFF]),
                 Outcome("b", "zenoh", "error", detail="no reply within 30 s"),
                 Outcome("c", "zenoh", "match"), skipped=[("GET /healthz", "health")])
    suite = suite_of(rep)
    assert rep.exit_code() == 1 and counts(suite) == (4, 1, 1, 1)
    failure = suite.find("testcase[@name='a']/failure")
    assert failure.get("message") == str(DIFF) and failure.text.count("$.body.x[3]") == 2
    assert suite.find("testcase[@name='b']/error").get("message") == "no reply within 30 s"
    assert suite.find("testcase[@name='GET /healthz']/skipped").get("message") == "health"
    assert all(c.get("time") is not None for c in suite)  # every case, skipped ones too


def test_a_damaged_recording_fails_even_when_every_exchange_matches():
    rep = report(Outcome("a", "http", "match"), damaged={"run.mcap": "1 corrupt chunk(s)"})
    suite = suite_of(rep)
    assert rep.exit_code() == 1 and counts(suite) == (2, 0, 1, 0)
    assert "1 corrupt chunk(s)" in suite.find("testcase/error").get("message")
    assert rep.as_dict()["ok"] is False
    assert rep.as_dict()["damaged"] == [{"part": "run.mcap", "problem": "1 corrupt chunk(s)"}]


def test_nothing_to_replay_is_a_failure_not_a_silent_pass():
    rep = report()
    assert rep.exit_code() == 1 and counts(suite_of(rep)) == (1, 1, 0, 0)


def test_warnings_go_to_system_out():
    suite = suite_of(report(Outcome("a", "http", "match"), warnings=["model mine is gone"]))
    assert suite.find("system-out").text == "warning: model mine is gone"


ANY_TEXT = st.text(st.characters(codec=None, exclude_categories=()))  # lone surrogates too


@given(ANY_TEXT, ANY_TEXT)
def test_any_recorded_text_makes_well_formed_xml(label, value):
    # labels and differences come from recorded payloads: control characters, lone
    # surrogates and markup must still give a parseable report that names the case
    rep = report(Outcome(label, "http", "differ", [Difference("$.s", value, "x", "value")]),
                 warnings=[value])
    suite = suite_of(rep)
    assert counts(suite) == (1, 1, 0, 0)
    if all(c.isprintable() and not 0xD800 <= ord(c) <= 0xDFFF for c in label):
        assert suite.find("testcase").get("name") == label


def test_damaged_parts_given_as_paths_are_kept_as_text():
    rep = report(Outcome("a", "http", "match"), damaged={Path("run_0001.mcap"): "cut"})
    assert rep.damaged == {"run_0001.mcap": "cut"}
    assert rep.as_dict()["damaged"] == [{"part": "run_0001.mcap", "problem": "cut"}]
