"""The gateway when the PSOM server stops, hangs and comes back; tokens; persistence; and
``recordings recover``, which never replaces an existing output unless told to."""

from __future__ import annotations

import signal
import time

import httpx
import pytest

from tests.services.conftest import wait_health, wait_until

TOKEN = "f331d9be6bd549daa25069874f8d6949"  # random: a placeholder word would be refused
AUTH = {"Authorization": f"Bearer {TOKEN}"}
QUERY = {"given": {"x": 0.6579, "y": -0.0197, "z": -0.0314}}
LINE = {"nodes": [[0.0, 1.0]], "prototypes": [[0.0, 1.0], [1.0, 3.0]], "dims": ["a", "b"]}


@pytest.fixture(scope="module")
def guarded(tmp_path_factory, new_system):
    """A system whose gateway wants a token and waits 0.5 s at most for the PSOM server."""
    system = new_system(tmp_path_factory.mktemp("recovery"), {"gateway": {
        "SENSORIMOTOR_API_TOKEN": TOKEN, "SENSORIMOTOR_GATEWAY_TIMEOUT_S": "0.5"}})
    try:
        system.start_router()
        system.start_psom()
        system.start_gateway()
        with httpx.Client(base_url=system.url, timeout=30.0, headers=AUTH) as http:
            yield system, http
    finally:
        system.close()


def test_token_is_required_on_v1_routes_but_not_healthz(guarded):
    system, http = guarded
    with httpx.Client(base_url=system.url) as anonymous:
        assert anonymous.get("/healthz").status_code == 200
        for headers in ({}, {"Authorization": "Bearer wrong-token-wrong-token"},
                        {"Authorization": TOKEN}):
            response = anonymous.get("/v1/models", headers=headers)
            assert response.status_code == 401, headers
            assert response.json()["error"]["code"] == "unauthorized"
            assert response.headers["www-authenticate"] == "Bearer"
    assert http.get("/v1/models").status_code == 200


BODIES = {"garbage": b"{not json", "invalid": b'{"x": []}', "valid": b'{"given": {"x": 0.5}}'}


@pytest.mark.parametrize("body", BODIES.values(), ids=BODIES.keys())
def test_without_the_token_the_body_is_not_looked_at(guarded, body):
    system, http = guarded
    with httpx.Client(base_url=system.url, timeout=30.0) as anonymous:
        for content_type in ("application/json", "text/plain"):
            response = anonymous.post("/v1/models/puma-ik/complete", content=body,
                                      headers={"content-type": content_type})
            assert response.status_code == 401, (content_type, response.text[:300])
            assert response.json()["error"]["code"] == "unauthorized"
    assert http.post("/v1/models/puma-ik/complete", content=body, headers={
        "content-type": "application/json"}).status_code == (200 if body == BODIES["valid"]
                                                              else 422)


def test_without_the_token_a_body_over_the_limit_is_401_not_413(guarded):
    system, http = guarded
    big = b" " * (65 * 1024 * 1024)  # over the default limit of model uploads, 64 MiB
    with httpx.Client(base_url=system.url, timeout=30.0) as anonymous:
        response = anonymous.put("/v1/models/too-big", content=big,
                                 headers={"content-type": "application/json"})
        assert response.status_code == 401, response.text[:300]
        assert anonymous.get("/healthz").status_code == 200  # the connection is still usable
    assert http.put("/v1/models/too-big", content=big,
                    headers={"content-type": "application/json"}).status_code == 413


