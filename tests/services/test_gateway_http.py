"""HTTP round trips through the real gateway and PSOM server (see conftest.System)."""

from __future__ import annotations

import json
import math
import threading
import time

import httpx
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sensorimotor.service import messages

POSE = {"x": 0.6579, "y": -0.0197, "z": -0.0314, "ax": 0.9853, "ay": 0.0331, "az": -0.1677,
        "nx": -0.1696, "ny": 0.313, "nz": -0.9345}
PUMA_DIMS = ["theta1", "theta2", "theta3", "theta4", "theta5", "theta6", *POSE]
POSITIONAL = {"x": [None] * 6 + list(POSE.values())}
PARABOLA = {"nodes": [[0.0, 0.5, 1.0]], "prototypes": [[0.0, 0.0], [0.5, 0.25], [1.0, 1.0]],
            "dims": ["u", "u2"]}


def post(http: httpx.Client, path: str, body) -> httpx.Response:
    content = body if isinstance(body, bytes | str) else json.dumps(body)
    return http.post(path, content=content, headers={"content-type": "application/json"})


def assert_error(response: httpx.Response, status: int, code: str | None = None,
                 where: str | None = None) -> dict:
    assert response.status_code == status, response.text[:500]
    body = response.json()
    messages.validate("error", body)
    assert body["error"]["status"] == status
    if code is not None:
        assert body["error"]["code"] == code, body
    if where is not None:
        assert body["error"]["where"] == where, body
    return body["error"]


def test_healthz_lists_alive_services(http):
    response = http.get("/healthz")
    assert response.status_code == 200
    body = messages.validate("health", response.json())
    assert body["status"] == "ok"
    assert body["services"]["psom"] is True and body["services"]["gateway"] is True


def test_models_are_listed_with_their_dimensions(http):
    body = messages.validate("model-list", http.get("/v1/models").json())
    models = {m["name"]: m for m in body["models"]}
    assert {"puma-ik", "puma-position", "redundant-arm"} <= set(models)
    puma = models["puma-ik"]
    assert (puma["intrinsic_dim"], puma["embedding_dim"], puma["grid_shape"]) == (6, 15, [3] * 6)
    assert puma["dims"] == PUMA_DIMS and puma["source"] == "builtin"
    one = http.get("/v1/models/puma-ik").json()
    assert one == puma


def test_named_and_positional_completion_agree(http):
    named = post(http, "/v1/models/puma-ik/complete", {"given": POSE})
    positional = post(http, "/v1/models/puma-ik/complete", POSITIONAL)
    assert named.status_code == positional.status_code == 200, named.text
    a, b = (messages.validate("completion-reply", r.json()) for r in (named, positional))
    assert a["x"] == pytest.approx(b["x"], abs=1e-9)
    assert list(a["values"]) == PUMA_DIMS
    assert [a["values"][n] for n in PUMA_DIMS] == a["x"]
    # the 9 given pose components are reproduced closely; the angles are in their ranges
    assert np.allclose(a["x"][6:9], list(POSE.values())[:3], atol=5e-3)
    assert a["converged"] and not a["underdetermined"] and len(a["s"]) == 6


def test_weights_and_targets_by_name(http):
    # redundant arm: position plus the soft joint-variance constraint of the paper
    body = {"given": {"x": 0.5, "y": 0.8, "z": 0.6, "joint_variance": 0.0},
            "weights": {"joint_variance": 0.01}}
    reply = post(http, "/v1/models/redundant-arm/complete", body).json()
    assert math.dist([reply["values"][k] for k in "xyz"], [0.5, 0.8, 0.6]) < 0.05
    # underdetermined when fewer weighted values than the 6 angles of puma-ik
    under = post(http, "/v1/models/puma-ik/complete", {"given": {"x": 0.6, "y": 0.0, "z": 0.0}})
    assert under.status_code == 200 and under.json()["underdetermined"] is True


def test_batch_answers_in_order_like_single_queries(http):
    queries = [{"given": POSE}, POSITIONAL, {"given": {"x": 0.6, "y": -0.1, "z": 0.0}},
               {"x": [None] * 6 + list(POSE.values()), "c": [0] * 6 + [1] * 3 + [0.1] * 6}]
    response = post(http, "/v1/models/puma-ik/complete-batch", {"queries": queries})
    assert response.status_code == 200, response.text
    results = messages.validate("completion-batch-reply", response.json())["results"]
    assert len(results) == len(queries)
    for query, result in zip(queries, results, strict=True):
        single = post(http, "/v1/models/puma-ik/complete", query).json()
        assert result["x"] == pytest.approx(single["x"], abs=1e-8)


