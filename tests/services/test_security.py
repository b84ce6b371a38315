"""Security: Zenoh on loopback only by default, TLS between the router and the services
(certificates made by the test), and the gateway's guards: token off loopback, body
limits, no stack traces in error bodies, no CORS.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
import socket
import subprocess
import threading
import time
from pathlib import Path

import hosts as hostlib  # tests/services/hosts.py
import httpx
import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from sensorimotor.service.client import AliveServices, query
from sensorimotor.service.config import ZenohSettings, open_session, zenoh_config
from sensorimotor.service.errors import ConfigError, ServiceError
from sensorimotor_services.gateway.settings import GatewaySettings

TOKEN = "dc9a54e1240450ec6ab8aeef7939f265"  # random: a placeholder word would be refused
QUERY = {"given": {"x": 0.6579, "y": -0.0197, "z": -0.0314}}
LIMIT = 64 * 1024  # the shared system's body limit (conftest.GATEWAY_ENV)


# -- Zenoh stays on this machine unless told otherwise ----------------------------------------
def _listening(pid: int) -> list[tuple[str, str]]:
    """(protocol, local address) of every listening TCP or bound UDP socket of ``pid``."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    found = []
    for proto, listen_state in (("tcp", "0A"), ("tcp6", "0A"), ("udp", None), ("udp6", None)):
        for line in Path(f"/proc/{pid}/net/{proto}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[9] in inodes and (listen_state is None or fields[3] == listen_state):
                found.append((proto, _address(fields[1])))
    return found


def _address(hex_address: str) -> str:
    host, port = hex_address.split(":")
    raw = bytes.fromhex(host)
    if len(raw) == 4:
        ip = ipaddress.IPv4Address(raw[::-1])
    else:  # /proc writes IPv6 as four little-endian 32-bit words
        ip = ipaddress.IPv6Address(b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4)))
    return f"{ip}:{int(port, 16)}"


def test_every_process_listens_on_loopback_only(system):
    for name in ("router", "psom", "gateway"):
        sockets = _listening(system.processes[name].pid)
        assert sockets, f"{name} listens on nothing?"
        for proto, address in sockets:
            ip = ipaddress.ip_address(address.rsplit(":", 1)[0])
            assert ip.is_loopback, f"{name} listens on {proto} {address}"


def test_default_zenoh_configuration_is_loopback_without_multicast_and_timestamped():
    config = zenoh_config(ZenohSettings())
    assert json.loads(config.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]
    assert json.loads(config.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("timestamping/enabled")) is True
    assert json.loads(config.get_json("access_control/enabled")) is False  # see the README


def test_samples_carry_their_publishers_timestamp(system):
    got, arrived = [], threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        got.append(sample.timestamp)
        arrived.set()

    subscriber = system.session.declare_subscriber(
        system.keys.exchange("psom", "complete"), on_sample)
    try:
        deadline = time.monotonic() + 10
        while not arrived.is_set():  # the server learns of the subscriber asynchronously
            query(system.session, system.keys.psom_complete("puma-ik"), QUERY)
            arrived.wait(0.2)
            assert time.monotonic() < deadline
    finally:
        subscriber.undeclare()
    stamp = got[0]
    assert stamp is not None
    assert abs(stamp.get_time_as_ntp64().as_nanos() / 1e9 - time.time()) < 60


# -- TLS between router and services ----------------------------------------------------------
def _key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _write_key(key, path: Path) -> str:
    path.write_bytes(key.private_bytes(serialization.Encoding.PEM,
                                       serialization.PrivateFormat.PKCS8,
                                       serialization.NoEncryption()))
    return str(path)


def _write_cert(cert: x509.Certificate, path: Path) -> str:
    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return str(path)


def make_certificates(folder: Path, names: tuple[str, ...] = ("router", "service", "intruder")
                      ) -> dict[str, str]:
    """A CA, and certificates for ``localhost`` signed by it (server and client use), with
    the common names ``names``."""
    now = datetime.datetime.now(datetime.UTC)
    ca_key = _key()
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "sensorimotor test CA")])
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
          .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
          .not_valid_before(now - datetime.timedelta(minutes=5))
          .not_valid_after(now + datetime.timedelta(days=1))
          .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
          .add_extension(x509.KeyUsage(True, False, False, False, False, True, True, False,
                                       False), critical=True)
          .sign(ca_key, hashes.SHA256()))
    out = {"ca": _write_cert(ca, folder / "ca.pem")}
    for who in names:
        key = _key()
        cert = (x509.CertificateBuilder()
                .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, who)]))
                .issuer_name(ca_name).public_key(key.public_key())
                .serial_number(x509.random_serial_number())
                .not_valid_before(now - datetime.timedelta(minutes=5))
                .not_valid_after(now + datetime.timedelta(days=1))
                .add_extension(x509.SubjectAlternativeName([
                    x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]),
                    critical=False)
                .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                      ExtendedKeyUsageOID.CLIENT_AUTH]),
                               critical=False)
                .sign(ca_key, hashes.SHA256()))
        out[f"{who}_cert"] = _write_cert(cert, folder / f"{who}.pem")
        out[f"{who}_key"] = _write_key(key, folder / f"{who}.key")
    return out