def test_503_when_the_psom_server_stops_and_recovery_when_it_returns(guarded):
    system, http = guarded
    assert http.put("/v1/models/kept-line", json=LINE).status_code == 201
    assert http.put("/v1/models/gone-line", json=LINE).status_code == 201
    assert http.delete("/v1/models/gone-line").status_code == 204
    assert system.stop("psom") == 0
    system.wait_alive("psom", None, alive=False)
    wait_health(http, 503)
    assert http.get("/healthz").json()["services"]["psom"] is False
    for request in (lambda: http.post("/v1/models/puma-ik/complete", json=QUERY),
                    lambda: http.get("/v1/models"), lambda: http.get("/v1/models/puma-ik")):
        started = time.monotonic()
        response = request()
        elapsed = time.monotonic() - started
        assert response.status_code == 503
        error = response.json()["error"]
        # at once: refused on the missing liveliness token, not after asking (a query that
        # went out and timed out would be a 504 after the gateway's 0.5 s)
        assert error["code"] == "service_unavailable"
        assert "no liveliness token" in error["message"], error
        assert elapsed < 5.0, f"a 503 took {elapsed:.2f} s"  # no hang (wall clock: loose)
    system.start_psom()
    wait_health(http, 200)
    assert http.post("/v1/models/puma-ik/complete", json=QUERY).status_code == 200
    # what was changed at run time survived the restart
    names = [m["name"] for m in http.get("/v1/models").json()["models"]]
    assert "kept-line" in names and "gone-line" not in names and "puma-position" in names
    reply = http.post("/v1/models/kept-line/complete", json={"given": {"a": 0.5}}).json()
    assert reply["values"]["b"] == pytest.approx(2.0)
    # built-ins are read-only, over HTTP as in the store: 409 and nothing changed
    doc = {"nodes": [[0.0, 1.0]], "prototypes": [[0.0, 0.0], [1.0, 1.0]]}
    for response in (http.put("/v1/models/puma-position", json=doc),
                     http.delete("/v1/models/puma-position")):
        assert response.status_code == 409
        assert "built-in model" in response.json()["error"]["message"]
    assert http.get("/v1/models/puma-position").json()["source"] == "builtin"


def test_504_when_the_psom_server_is_too_slow(guarded):
    system, http = guarded
    process = system.processes["psom"]
    process.send_signal(signal.SIGSTOP)  # alive (its token stays) but answers nothing
    try:
        started = time.monotonic()
        response = http.post("/v1/models/puma-ik/complete", json=QUERY)
        elapsed = time.monotonic() - started
    finally:
        process.send_signal(signal.SIGCONT)
    assert response.status_code == 504, response.text
    assert response.json()["error"]["code"] == "timeout"
    assert 0.4 < elapsed < 5.0
    # resumed, it first answers the queries queued meanwhile: until then the gateway may
    # still time out (no event tells the test when it has caught up)
    wait_until(lambda: http.post("/v1/models/puma-ik/complete", json=QUERY).status_code == 200,
               30, "served again after SIGCONT", interval=0.02)


# -- recordings recover: an existing output ---------------------------------------------
def _cut_recording(path):
    """A recording of 50 messages that lost its footer (as after SIGKILL)."""
    from sensorimotor.recording import RecordingWriter, WriterOptions

    with RecordingWriter(path, options=WriterOptions(chunk_size=1024)) as writer:
        for i in range(50):
            writer.write_json("ns/topic", {"i": i, "pad": "x" * 20}, log_time=i + 1)
    path.write_bytes(path.read_bytes()[:-300])
    return path


def test_recover_refuses_an_existing_output_unless_overwrite(tmp_path, capsys):
    """`recordings recover broken.mcap -o yesterday.mcap` replaced a complete recording."""
    from sensorimotor_services.cli import main as cli

    source = _cut_recording(tmp_path / "cut.mcap")
    output = tmp_path / "yesterday.mcap"
    output.write_bytes(b"a recording worth keeping")
    assert cli.main(["recordings", "recover", str(source), "-o", str(output)]) == 2
    err = capsys.readouterr().err
    assert f"sensorimotor: error: {output} exists" in err and "--overwrite" in err
    assert output.read_bytes() == b"a recording worth keeping"
    assert cli.main(["recordings", "recover", str(source), "-o", str(output),
                     "--overwrite"]) == 0
    assert "wrote" in capsys.readouterr().out and output.read_bytes().startswith(b"\x89MCAP")
    # the default output too: a second recovery does not replace the first silently
    assert cli.main(["recordings", "recover", str(source)]) == 0
    assert cli.main(["recordings", "recover", str(source)]) == 2
    assert "cut.recovered.mcap exists" in capsys.readouterr().err
    assert cli.main(["recordings", "recover", str(source), "--overwrite"]) == 0
    # and never over the recording itself, whatever the flag
    assert cli.main(["recordings", "recover", str(source), "-o", str(source),
                     "--overwrite"]) == 2
    assert "the recording itself" in capsys.readouterr().err
