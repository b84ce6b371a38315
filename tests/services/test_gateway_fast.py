"""The completion fast path answers exactly as the FastAPI route does (in process, Zenoh faked)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from unittest import mock

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sensorimotor.service import messages
from sensorimotor.service.config import ZenohSettings
from sensorimotor.service.errors import (
    RemoteError,
    ServiceTimeoutError,
    ServiceUnavailableError,
)
from sensorimotor_services.gateway.app import create_app
from sensorimotor_services.gateway.fast import CompletionFastPath
from sensorimotor_services.gateway.link import current_request
from sensorimotor_services.gateway.middleware import GatewayMiddleware
from sensorimotor_services.gateway.settings import load_settings

TOKEN = "68b928efa09b1dec518de0aa69e2fcb6"  # random: a placeholder word would be refused
REPLY = (b'{"x":[0.5,0.25],"values":{"u":0.5,"u2":0.25},"s":[0.5],"residual":0.0,'
         b'"iterations":3,"converged":true,"underdetermined":false}')
VALID = [{"x": [0.5, None]}, {"x": [0.5, 0.2], "c": [1, 0.5]}, {"given": {"u": 0.5}},
         {"given": {"u": 0.5}, "weights": {"u2": 0}, "n_starts": 2}, {"x": [1, None], "s0": [0]}]
INVALID = [b"", b"{", b"[]", b'{"x": []}', b'{"x": [true, null]}', b'{"x": ["1", null]}',
           b'{"x": [NaN, null]}', b'{"x": [1e999, null]}', b'{"x": [1], "extra": 1}',
           b'{"given": {"u": false}}', b'{"x": [1], "c": [-1]}', b'{"x": [1], "n_starts": 0}',
           b'{"x": [1], "n_starts": 1.5}', b"[" * 5000 + b"]" * 5000, b"\"\\ud800\""]


class FakeLink:
    """What the routes use of ZenohLink; ``outcome`` is the reply bytes or an error to raise.
    ``asked`` has (key, payload, timeout, service, request id) of each query; with
    ``recording_on``, ``records`` has the (document, request body, reply body) of each
    exchange."""

    def __init__(self, link) -> None:
        self.keys = link.keys
        self.session = object()
        self.outcome: bytes | Exception = REPLY
        self.asked: list[tuple[str, bytes, float, str, str | None]] = []
        self.recording_on = False
        self.records: list[tuple[dict, bytes | None, bytes]] = []

    async def ask(self, key, payload, timeout, service="psom"):
        self.asked.append((key, payload, timeout, service, current_request.get()))
        if isinstance(self.outcome, Exception):
            raise self.outcome
        return self.outcome

    def recording(self) -> bool:
        return self.recording_on

    def record(self, document, request_body, reply_body) -> None:
        self.records.append((document, request_body, reply_body))

    def services(self) -> dict[str, bool]:
        return {"psom": True}


def _app(token: str | None, **settings):
    app = create_app(load_settings(api_token=token, **settings), ZenohSettings(namespace="fast"))
    fake = FakeLink(app.state.link)
    app.state.link = fake
    app.user_middleware[0].kwargs["link_of"] = lambda scope: fake
    return app, fake


def _served(app) -> int:
    middleware = app.middleware_stack
    while not isinstance(middleware, GatewayMiddleware):
        middleware = middleware.app
    return middleware.fast.served


def _call(app, path: str, body: bytes, headers: dict[str, str], method: str = "POST",
          query: bytes = b"", root_path: str = "") -> tuple:
    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1",
             "method": method, "scheme": "http", "path": path, "raw_path": path.encode(),
             "query_string": query, "root_path": root_path, "client": ("127.0.0.1", 1),
             "server": ("127.0.0.1", 8000),
             "headers": [(k.encode(), v.encode()) for k, v in headers.items()]
             + [(b"content-length", str(len(body)).encode())]}
    sent: list[dict] = []
    incoming = [{"type": "http.request", "body": body, "more_body": False}]

    async def receive():
        return incoming.pop() if incoming else {"type": "http.disconnect"}

    async def send(message):
        sent.append(message)

    async def run():
        await app(scope, receive, send)

    asyncio.run(run())
    start = next(m for m in sent if m["type"] == "http.response.start")
    content = b"".join(m.get("body", b"") for m in sent if m["type"] == "http.response.body")
    return start["status"], sorted(start["headers"]), content


def _both(token, path, body, headers, outcome=REPLY, method="POST"):
    """(fast path enabled, fast path disabled) answers, and how many the fast path took."""
    app, fake = _app(token)
    fake.outcome = outcome
    fast = _call(app, path, body, headers, method)
    served = _served(app)
    app, fake = _app(token)
    fake.outcome = outcome
    with mock.patch.object(CompletionFastPath, "model_of", lambda self, scope: None):
        slow = _call(app, path, body, headers, method)
    assert _served(app) == 0
    return fast, slow, served


JSON_HEADERS = {"content-type": "application/json"}


@pytest.mark.parametrize("query", VALID)
def test_valid_queries_take_the_fast_path_with_the_same_answer(query):
    fast, slow, served = _both(None, "/v1/models/parabola/complete", json.dumps(query).encode(),
                               JSON_HEADERS)
    assert served == 1
    assert fast == slow and fast[0] == 200 and fast[2] == REPLY


@pytest.mark.parametrize("body", INVALID)
def test_invalid_bodies_go_to_fastapi_and_get_its_422(body):
    fast, slow, served = _both(None, "/v1/models/parabola/complete", body, JSON_HEADERS)
    assert served == 0
    assert fast == slow and fast[0] in (400, 422)
    messages.validate("error", json.loads(fast[2]))


@pytest.mark.parametrize("outcome", [
    ServiceUnavailableError("the psom service is not running", where="psom"),
    ServiceTimeoutError("no answer within 10 s"),
    RemoteError("unknown_model", 404, "no model 'parabola'", where="name"),
])
def test_service_errors_are_answered_alike(outcome):
    fast, slow, served = _both(None, "/v1/models/parabola/complete", b'{"x": [0.5, null]}',
                               JSON_HEADERS, outcome)
    assert served == 1 and fast == slow and fast[0] == outcome.status


@pytest.mark.parametrize(("path", "headers"), [
    ("/v1/models/parabola/complete/", JSON_HEADERS),       # trailing slash: FastAPI redirects
    ("/v1/models/bad name!/complete", JSON_HEADERS),        # no model has that name: 404
    ("/v1/models/parabola/complete", {"content-type": "text/plain"}),
    ("/v1/models/parabola/complete", {}),
    ("/v1/models/parabola/complete", {"content-type": "application/merge-patch+json"}),
])
def test_other_requests_go_to_fastapi(path, headers):
    fast, slow, served = _both(None, path, b'{"x": [0.5, null]}', headers)
    assert served == 0 and fast == slow


@pytest.mark.parametrize(("authorization", "status", "fast_taken"), [
    (None, 401, 0), ("Bearer wrong-token-wrong-token-00", 401, 0), (f"Basic {TOKEN}", 401, 0),
    (f"Bearer {TOKEN}", 200, 1), (f"bearer {TOKEN}", 200, 1)])
def test_the_token_is_checked_as_fastapi_does(authorization, status, fast_taken):
    headers = dict(JSON_HEADERS)
    if authorization is not None:
        headers["authorization"] = authorization
    fast, slow, served = _both(TOKEN, "/v1/models/parabola/complete", b'{"x": [0.5, null]}',
                               headers)
    assert fast == slow and fast[0] == status and served == fast_taken


_number = st.one_of(st.floats(allow_nan=False, allow_infinity=False, width=32),
                    st.integers(-5, 5))
_value = st.one_of(_number, st.none(), st.booleans(), st.text(max_size=2))
_documents = st.one_of(
    st.fixed_dictionaries({"x": st.lists(_value, max_size=3)},
                          optional={"c": st.lists(_value, max_size=3),
                                    "s0": st.lists(_value, max_size=2),
                                    "n_starts": _value, "given": st.just({})}),
    st.fixed_dictionaries({"given": st.dictionaries(st.sampled_from(["u", "u2"]), _value)},
                          optional={"weights": st.dictionaries(st.sampled_from(["u", "u2"]),
                                                               _value)}),
    st.dictionaries(st.text(max_size=3), _value, max_size=2))


@settings(max_examples=100, deadline=None)
@given(_documents)
def test_fast_and_fastapi_agree_on_any_document(document):
    fast, slow, _ = _both(None, "/v1/models/parabola/complete", json.dumps(document).encode(),
                          JSON_HEADERS)
    assert fast == slow


# -- checks before the body: content type (415), token (401) -------------------------------------
NOT_JSON = [{"content-type": "application/x-www-form-urlencoded"},  # what curl -d sends
            {"content-type": "text/plain"}, {}]


@pytest.mark.parametrize("headers", NOT_JSON)
@pytest.mark.parametrize("path", ["/v1/models/parabola/complete",
                                  "/v1/models/parabola/complete-batch"])
def test_a_body_not_sent_as_json_gets_415_on_both_paths(path, headers):
    fast, slow, served = _both(None, path, b'{"given": {"u": 0.5}}', headers)
    assert served == 0 and fast == slow and fast[0] == 415
    error = messages.validate("error", json.loads(fast[2]))["error"]
    assert error["code"] == "unsupported_media_type" and error["where"] == "Content-Type"
    assert "send Content-Type: application/json" in error["message"]


def test_json_with_parameters_or_a_json_suffix_is_json():
    for content_type in ("application/json; charset=utf-8", "Application/JSON",
                         "application/merge-patch+json"):
        fast, slow, _ = _both(None, "/v1/models/parabola/complete", b'{"given": {"u": 0.5}}',
                              {"content-type": content_type})
        assert fast == slow and fast[0] == 200, content_type


GARBAGE = [b"{not json", b"", b'{"x": []}', b"[" * 5000, b'{"x": [1]}']


@pytest.mark.parametrize("body", GARBAGE)
@pytest.mark.parametrize("headers", [JSON_HEADERS, {"content-type": "text/plain"},
                                     {**JSON_HEADERS, "authorization": "Bearer not-the-token"}])
def test_without_the_token_the_answer_is_401_whatever_the_body(body, headers):
    fast, slow, served = _both(TOKEN, "/v1/models/parabola/complete", body, headers)
    assert served == 0 and fast == slow and fast[0] == 401
    assert (b"www-authenticate", b"Bearer") in fast[1]
    assert json.loads(fast[2])["error"]["code"] == "unauthorized"


def test_without_the_token_an_oversized_body_is_401_not_413():
    app, _ = _app(TOKEN)
    big = b" " * (2 << 20)  # over the default limit of 1 MiB
    assert _call(app, "/v1/models/parabola/complete", big, JSON_HEADERS)[0] == 401
    assert _call(app, "/v1/models/parabola/complete", big,
                 {**JSON_HEADERS, "authorization": f"Bearer {TOKEN}"})[0] == 413


def test_with_the_token_the_body_is_checked():
    headers = {**JSON_HEADERS, "authorization": f"Bearer {TOKEN}"}
    fast, slow, _ = _both(TOKEN, "/v1/models/parabola/complete", b"{not json", headers)
    assert fast == slow and fast[0] == 422
    fast, slow, _ = _both(TOKEN, "/v1/models/parabola/complete", b"{}",
                          {"content-type": "text/plain", "authorization": f"Bearer {TOKEN}"})
    assert fast == slow and fast[0] == 415


@pytest.mark.parametrize("path", ["/healthz", "/docs", "/openapi.json", "/redoc"])
def test_health_and_docs_stay_open_with_a_token(path):
    app, _ = _app(TOKEN)
    assert _call(app, path, b"", {}, "GET")[0] == 200
    assert _call(app, "/v1/models", b"", {}, "GET")[0] == 401
    assert _call(app, "/v1/nothing", b"", {}, "GET")[0] == 401  # no route list for strangers


def test_a_body_that_stops_arriving_gets_408_and_the_connection_closed():
    """uvicorn does not time out a stalled body; the gateway does (body_timeout_s)."""
    app = create_app(load_settings(body_timeout_s=0.2), ZenohSettings(namespace="slow"))
    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1",
             "method": "POST", "scheme": "http", "path": "/v1/arms/puma/fk",
             "raw_path": b"/v1/arms/puma/fk", "query_string": b"", "root_path": "",
             "client": ("127.0.0.1", 1), "server": ("127.0.0.1", 8000),
             "headers": [(b"content-type", b"application/json"), (b"content-length", b"100")]}
    sent: list[dict] = []
    parts = [{"type": "http.request", "body": b'{"joints": [0,', "more_body": True}]

    async def receive():
        if parts:
            return parts.pop()
        await asyncio.sleep(3600)  # the client stalls mid-body

    async def send(message):
        sent.append(message)

    async def run():
        await asyncio.wait_for(app(scope, receive, send), timeout=10)

    started = time.monotonic()
    asyncio.run(run())
    assert time.monotonic() - started < 5
    start = next(m for m in sent if m["type"] == "http.response.start")
    body = json.loads(b"".join(m.get("body", b"") for m in sent
                               if m["type"] == "http.response.body"))
    assert start["status"] == 408 and (b"connection", b"close") in start["headers"]
    assert body["error"]["code"] == "request_timeout" and "0.2 s" in body["error"]["message"]


# -- what each route asks, with which timeout; what the exchange record holds ---------------------
TIMEOUTS = {"timeout_s": 3.0, "batch_timeout_s": 7.0, "admin_timeout_s": 11.0}
PUT_REPLY = (b'{"created":true,"model":{"name":"parabola","intrinsic_dim":1,"embedding_dim":2,'
             b'"grid_shape":[3],"dims":["u","u2"],"n_nodes":3,"content_hash":"sha256:00",'
             b'"source":"uploaded"}}')
MOVE_REPLY = b'{"arm":"puma","outcome":"settled"}'  # passed through as it came


@pytest.mark.parametrize(("method", "path", "body", "outcome", "asked"), [
    ("POST", "/v1/models/parabola/complete", b'{"x": [0.5, null]}', REPLY,
     ("fast/psom/parabola/complete", 3.0, "psom")),
    ("POST", "/v1/models/parabola/complete-batch", b'{"queries": [{"x": [0.5, null]}]}',
     REPLY, ("fast/psom/parabola/complete-batch", 7.0, "psom")),
    ("PUT", "/v1/models/parabola", json.dumps({"nodes": [[0, 0.5, 1]], "prototypes": [
        [0, 0], [0.5, 0.25], [1, 1]]}).encode(), PUT_REPLY, ("fast/psom/parabola/put", 11.0,
                                                             "psom")),
    ("POST", "/v1/arms/puma/fk", b'{"joints": [0.0]}', MOVE_REPLY,
     ("fast/arm/puma/fk", 3.0, "arm-sim")),
    ("POST", "/v1/arms/puma/move", b'{"joints": [0.0]}', MOVE_REPLY,
     ("fast/arm/puma/move", 35.0, "arm-sim")),  # the move's default 30 s, and 5 s to answer
    ("POST", "/v1/arms/puma/move", b'{"joints": [0.0], "timeout_s": 100}', MOVE_REPLY,
     ("fast/arm/puma/move", 105.0, "arm-sim")),
], ids=["complete", "batch", "upload", "fk", "move", "move-with-timeout"])
def test_each_route_asks_its_service_with_its_timeout(method, path, body, outcome, asked):
    for fast_path in (True, False):
        app, fake = _app(None, **TIMEOUTS)
        fake.outcome = outcome
        with contextlib.ExitStack() as stack:
            if not fast_path:
                stack.enter_context(mock.patch.object(CompletionFastPath, "model_of",
                                                      lambda self, scope: None))
            status, _, content = _call(app, path, body, JSON_HEADERS, method)
        assert status in (200, 201) and content == outcome, (status, content)
        [(key, payload, timeout, service, _)] = fake.asked
        assert (key, timeout, service) == asked and payload == body


def test_a_route_that_is_not_post_goes_to_fastapi_whatever_its_body():
    for method in ("PUT", "GET", "PATCH"):
        fast, slow, served = _both(None, "/v1/models/parabola/complete", b'{"x": [0.5, null]}',
                                   JSON_HEADERS, method=method)
        assert served == 0 and fast == slow and fast[0] == 405, (method, fast)


def test_an_unauthorized_reply_of_the_service_is_answered_alike_with_the_bearer_header():
    outcome = RemoteError("unauthorized", 401, "the service wants a token")
    fast, slow, served = _both(None, "/v1/models/parabola/complete", b'{"x": [0.5, null]}',
                               JSON_HEADERS, outcome)
    assert served == 1 and fast == slow and fast[0] == 401
    assert (b"www-authenticate", b"Bearer") in fast[1]


@pytest.mark.parametrize(("authorization", "status"), [
    (f"Bearer  {TOKEN}", 200), (f"BEARER {TOKEN}", 200), (f"Bearer {TOKEN}x", 401),
    (f"Bearer {TOKEN[:-1]}", 401), (f"Bearer{TOKEN}", 401), ("Bearer ", 401)])
def test_the_token_check_edges(authorization, status):
    headers = {**JSON_HEADERS, "authorization": authorization}
    fast, slow, _ = _both(TOKEN, "/v1/models/parabola/complete", b'{"x": [0.5, null]}', headers)
    assert fast == slow and fast[0] == status


def test_a_media_type_outside_application_is_not_json_even_with_a_json_suffix():
    fast, slow, served = _both(None, "/v1/models/parabola/complete", b'{"given": {"u": 0.5}}',
                               {"content-type": "text/plain+json"})
    assert served == 0 and fast == slow and fast[0] == 415


def test_a_body_over_the_limit_gets_413_and_the_connection_closed():
    app, fake = _app(None, max_body_bytes=1024)
    at_limit = b'{"x": [0.5, null]' + b" " * (1024 - 18) + b"}"
    assert len(at_limit) == 1024
    assert _call(app, "/v1/models/parabola/complete", at_limit, JSON_HEADERS)[0] == 200
    status, headers, content = _call(app, "/v1/models/parabola/complete", at_limit + b" ",
                                     JSON_HEADERS)
    assert status == 413 and (b"connection", b"close") in headers
    assert json.loads(content)["error"]["code"] == "payload_too_large"
    assert len(fake.asked) == 1


def test_before_the_zenoh_session_opens_a_completion_is_503_not_a_crash():
    app = create_app(load_settings(), ZenohSettings(namespace="closed"))  # no lifespan ran
    status, _, content = _call(app, "/v1/models/parabola/complete", b'{"x": [0.5, null]}',
                               JSON_HEADERS)
    assert status == 503
    assert json.loads(content)["error"]["message"] == "the gateway is not connected to Zenoh"


def test_the_exchange_record_has_the_request_its_id_and_the_reply():
    for fast_path in (True, False):
        app, fake = _app(None)
        fake.recording_on = True
        with contextlib.ExitStack() as stack:
            if not fast_path:
                stack.enter_context(mock.patch.object(CompletionFastPath, "model_of",
                                                      lambda self, scope: None))
            _call(app, "/v1/models/parabola/complete", b'{"x": [0.5, null]}', JSON_HEADERS,
                  query=b"trace=1")
        [(document, request_body, reply_body)] = fake.records
        [(_, _, _, _, request_id)] = fake.asked
        assert request_id is not None and document["request_id"] == request_id
        assert (document["method"], document["path"], document["query"], document["status"],
                document["content_type"]) == ("POST", "/v1/models/parabola/complete",
                                              "trace=1", 200, "application/json")
        assert request_body == b'{"x": [0.5, null]}' and reply_body == REPLY


def test_no_exchange_is_recorded_when_record_http_is_off_and_a_refused_body_is_unread():
    app, fake = _app(None, record_http=False)
    fake.recording_on = True
    assert _call(app, "/v1/models/parabola/complete", b'{"x": [0.5, null]}',
                 JSON_HEADERS)[0] == 200
    assert fake.records == []
    app, fake = _app(TOKEN)
    fake.recording_on = True
    assert _call(app, "/v1/models/parabola/complete", b'{"x": [0.5, null]}',
                 JSON_HEADERS)[0] == 401
    [(document, request_body, _)] = fake.records
    assert document["status"] == 401 and request_body is None  # recorded as "unread"


def test_behind_a_root_path_the_batch_and_upload_routes_keep_their_own_limits():
    """Mounted under a prefix (ASGI root_path, the path starting with it), the body limit
    was chosen on the full path: batches and uploads got the 1 MiB of the other routes."""
    limits = {"max_body_bytes": 1024, "max_batch_body_bytes": 4096,
              "max_model_body_bytes": 4096}
    batch = b'{"queries": [{"x": [0.5, null]}]' + b" " * 2000 + b"}"
    upload = json.dumps({"nodes": [[0, 0.5, 1]], "prototypes": [[0, 0], [0.5, 0.25], [1, 1]]})
    upload = (upload[:-1] + " " * 2000 + "}").encode()
    for root in ("", "/api"):
        app, fake = _app(None, **limits)
        assert _call(app, f"{root}/v1/models/parabola/complete-batch", batch, JSON_HEADERS,
                     root_path=root)[0] == 200, root
        fake.outcome = PUT_REPLY
        assert _call(app, f"{root}/v1/models/parabola", upload, JSON_HEADERS, "PUT",
                     root_path=root)[0] == 201, root
        fake.outcome = REPLY
        status, _, content = _call(app, f"{root}/v1/models/parabola/complete", batch[:1100],
                                   JSON_HEADERS, root_path=root)  # the other routes' 1 KiB
        assert status == 413, (root, content)
