"""Model uploads that are huge, degenerate or too slow to complete are refused with 4xx
and never replace a good model (in memory, on disk, or after a restart).

The PSOM server runs with small limits (1000 nodes, worst-case completion work 2e8,
batch work 1e9) so that the refusals need only small bodies.
"""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sensorimotor.service import client, messages
from sensorimotor.service.errors import ServiceError
from tests.services.conftest import wait_health

GOOD = "good"
AXIS = [0.0, 0.5, 1.0]
SQUARE = {"nodes": [AXIS, AXIS], "dims": ["u", "v", "w"],
          "prototypes": [[u, v, u * v] for u in AXIS for v in AXIS]}
QUERY = {"given": {"u": 0.3, "v": 0.8}}
MAX_MODEL_BODY = 256 * 1024
PSOM_ENV = {"SENSORIMOTOR_PSOM_MAX_NODES": "1000", "SENSORIMOTOR_PSOM_MAX_WORK": "2e8",
            "SENSORIMOTOR_PSOM_MAX_BATCH_WORK": "1e9",
            "SENSORIMOTOR_PSOM_MAX_REQUEST_BYTES": str(2 * MAX_MODEL_BODY)}
GATEWAY_ENV = {"SENSORIMOTOR_GATEWAY_MAX_MODEL_BODY_BYTES": str(MAX_MODEL_BODY)}


def cube(n: int, D: int, **options) -> dict:
    """An n x n x n grid in D dimensions (prototypes: a smooth map, not degenerate)."""
    axis = [i / (n - 1) for i in range(n)]
    protos = [[a + k * b + k * k * c for k in range(D)] for a in axis for b in axis for c in axis]
    doc = {"nodes": [axis, axis, axis], "prototypes": protos}
    if options:
        doc["options"] = options
    return doc


def with_(**changes) -> dict:
    return {**SQUARE, **changes}


BAD: dict[str, tuple[bytes, int, str]] = {
    # name: (body, status, code)
    "huge body": (json.dumps({**SQUARE, "metadata": {"pad": "x" * MAX_MODEL_BODY}}).encode(),
                  413, "payload_too_large"),
    "too many nodes": (json.dumps(with_(nodes=[list(range(40)), list(range(40))],
                                        prototypes=[[i, j, 0.0] for i in range(40)
                                                    for j in range(40)])).encode(),
                       422, "invalid_model"),
    "duplicate nodes": (json.dumps(with_(nodes=[[0.0, 0.5, 0.5], AXIS])).encode(), 422,
                        "invalid_model"),
    "NaN prototype": (json.dumps(with_(prototypes=[[float("nan"), 0.0, 0.0]]
                                       + SQUARE["prototypes"][1:])).encode(), 422,
                      "invalid_request"),
    "infinite prototype": (json.dumps(SQUARE).replace("0.25", "1e999", 1).encode(), 422,
                           "invalid_request"),
    "0-length axis": (json.dumps(with_(nodes=[[], AXIS])).encode(), 422, "invalid_request"),
    "one-node axis": (json.dumps(with_(nodes=[[0.5], AXIS],
                                       prototypes=SQUARE["prototypes"][:3])).encode(), 422,
                      "invalid_request"),
    "no axis": (json.dumps(with_(nodes=[])).encode(), 422, "invalid_request"),
    "all prototypes equal": (json.dumps(with_(prototypes=[[1.0, 2.0, 3.0]] * 9)).encode(),
                             422, "invalid_model"),
    "too few prototypes": (json.dumps(with_(prototypes=SQUARE["prototypes"][:8])).encode(),
                           422, "invalid_model"),
    "ragged prototypes": (json.dumps(with_(prototypes=[[0.0, 0.0]]
                                           + SQUARE["prototypes"][1:])).encode(), 422,
                          "invalid_model"),
    "huge prototype values": (json.dumps(with_(prototypes=[[1e200, 0.0, 0.0]]
                                               + SQUARE["prototypes"][1:])).encode(), 422,
                              "invalid_model"),
    "duplicate dimension names": (json.dumps(with_(dims=["u", "u", "w"])).encode(), 422,
                                  "invalid_model"),
    "wrong number of names": (json.dumps(with_(dims=["u", "v"])).encode(), 422,
                              "invalid_model"),
    "boolean node": (json.dumps(with_(nodes=[[0.0, True, 1.0], AXIS])).encode(), 422,
                     "invalid_request"),
    "inverted bounds": (json.dumps(with_(options={"bounds": [[1.0, 0.0], [0.0, 1.0]]})).encode(),
                        422, "invalid_model"),
    "too slow to complete": (json.dumps(cube(10, 10, max_iter=1000, n_starts=64)).encode(), 422,
                             "invalid_model"),
    "too many starts": (json.dumps(with_(options={"n_starts": 65})).encode(), 422,
                        "invalid_model"),
    "too many iterations": (json.dumps(with_(options={"max_iter": 100_000})).encode(), 422,
                            "invalid_model"),
    "not JSON": (b"nodes=1&prototypes=2", 422, "invalid_request"),
    "empty": (b"", 422, "invalid_request"),
}


@pytest.fixture(scope="module")
def store(tmp_path_factory, new_system):
    system = new_system(tmp_path_factory.mktemp("bad-models"),
                        {"psom": PSOM_ENV, "gateway": GATEWAY_ENV})
    try:
        system.start_router()
        system.start_psom()
        system.start_gateway()
        with httpx.Client(base_url=system.url, timeout=60.0) as http:
            assert http.put(f"/v1/models/{GOOD}", json=SQUARE).status_code in (200, 201)
            yield system, http, snapshot(system, http)
    finally:
        system.close()