def test_upload_replace_complete_delete(http):
    name = "parabola-crud"
    created = http.put(f"/v1/models/{name}", json=PARABOLA)
    assert created.status_code == 201, created.text
    info = messages.validate("model-put-reply", created.json())
    assert info["created"] is True and info["model"]["source"] == "uploaded"
    assert info["model"]["dims"] == ["u", "u2"] and info["model"]["grid_shape"] == [3]
    reply = post(http, f"/v1/models/{name}/complete", {"given": {"u": 0.3}}).json()
    assert reply["values"]["u2"] == pytest.approx(0.09, abs=1e-9)  # exact: quadratic basis
    doubled = {**PARABOLA, "prototypes": [[u, 2 * v] for u, v in PARABOLA["prototypes"]]}
    replaced = http.put(f"/v1/models/{name}", json=doubled)
    assert replaced.status_code == 200 and replaced.json()["created"] is False
    reply = post(http, f"/v1/models/{name}/complete", {"x": [0.3, None]}).json()
    assert reply["x"][1] == pytest.approx(0.18, abs=1e-9)
    assert http.delete(f"/v1/models/{name}").status_code == 204
    assert_error(http.get(f"/v1/models/{name}"), 404, "unknown_model")
    assert_error(post(http, f"/v1/models/{name}/complete", {"x": [0.3, None]}), 404)
    assert_error(http.delete(f"/v1/models/{name}"), 404)


def test_upload_without_names_gets_default_names(http):
    doc = {"nodes": [[0.0, 1.0]], "prototypes": [[0.0, 1.0], [1.0, 3.0]]}
    assert http.put("/v1/models/line-unnamed", json=doc).status_code == 201
    reply = post(http, "/v1/models/line-unnamed/complete", {"given": {"x0": 0.5}}).json()
    assert reply["values"]["x1"] == pytest.approx(2.0)
    assert http.delete("/v1/models/line-unnamed").status_code == 204


BAD_QUERIES = [
    # (body, status, code, where)
    (b"{not json", 422, "invalid_request", None),
    ({"x": [1.0, 2.0]}, 422, "invalid_query", "x"),
    ({"x": [None] * 15, "c": [1.0] * 14}, 422, "invalid_query", "c"),
    ({**POSITIONAL, "s0": [0.0]}, 422, "invalid_query", "s0"),
    ({"given": {"x": 0.5, "bogus": 1.0}}, 422, "invalid_query", "given.bogus"),
    ({"given": {"x": 0.5}, "weights": {"bogus": 1.0}}, 422, "invalid_query", "weights.bogus"),
    (b'{"x": [NaN' + b", 0" * 14 + b"]}", 422, "invalid_request", None),
    (b'{"given": {"x": Infinity}}', 422, "invalid_request", None),
    (b'{"given": {"x": 1e400}}', 422, "invalid_request", "given.x"),
    ({"given": {"x": True}}, 422, "invalid_request", "given.x"),
    ({"given": {"x": "0.5"}}, 422, "invalid_request", "given.x"),
    ({"x": [True] + [None] * 14}, 422, "invalid_request", "x[0]"),
    ({"x": ["1"] + [None] * 14}, 422, "invalid_request", "x[0]"),
    ({"x": [None] * 15, "c": [1.0] + [0.0] * 14}, 422, "invalid_query", "x[0]"),
    ({"given": {"x": 0.5}, "weights": {"y": 0.5}}, 422, "invalid_query", "weights.y"),
    ({"x": [0.1] * 15, "c": [-1.0] + [1.0] * 14}, 422, "invalid_request", "c[0]"),
    ({"x": [0.1] * 15, "c": [0.0] * 15}, 422, "invalid_query", "c"),
    ({"given": {"x": 0.5}, "weights": {"x": 0.0}}, 422, "invalid_query", "given"),
    ({"x": [0.1] * 15, "c": [False] * 15}, 422, "invalid_request", "c[0]"),
    ({"x": [0.1] * 15, "extra": 1}, 422, "invalid_request", "extra"),
    ({"x": [0.1] * 15, "n_starts": 0}, 422, "invalid_request", "n_starts"),
    ({}, 422, "invalid_request", None),
    ({"given": {"x": 0.5}, "x": [0.1] * 15}, 422, "invalid_request", None),
    ([1, 2, 3], 422, "invalid_request", None),
    (b"[" * 5000 + b"]" * 5000, 422, "invalid_request", None),
]