def access_control(namespace: str, common_names: list[str]) -> dict:
    """The router's access control: only these certificate common names may do anything,
    and only under the namespace (the README's configuration)."""
    return {"enabled": True, "default_permission": "deny",
            "rules": [{"id": "namespace", "permission": "allow", "flows": ["ingress", "egress"],
                       "messages": ["put", "delete", "declare_subscriber", "query", "reply",
                                    "declare_queryable", "liveliness_token",
                                    "declare_liveliness_subscriber", "liveliness_query"],
                       "key_exprs": [f"{namespace}/**"]}],
            "subjects": [{"id": "services", "cert_common_names": common_names}],
            "policies": [{"rules": ["namespace"], "subjects": ["services"]}]}


def tls_config(certs: dict[str, str], who: str) -> dict:
    """Zenoh configuration: mutual TLS, everyone trusting the test CA only."""
    return {"transport": {"link": {"tls": {
        "root_ca_certificate": certs["ca"],
        "listen_certificate": certs[f"{who}_cert"], "listen_private_key": certs[f"{who}_key"],
        "connect_certificate": certs[f"{who}_cert"], "connect_private_key": certs[f"{who}_key"],
        "enable_mtls": True, "verify_name_on_connect": True}}}}


@pytest.fixture(scope="module")
def tls_system(tmp_path_factory, new_system, tools):
    """Router on a TLS endpoint; PSOM server and gateway as its clients over TLS only."""
    tmp = tmp_path_factory.mktemp("tls")
    certs = make_certificates(tmp)
    system = new_system(tmp)
    for who in ("router", "service"):
        config = tls_config(certs, who)
        if who == "router":
            config["access_control"] = access_control(system.namespace, ["service"])
        (tmp / f"{who}.json5").write_text(json.dumps(config))
    port = tools.free_port()
    system.endpoint = f"tls/localhost:{port}"
    service_config = ["--mode", "client", "--zenoh-config", str(tmp / "service.json5")]
    router = tools.spawn("serve", "router", "--listen", system.endpoint, "--zenoh-config",
                         str(tmp / "router.json5"), "--log-level", "WARNING")
    system.processes["router"] = router
    try:
        tools.wait_for_port(port, router)
        system.session = open_session(ZenohSettings(
            mode="client", connect=(system.endpoint,), namespace=system.namespace,
            config_file=str(tmp / "service.json5")))
        system.alive = AliveServices(system.session, system.keys)
        for name, extra in (("psom", ["--models-dir", str(system.models_dir)]),
                            ("gateway", ["--port", str(system.http_port)])):
            process = tools.spawn("serve", name, *extra, *system.common(), *service_config)
            system.processes[name] = process
            system.wait_alive(name, process)
        yield system, certs, tmp, port
    finally:
        system.close()


def test_the_system_runs_over_tls(tls_system):
    system, _, _, _ = tls_system
    reply = query(system.session, system.keys.psom_complete("puma-ik"), QUERY, timeout=30)
    assert reply["x"][6:9] == pytest.approx([0.6579, -0.0197, -0.0314], abs=0.02)
    with httpx.Client(base_url=system.url, timeout=30) as http:
        response = http.post("/v1/models/puma-ik/complete", json=QUERY)
    assert response.status_code == 200 and len(response.json()["x"]) == 15
    for name in ("psom", "gateway"):  # clients of the router: they listen on nothing
        zenoh_sockets = [a for p, a in _listening(system.processes[name].pid)
                         if not a.endswith(f":{system.http_port}")]
        assert zenoh_sockets == [], f"{name} listens on {zenoh_sockets}"