def snapshot(system, http: httpx.Client) -> dict:
    """What must not change: the served hash, a completion, the stored file."""
    return {"hash": http.get(f"/v1/models/{GOOD}").json()["content_hash"],
            "x": http.post(f"/v1/models/{GOOD}/complete", json=QUERY).json()["x"],
            "file": (system.models_dir / f"{GOOD}.psom.json").read_bytes()}


def assert_good_intact(system, http: httpx.Client, before: dict) -> None:
    assert snapshot(system, http) == before


@pytest.mark.parametrize("case", list(BAD))
def test_bad_upload_is_refused_over_http_and_the_good_model_stays(store, case):
    system, http, before = store
    body, status, code = BAD[case]
    response = http.put(f"/v1/models/{GOOD}", content=body,
                        headers={"content-type": "application/json"})
    assert response.status_code == status, response.text
    error = response.json()["error"]
    assert error["code"] == code, error
    assert "Traceback" not in response.text and len(response.content) < 8192
    assert_good_intact(system, http, before)


@pytest.mark.parametrize("case", [c for c in BAD if c not in ("huge body", "empty")])
def test_bad_upload_is_refused_over_zenoh_too(store, case):
    system, http, before = store
    body, status, _code = BAD[case]
    with pytest.raises(ServiceError) as refused:
        client.query(system.session, system.keys.psom_model_put(GOOD), payload=body,
                     timeout=30)
    assert 400 <= refused.value.status < 500 and refused.value.status == status
    assert_good_intact(system, http, before)


def test_payload_over_the_servers_limit_is_refused_unparsed_over_zenoh(store):
    system, http, before = store
    body = json.dumps({**SQUARE, "metadata": {"pad": "x" * (2 * MAX_MODEL_BODY)}}).encode()
    with pytest.raises(ServiceError) as refused:
        client.query(system.session, system.keys.psom_model_put(GOOD), payload=body)
    assert refused.value.code == "payload_too_large"
    assert_good_intact(system, http, before)


def test_queries_that_would_take_too_long_are_refused(store):
    system, http, _ = store
    assert http.put("/v1/models/cube", json=cube(10, 10)).status_code in (200, 201)
    fine = {"x": [None, None, None] + [0.5 + 0.1 * k for k in range(7)]}
    assert http.post("/v1/models/cube/complete", json=fine).status_code == 200
    slow = http.post("/v1/models/cube/complete", json={**fine, "n_starts": 64})
    assert slow.status_code == 422
    assert slow.json()["error"]["where"] == "n_starts"
    batch = http.post("/v1/models/cube/complete-batch", json={"queries": [fine] * 300})
    assert batch.status_code == 422 and "split it" in batch.json()["error"]["message"]
    assert http.post("/v1/models/cube/complete-batch",
                     json={"queries": [fine] * 20}).status_code == 200


def test_bad_uploads_beside_completions_never_disturb_them(store):
    system, http, before = store
    bad = [BAD[c][0] for c in ("duplicate nodes", "all prototypes equal", "too slow to complete")]

    def complete(_i: int) -> tuple[int, list]:
        response = http.post(f"/v1/models/{GOOD}/complete", json=QUERY)
        return response.status_code, response.json().get("x")

    def upload(i: int) -> int:
        return http.put(f"/v1/models/{GOOD}", content=bad[i % len(bad)],
                        headers={"content-type": "application/json"}).status_code

    with ThreadPoolExecutor(4) as pool:
        uploads = pool.map(upload, range(12))
        answers = list(pool.map(complete, range(60)))
    assert set(uploads) == {422}
    assert all(status == 200 and x == before["x"] for status, x in answers)
    assert_good_intact(system, http, before)


_number = st.floats(-10, 10, allow_nan=False)
_mutation = st.one_of(
    st.tuples(st.just("nodes"), st.lists(st.lists(_number, max_size=4), max_size=3)),
    st.tuples(st.just("prototypes"), st.lists(st.lists(_number, min_size=3, max_size=3),
                                              max_size=10)),
    st.tuples(st.just("prototypes"), st.just([[1.0, 1.0, 1.0]] * 9)),
    st.tuples(st.just("dims"), st.lists(st.sampled_from(["u", "v", "w", ""]), max_size=4)),
    st.tuples(st.just("options"), st.fixed_dictionaries({}, optional={
        "max_iter": st.integers(-5, 5000), "n_starts": st.integers(-1, 100),
        "margin": st.floats(-1, 1e300), "bounds": st.lists(st.lists(_number, max_size=3),
                                                           max_size=3)})),
)


@settings(max_examples=60, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(mutation=_mutation)
def test_any_upload_is_either_served_whole_or_leaves_the_model_as_it_was(store, mutation):
    """Property: a refused upload changes nothing; an accepted one is served as uploaded."""
    system, http, before = store
    field, value = mutation
    document = {**SQUARE, field: value}
    key = system.keys.psom_model_put(GOOD)
    try:
        reply = client.query(system.session, key, document, timeout=30)
    except ServiceError as refused:
        assert 400 <= refused.status < 500, refused.to_body()
        assert_good_intact(system, http, before)
        return
    messages.validate("model-put-reply", reply)
    assert http.get(f"/v1/models/{GOOD}").json()["content_hash"] == reply["model"]["content_hash"]
    restored = client.query(system.session, key, SQUARE, timeout=30)
    assert restored["model"]["content_hash"] == before["hash"]


def test_after_a_restart_the_good_model_is_still_the_one_served(store):
    system, http, before = store
    assert system.stop("psom") == 0
    system.start_psom()
    wait_health(http, 200)  # the gateway sees the token come back
    assert_good_intact(system, http, before)