@pytest.mark.parametrize("body, status, code, where", BAD_QUERIES)
def test_every_bad_query_gets_a_clear_error(http, body, status, code, where):
    error = assert_error(post(http, "/v1/models/puma-ik/complete", body), status, code, where)
    assert error["message"]


FORMS = "x (the D components, null where missing; optional weights c) or given"


@pytest.mark.parametrize(("body", "message"), [
    ({}, f"give {FORMS}"), ({"c": [1.0] * 15}, f"give {FORMS}"),
    ({"weights": {"x": 1.0}}, f"give {FORMS}"),
    ({"given": {"x": 0.5}, "x": [0.1] * 15},
     "give either x (with c) or given (with weights), not both"),
    ({"x": [0.1] * 15, "c": [1.0] * 15, "given": {"x": 0.5}, "weights": {"x": 1.0}},
     "give either x (with c) or given (with weights), not both")])
def test_neither_or_both_forms_are_explained(http, body, message):
    for path, where, sent in (("/v1/models/puma-ik/complete", None, body),
                              ("/v1/models/puma-ik/complete-batch", "queries[1]",
                               {"queries": [POSITIONAL, body]})):
        error = assert_error(post(http, path, sent), 422, "invalid_request", where)
        assert error["message"].startswith(message), error
        assert "got" not in error["message"] and len(error.get("details", [])) <= 1, error


def test_bad_query_in_a_batch_names_its_index(http):
    queries = [POSITIONAL, {"given": {"x": 0.5, "nope": 1.0}}]
    assert_error(post(http, "/v1/models/puma-ik/complete-batch", {"queries": queries}), 422,
                 "invalid_query", "queries[1].given.nope")
    assert_error(post(http, "/v1/models/puma-ik/complete-batch",
                      {"queries": [POSITIONAL, {"x": [False] * 15}]}), 422, "invalid_request",
                 "queries[1].x[0]")
    assert_error(post(http, "/v1/models/puma-ik/complete-batch", {"queries": []}), 422)
    too_many = b'{"queries": [' + b",".join([b'{"x":[1]}'] * 10_001) + b"]}"
    assert_error(post(http, "/v1/models/puma-ik/complete-batch", too_many), 422,
                 "invalid_request", "queries")


def test_bodies_over_the_limits_get_413(http):
    big = {"given": {"x": 0.5}, "weights": {f"w{i}": 0.0 for i in range(8000)}}  # > 64 KiB
    assert_error(post(http, "/v1/models/puma-ik/complete", big), 413, "payload_too_large")
    # the batch route allows more (256 KiB here), the model route more still (1 MiB)
    # 20 queries padded with JSON whitespace to 80 KiB: over the default, under the batch limit
    batch = json.dumps({"queries": [POSITIONAL] * 20}).replace(", ", "," + " " * 250)
    assert 64 * 1024 < len(batch) < 256 * 1024
    assert post(http, "/v1/models/puma-ik/complete-batch", batch).status_code == 200
    assert_error(post(http, "/v1/models/puma-ik/complete-batch", batch + " " * 256 * 1024), 413)
    rows = [[float(i), float(i) ** 2] for i in range(60_000)]
    assert_error(http.put("/v1/models/huge", json={"nodes": [list(range(60_000))],
                                                   "prototypes": rows}), 413)


def test_chunked_body_over_the_limit_gets_413(http):
    def chunks():
        for _ in range(100):
            yield b" " * 1024
    response = http.post("/v1/models/puma-ik/complete", content=chunks(),
                         headers={"content-type": "application/json"})
    assert_error(response, 413)