def _try_session(settings: ZenohSettings, timeout: float = 2.0) -> bool:
    """Whether a session opens and sees the PSOM server within ``timeout`` s (a client that
    cannot connect fails to open, or opens on nothing). A refusal takes the whole timeout,
    so it is short; the one session that must get in is given longer (a loaded machine)."""
    try:
        session = open_session(settings)
    except ConfigError:  # the router refused the session
        return False
    try:
        with AliveServices(session, settings.keys) as alive:
            return alive.wait_for(["psom"], timeout)
    finally:
        session.close()


def test_plain_tcp_and_clients_without_a_certificate_are_refused(tls_system, tmp_path):
    system, certs, _, port = tls_system
    base = {"mode": "client", "namespace": system.namespace}
    plain = ZenohSettings(connect=(f"tcp/127.0.0.1:{port}",), **base)
    assert not _try_session(plain)
    anonymous = tmp_path / "anonymous.json5"  # trusts the CA, but shows no certificate
    anonymous.write_text(json.dumps({"transport": {"link": {"tls": {
        "root_ca_certificate": certs["ca"]}}}}))
    assert not _try_session(ZenohSettings(connect=(system.endpoint,),
                                          config_file=str(anonymous), **base))
    stranger = tmp_path / "stranger"  # a certificate from another CA
    stranger.mkdir()
    other = make_certificates(stranger, ("service",))
    wrong = tmp_path / "wrong.json5"
    wrong.write_text(json.dumps(tls_config({**other, "ca": certs["ca"]}, "service")))
    assert not _try_session(ZenohSettings(connect=(system.endpoint,), config_file=str(wrong),
                                          **base))
    good = tmp_path / "good.json5"
    good.write_text(json.dumps(tls_config(certs, "service")))
    assert _try_session(ZenohSettings(connect=(system.endpoint,), config_file=str(good),
                                      **base), timeout=30.0)


def test_access_control_shuts_out_a_certificate_it_does_not_name(tls_system, tmp_path):
    """The intruder's certificate is from the right CA, so TLS lets it in; the router's
    access control names only the services' certificate, so it can ask nothing."""
    system, certs, _, _ = tls_system
    intruder = tmp_path / "intruder.json5"
    intruder.write_text(json.dumps(tls_config(certs, "intruder")))
    settings = ZenohSettings(mode="client", connect=(system.endpoint,),
                             namespace=system.namespace, config_file=str(intruder))
    with open_session(settings) as session:
        with pytest.raises(ServiceError):
            query(session, system.keys.psom_models(), timeout=2.0)
    member = tmp_path / "member.json5"
    member.write_text(json.dumps(tls_config(certs, "service")))
    with open_session(settings.with_changes(config_file=str(member))) as session:
        assert query(session, system.keys.psom_models(), timeout=10.0)["models"]


# -- the gateway off loopback ------------------------------------------------------------------
@pytest.mark.skipif(not hostlib.available(), reason="network namespaces need root, 'ip netns'")
def test_gateway_bound_off_loopback_wants_the_token(tmp_path):
    """The gateway on a test host's own address (not loopback), asked from another host."""
    common = ["--namespace", "smsec", "--log-level", "WARNING"]
    endpoint = "tcp/127.0.0.1:7447"
    with hostlib.Hosts(("gateway",)) as net:
        address = net.address("gateway")
        refused = net.popen("gateway", ["serve", "gateway", "--host", address, "--connect",
                                        endpoint, *common], stderr=subprocess.PIPE, text=True)
        _, err = refused.communicate(timeout=60)
        assert refused.returncode != 0 and "SENSORIMOTOR_API_TOKEN" in err
        processes = [net.popen("gateway", ["serve", "router", "--listen", endpoint, *common])]
        try:
            processes.append(net.popen("gateway", [
                "serve", "psom", "--connect", endpoint, "--models-dir", str(tmp_path / "m"),
                *common]))
            processes.append(net.popen("gateway", [
                "serve", "gateway", "--host", address, "--port", "8000", "--connect", endpoint,
                *common], env={**os.environ, "SENSORIMOTOR_API_TOKEN": TOKEN}))
            url = f"http://{address}:8000"

            def ask(path: str, headers: dict | None = None) -> int:
                with httpx.Client(base_url=url, timeout=10) as http:
                    return http.get(path, headers=headers).status_code

            deadline = time.monotonic() + 120
            while True:  # from the hub: another host, reaching the gateway over its link
                try:
                    if net.run_in("hub", ask, "/healthz") == 200:
                        break
                except httpx.HTTPError:
                    pass
                assert all(p.poll() is None for p in processes)
                assert time.monotonic() < deadline, "the gateway did not come up"
                time.sleep(0.1)
            assert net.run_in("hub", ask, "/v1/models") == 401
            assert net.run_in("hub", ask, "/v1/models",
                              {"Authorization": "Bearer not-the-token-at-all-xx"}) == 401
            assert net.run_in("hub", ask, "/v1/models",
                              {"Authorization": f"Bearer {TOKEN}"}) == 200
        finally:
            for process in reversed(processes):
                hostlib.stop(process)


