"""The examples in docs/examples/ run against a real system and do what README says."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "docs" / "examples"


def _run(script: str, *argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(EXAMPLES / script), *argv], capture_output=True,
                          text=True, timeout=120)


def test_zenoh_client_completes_and_sees_its_exchange(system):
    run = _run("zenoh_client.py", "--connect", system.endpoint, "--namespace", system.namespace)
    assert run.returncode == 0, run.stderr
    answer, record = run.stdout.splitlines()
    assert answer.startswith("joint angles (rad): theta1 ") and "residual" in answer
    assert record.startswith(f"exchange on {system.namespace}/exchange/psom/complete: ")


def test_zenoh_client_says_when_nobody_answers(system):
    run = _run("zenoh_client.py", "--connect", system.endpoint, "--namespace",
               f"{system.namespace}-nobody", "--timeout", "2")
    assert run.returncode == 1
    assert "no service answered" in run.stderr and "is the system up?" in run.stderr


def test_zenoh_client_imports_nothing_of_sensorimotor():
    source = (EXAMPLES / "zenoh_client.py").read_text()
    assert "sensorimotor" not in [line.split()[1].split(".")[0] for line in source.splitlines()
                                  if line.startswith(("import ", "from "))]


def test_zenoh_client_reports_the_services_error_document(system):
    spec = importlib.util.spec_from_file_location("zenoh_client", EXAMPLES / "zenoh_client.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    with example.open_client(system.endpoint) as session:
        with pytest.raises(RuntimeError, match=r"^unknown_model \(404\): .*nope"):
            example.complete(session, f"{system.namespace}/psom/nope/complete",
                             {"given": example.POSE}, 10.0)
        with pytest.raises(RuntimeError, match=r"^invalid_request \(422\): .*not of type"):
            example.complete(session, f"{system.namespace}/psom/puma-ik/complete",
                             {"given": {"x": "far"}}, 10.0)