BAD_UPLOADS = [
    ({"nodes": [[0.0, 1.0]], "prototypes": [[1.0, 1.0], [1.0, 1.0]]}, "prototypes"),  # degenerate
    ({"nodes": [[0.0, 1.0]], "prototypes": [[0.0], [1.0], [2.0]]}, "prototypes"),  # wrong count
    ({"nodes": [[0.0, 1.0]], "prototypes": [[0.0, 1.0], [1.0]]}, "prototypes[1]"),  # ragged
    ({"nodes": [[0.0, 0.0]], "prototypes": [[0.0], [1.0]]}, None),  # duplicate nodes
    ({"nodes": [[0.0]], "prototypes": [[0.0], [1.0]]}, "nodes[0]"),  # one node
    ({"nodes": [list(range(11))] * 3, "prototypes": [[0.0, 1.0]] * 1331}, "nodes"),  # > limit
    ({"nodes": [[0.0, 1.0]], "prototypes": [[0.0, 1.0], [1.0, 2.0]], "dims": ["a"]}, None),
    ({"nodes": [[0.0, 1.0]], "prototypes": [[0.0, True], [1.0, 2.0]]}, "prototypes[0][1]"),
    ({"nodes": [[0.0, 1.0]], "prototypes": [[0.0, 1.0], [1.0, 2.0]],
      "options": {"max_iter": 10**9}}, "options.max_iter"),
]


@pytest.mark.parametrize("doc, where", BAD_UPLOADS)
def test_bad_uploads_are_refused(http, doc, where):
    error = assert_error(http.put("/v1/models/bad-upload", json=doc), 422, where=where)
    assert error["code"] in ("invalid_model", "invalid_request")
    assert_error(http.get("/v1/models/bad-upload"), 404)


def test_names_and_routes(http):
    assert_error(http.put("/v1/models/bad*name", json=PARABOLA), 422, "invalid_model", "name")
    assert_error(http.get("/v1/models/bad*name"), 404)
    assert_error(http.get("/v1/nothing"), 404, "not_found")
    assert_error(http.patch("/v1/models/puma-ik"), 405, "method_not_allowed")


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.recursive(st.none() | st.booleans() | st.floats(allow_nan=False) | st.integers()
                    | st.text(max_size=5),
                    lambda inner: st.lists(inner, max_size=16)
                    | st.dictionaries(st.sampled_from(["x", "c", "s0", "given", "weights",
                                                       "n_starts", "queries", "theta1", "y"]),
                                      inner, max_size=4),
                    max_leaves=40))
def test_no_input_gives_a_500(http, body):
    for path in ("/v1/models/puma-ik/complete", "/v1/models/puma-ik/complete-batch"):
        response = post(http, path, body)
        assert response.status_code in (200, 422), response.text[:500]
        messages.validate("completion-reply" if path.endswith("complete") else
                          "completion-batch-reply", response.json()) \
            if response.status_code == 200 else messages.validate("error", response.json())


def _body_operations(spec: dict) -> list[tuple[str, str]]:
    return [(method, path) for path, operations in spec["paths"].items()
            for method, operation in operations.items() if "requestBody" in operation]


@pytest.mark.parametrize("content_type", ["application/x-www-form-urlencoded", "text/plain",
                                          None])
def test_bodies_not_sent_as_json_get_415_on_every_route(http, content_type):
    """curl -d sends application/x-www-form-urlencoded; FastAPI alone would answer 422
    "Input should be a valid dictionary ..., got b'{...'"."""
    operations = _body_operations(http.get("/openapi.json").json())
    assert len(operations) >= 7  # complete, batch, PUT model, fk, move, detect, locate
    headers = {} if content_type is None else {"content-type": content_type}
    for method, path in operations:
        url = path.format(name="puma-ik", arm="puma")
        response = http.request(method, url, content=json.dumps({"given": {"x": 0.6}}),
                                headers=headers)
        error = assert_error(response, 415, "unsupported_media_type", "Content-Type")
        assert "send Content-Type: application/json" in error["message"], (path, error)
    assert post(http, "/v1/models/puma-ik/complete", {"given": POSE}).status_code == 200


def test_every_body_route_documents_415(http):
    spec = http.get("/openapi.json").json()
    for method, path in _body_operations(spec):
        assert "415" in spec["paths"][path][method]["responses"], (method, path)