TRIVIAL_TOKENS = [
    (" " * 20, "is blank"), ("\t\n", "is blank"),
    (f" {TOKEN}", "whitespace around it"), (f"{TOKEN}\n", "whitespace around it"),
    (f"{TOKEN[:16]} {TOKEN[16:]}", "whitespace in it"), ("x" * 16, "only 1 different"),
    ("ab" * 16, "only 2 different"), ("changemechangeme", "placeholder word 'changeme'"),
    ("MyPassword123456", "placeholder word 'password'"),
    ("0123456789-secret", "placeholder word 'secret'"),
    (f"token-{TOKEN}", "placeholder word 'token'"), ("example.example.", "'example'"),
    ("3f9a0c7d1e2b4a6", "15 characters, fewer than 16"),
]


@pytest.mark.parametrize(("token", "reason"), TRIVIAL_TOKENS)
@pytest.mark.parametrize("host", ["0.0.0.0", "127.0.0.1"])
def test_trivial_tokens_are_refused(host, token, reason):
    with pytest.raises(ValueError, match=reason) as refused:
        GatewaySettings(host=host, api_token=token)
    assert "SENSORIMOTOR_API_TOKEN" in str(refused.value) and "openssl rand" in str(refused.value)


def test_a_random_token_is_accepted():
    assert GatewaySettings(host="0.0.0.0", api_token=TOKEN).api_token.get_secret_value() == TOKEN


@pytest.mark.parametrize(("token", "reason"), [(" " * 20, "is blank"),
                                               ("changemechangeme", "contains the placeholder")])
def test_the_gateway_does_not_start_with_a_trivial_token(tools, token, reason):
    gateway = tools.spawn("serve", "gateway", "--host", "0.0.0.0", "--port",
                          str(tools.free_port()), env={"SENSORIMOTOR_API_TOKEN": token},
                          stderr=subprocess.PIPE, text=True)
    _, err = gateway.communicate(timeout=60)
    assert gateway.returncode != 0
    assert f"SENSORIMOTOR_API_TOKEN {reason}" in err, err
    assert "Value error" not in err and "Traceback" not in err, err


def _chunks(total: int, size: int = 16 * 1024):
    sent = 0
    while sent < total:
        yield b" " * min(size, total - sent)
        sent += size


