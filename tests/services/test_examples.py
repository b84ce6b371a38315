"""The examples in docs/examples/ run against a real system and do what README says."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from tests.services.conftest import free_port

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


@pytest.mark.parametrize("script", ["zenoh_client.py", "http_client.py"])
def test_the_clients_import_nothing_of_sensorimotor(script):
    source = (EXAMPLES / script).read_text()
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


def test_http_client_completes_with_and_without_the_soft_constraint(system):
    run = _run("http_client.py", "--url", system.url)
    assert run.returncode == 0, run.stderr
    free, vertical, batch, refused = run.stdout.splitlines()
    assert free.startswith("free ") and vertical.startswith("distal link vertical ")
    assert vertical.endswith("distal link +0.000 from vertical")  # the constraint holds
    assert not free.endswith("+0.000 from vertical")  # and without it the arm goes elsewhere
    assert batch.startswith("batch of 2: residuals ")
    assert refused.startswith("refused as expected: invalid_query (422): 'y' has weight")


def test_http_client_says_when_nothing_answers(system):
    run = _run("http_client.py", "--url", f"http://127.0.0.1:{free_port()}", "--timeout", "2")
    assert run.returncode == 1
    assert "error: " in run.stderr and "is the system up at" in run.stderr