def test_every_documented_error_is_the_error_body(http):
    """FastAPI's own 422 shape ({"detail": [...]}) is never sent, so it is never promised."""
    spec = http.get("/openapi.json").json()
    assert "HTTPValidationError" not in str(spec)
    for path, operations in spec["paths"].items():
        for method, operation in operations.items():
            for status, response in operation["responses"].items():
                if status.startswith(("4", "5")) and path != "/healthz":
                    assert "ErrorBody" in str(response), (method, path, status)
    parameter = spec["paths"]["/v1/attention/{camera}/latest"]["get"]["parameters"][0]
    assert parameter["schema"]["examples"] == ["hand"]  # the camera attention watches


def _bound_keys(node, where: str = "") -> list[str]:
    """Where a schema holds pydantic's non-standard ge/le/gt/lt keys (property names aside)."""
    found = []
    if isinstance(node, dict):
        for key, value in node.items():
            if key in ("ge", "le", "gt", "lt") and not where.endswith("/properties"):
                found.append(f"{where}/{key}")
            found += _bound_keys(value, f"{where}/{key}")
    elif isinstance(node, list):
        for i, value in enumerate(node):
            found += _bound_keys(value, f"{where}/{i}")
    return found


def test_openapi_bounds_are_minimum_and_maximum(http):
    spec = http.get("/openapi.json").json()
    assert _bound_keys(spec) == []
    schemas = spec["components"]["schemas"]
    for form in ("PositionalQuery", "NamedQuery"):
        n_starts = schemas[form]["properties"]["n_starts"]
        assert (n_starts["minimum"], n_starts["maximum"]) == (1, 64), n_starts
    image = schemas["CameraImage"]["properties"]
    assert image["width"]["minimum"] == 1 and image["width"]["maximum"] == 4096
    assert image["sequence"]["minimum"] == 0 and image["step"]["minimum"] == 1
    assert schemas["Time"]["properties"]["nsec"]["maximum"] == 999_999_999


def test_openapi_examples_work_when_pasted(http):
    spec = http.get("/openapi.json").json()
    assert http.get("/docs").status_code == 200
    sent = 0
    for path, operations in spec["paths"].items():
        for method, operation in operations.items():
            content = operation.get("requestBody", {}).get("content", {})
            for example in content.get("application/json", {}).get("examples", {}).values():
                url = path.replace("{name}", "puma-ik" if method == "post" else "parabola")
                response = http.request(method, url, json=example["value"])
                assert response.status_code in (200, 201), (path, example, response.text[:500])
                sent += 1
    assert sent >= 6
    assert http.delete("/v1/models/parabola").status_code == 204


def test_http_exchanges_are_published(system, http):
    seen: list[dict] = []
    got = threading.Event()

    def keep(sample) -> None:
        seen.append(messages.loads(sample.payload.to_bytes()))
        if any(d["status"] == 422 for d in seen):
            got.set()

    subscriber = system.session.declare_subscriber(system.keys.http_exchange(), keep)
    try:
        deadline = time.monotonic() + 10
        while not seen and time.monotonic() < deadline:  # until the gateway sees us
            post(http, "/v1/models/puma-ik/complete", POSITIONAL)
        post(http, "/v1/models/puma-ik/complete", {"x": [True]})
        assert got.wait(10)
    finally:
        subscriber.undeclare()
    for doc in seen:
        messages.validate("http-exchange", doc)
    ok = next(d for d in seen if d["status"] == 200)
    assert ok["method"] == "POST" and ok["path"] == "/v1/models/puma-ik/complete"
    assert ok["request_body"] == POSITIONAL and len(ok["reply_body"]["x"]) == 15
    assert ok["latency_ms"] > 0
    bad = next(d for d in seen if d["status"] == 422)
    assert bad["reply_body"]["error"]["where"] == "x[0]"


@pytest.mark.parametrize("body, reason", [
    (b"[" * 20_000, "nested too deeply"),
    (b'{"given": {"x": ' + b"9" * 5000 + b"}}", "too large for a 64-bit float"),
])
def test_a_body_fastapi_cannot_parse_gets_the_strict_parsers_reason(http, body, reason):
    response = http.post("/v1/models/puma-ik/complete", content=body,
                         headers={"content-type": "application/json"})
    error = assert_error(response, 422)
    assert reason in error["message"], error


def test_an_error_lists_at_most_ten_details(http):
    error = assert_error(post(http, "/v1/models/puma-ik/complete", {"x": [True] * 15}), 422,
                         "invalid_request", "x[0]")  # 15 faults: the first ten are listed
    assert [d["where"] for d in error["details"]] == [f"x[{i}]" for i in range(10)]