def test_body_limits_hold_with_and_without_content_length(http):
    big = b'{"x":[' + b"0.5," * (LIMIT // 4) + b'0.5]}'
    assert http.post("/v1/models/puma-ik/complete", content=big,
                     headers={"content-type": "application/json"}).status_code == 413
    chunked = http.post("/v1/models/puma-ik/complete", content=_chunks(LIMIT + 1),
                        headers={"content-type": "application/json"})
    assert chunked.status_code == 413
    assert chunked.json()["error"]["code"] == "payload_too_large"
    lying = _raw_request(http, b"POST /v1/models/puma-ik/complete HTTP/1.1\r\nHost: x\r\n"
                         b"Content-Type: application/json\r\nContent-Length: 10\r\n\r\n"
                         + b" " * (LIMIT + 100))
    assert lying.split(b" ", 2)[1] in (b"422", b"413", b"400")
    assert http.post("/v1/models/puma-ik/complete", json=QUERY).status_code == 200


def _raw_request(http: httpx.Client, payload: bytes) -> bytes:
    host, port = str(http.base_url).split("//", 1)[1].rstrip("/").rsplit(":", 1)
    with socket.create_connection((host, int(port)), timeout=10) as sock:
        sock.sendall(payload)
        return sock.recv(65536)


BAD_REQUESTS = [
    ("POST", "/v1/models/puma-ik/complete", b"{not json", "application/json"),
    ("POST", "/v1/models/puma-ik/complete", b"[" * 20_000 + b"]" * 20_000, "application/json"),
    ("POST", "/v1/models/puma-ik/complete", b'{"x": [NaN]}', "application/json"),
    ("POST", "/v1/models/puma-ik/complete", b"\xff\xfe\x00", "application/json"),
    ("POST", "/v1/models/puma-ik/complete", b'{"x": [1]}', "text/plain"),
    ("POST", "/v1/models/puma-ik/complete", b"", "application/json"),
    ("POST", "/v1/models/puma-ik/complete-batch", b'{"queries": "all"}', "application/json"),
    ("PUT", "/v1/models/bad%00name", b"{}", "application/json"),
    ("PUT", "/v1/models/x", b'{"nodes": [[0, 0]], "prototypes": [[1], [1]]}',
     "application/json"),
    ("GET", "/v1/models/" + "a" * 5000, b"", ""),
    ("DELETE", "/v1/models", b"", ""),
    ("GET", "/no/such/route", b"", ""),
    ("POST", "/v1/models/%2e%2e/complete", b"{}", "application/json"),
]


@pytest.mark.parametrize(("method", "path", "body", "content_type"), BAD_REQUESTS,
                         ids=[f"{m} {p[:40]} {b[:12]!r}" for m, p, b, _ in BAD_REQUESTS])
def test_error_bodies_hold_no_stack_trace(http, method, path, body, content_type):
    headers = {"content-type": content_type} if content_type else {}
    response = http.request(method, path, content=body, headers=headers)
    assert 400 <= response.status_code < 500, (response.status_code, response.text[:300])
    text = response.text
    for leak in ("Traceback", 'File "', ".py\"", "line ", "site-packages"):
        assert leak not in text, f"{leak!r} in {text[:300]}"
    error = response.json()["error"]
    assert set(error) <= {"code", "status", "message", "where", "details"}


def test_cors_is_off_by_default(http):
    origin = {"Origin": "https://evil.example"}
    preflight = http.options("/v1/models/puma-ik/complete", headers={
        **origin, "Access-Control-Request-Method": "POST",
        "Access-Control-Request-Headers": "content-type"})
    assert "access-control-allow-origin" not in preflight.headers
    assert preflight.status_code in (404, 405)
    simple = http.post("/v1/models/puma-ik/complete", json=QUERY, headers=origin)
    assert simple.status_code == 200
    assert not [h for h in simple.headers if h.lower().startswith("access-control-")]


@pytest.mark.parametrize("token", ["3f9a0c7d1e2b4a6c",  # 16 characters: the shortest allowed
                                   "abcdabcdabcdabcd"])  # 4 different characters: the fewest
def test_a_token_at_the_bounds_is_accepted(token):
    assert GatewaySettings(host="0.0.0.0", api_token=token).api_token.get_secret_value() == token


@pytest.mark.parametrize("host", ["127.0.0.1", "127.0.0.2", "localhost", "::1"])
def test_loopback_needs_no_token(host):
    assert GatewaySettings(host=host).api_token is None


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "192.168.1.10", "gateway.lab"])
def test_any_other_address_needs_the_token(host):
    with pytest.raises(ValueError, match=f"binding the gateway to {host} exposes it"):
        GatewaySettings(host=host)


@pytest.mark.parametrize("field", ["max_body_bytes", "max_batch_body_bytes",
                                   "max_model_body_bytes"])
def test_a_body_limit_below_1_kib_is_refused(field):
    assert getattr(GatewaySettings(**{field: 1024}), field) == 1024
    with pytest.raises(ValueError, match="greater than or equal to 1024"):
        GatewaySettings(**{field: 1023})


def test_a_model_upload_may_be_larger_than_the_other_bodies(http):
    """The model route has its own limit (1 MiB here, 64 KiB for the rest): an upload of
    100 KiB is taken."""
    doc = json.dumps({"nodes": [[0.0, 0.5, 1.0]], "prototypes": [[0.0, 0.0], [0.5, 0.25],
                                                                  [1.0, 1.0]]})
    body = doc[:-1] + " " * (100 * 1024) + "}"
    assert LIMIT < len(body) < 1024 * 1024
    response = http.put("/v1/models/big-upload", content=body,
                        headers={"content-type": "application/json"})
    assert response.status_code == 201, response.text[:300]
    assert http.delete("/v1/models/big-upload").status_code == 204


def test_a_body_of_exactly_the_limit_is_taken_with_and_without_content_length(http):
    query = json.dumps(QUERY).encode()
    padding = b" " * (LIMIT - len(query))  # JSON may begin with blanks
    assert len(padding + query) == LIMIT
    for content in (padding + query, iter([padding, query])):  # the second one chunked
        response = http.post("/v1/models/puma-ik/complete", content=content,
                             headers={"content-type": "application/json"})
        assert response.status_code == 200, response.text[:300]
