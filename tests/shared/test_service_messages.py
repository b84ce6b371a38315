"""Schemas, strict JSON and validation of the service layer's messages."""

from __future__ import annotations

import functools
import json
import math
import time

import jsonschema
import jsonschema_rs
import pytest
from hypothesis import given
from hypothesis import strategies as st

from sensorimotor.service import messages
from sensorimotor.service.errors import InvalidMessageError

EXPECTED = {"completion-request", "completion-reply", "completion-batch-request",
            "completion-batch-reply", "model-upload", "model-info", "model-list",
            "model-put-reply", "model-delete-reply", "error", "exchange", "http-exchange",
            "health", "time"}


def test_every_message_type_has_a_valid_schema():
    names = messages.schema_names()
    assert EXPECTED <= set(names)
    for name in names:
        schema = messages.load_schema(name)
        jsonschema.Draft202012Validator.check_schema(schema)  # the meta-schema accepts it
        assert schema["$id"] == f"{messages.SCHEMA_BASE_URI}{name}.json"
        assert schema.get("title") and schema.get("description")


def test_schema_dir_can_be_moved_by_environment(tmp_path, monkeypatch):
    (tmp_path / "error.json").write_text("{}")
    monkeypatch.setenv(messages.SCHEMA_DIR_ENV, str(tmp_path))
    assert messages.schema_dir() == tmp_path
    monkeypatch.delenv(messages.SCHEMA_DIR_ENV)
    assert (messages.schema_dir() / "completion-request.json").is_file()


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_bundled_schemas_stand_alone_and_judge_alike(name):
    bundled = messages.bundled_schema(name)
    text = json.dumps(bundled)
    assert '"$ref": "https://' not in text and '.json"' not in text.replace(bundled["$id"], "")
    standalone = jsonschema_rs.validator_for(bundled)  # no registry: nothing outside
    samples = [{"x": [1.0, None]}, {"given": {"a": 1}}, {"queries": [{"x": [1]}]},
               {"error": {"code": "c", "status": 404, "message": "m"}}, {"sec": 1, "nsec": 2},
               {"x": [True]}, {}, [], None, {"models": []}, {"created": True}]
    for sample in samples:
        assert standalone.is_valid(sample) == messages.is_valid(name, sample), sample


def test_validation_names_the_fault_and_where():
    with pytest.raises(InvalidMessageError) as info:
        messages.validate("completion-batch-request",
                          {"queries": [{"x": [1.0]}, {"given": {"a": 1.0, "b": "2"}}]})
    assert info.value.where == "queries[1].given.b"
    body = info.value.to_body()
    messages.validate("error", body)
    assert body["error"]["status"] == 422 and "number" in body["error"]["message"]


@pytest.mark.parametrize("raw, fault", [
    (b"NaN", "not a number"), (b"[1, -Infinity]", "not a number"),
    (b"[1e400]", "too large"), (b"[-2.5E+309]", "too large"), (b"[" + b"9" * 400 + b"]", "large"),
    (b"[1.0" + b"0" * 400 + b"]", None), (b"\xff\xfe", "not UTF-8"), (b"{,}", "not valid"),
    (b"[" * 20000 + b"]" * 20000, "nested"),
    (b'{"given": {"\\ud800": 1}}', "lone surrogate"), (b'["x\\uDC00"]', "lone surrogate"),
    ('{"a": 1}'.encode("utf-16"), "not UTF-8"),
])
def test_strict_json_refuses_what_is_not_finite_json(raw, fault):
    if fault is None:  # many digits but a small value: fine
        assert messages.loads(raw) == [1.0]
        return
    with pytest.raises(InvalidMessageError, match=fault):
        messages.loads(raw)


def test_escaped_surrogate_pairs_and_backslashes_are_text():
    assert messages.loads(b'["\\ud83d\\ude00", "\\\\ud800"]') == ["\U0001f600", "\\ud800"]


def test_an_overlong_batch_is_refused_at_once_with_where():
    body = {"queries": [{"x": [0.1]}] * 2_000_000}
    started = time.perf_counter()
    with pytest.raises(InvalidMessageError, match="2000000 items, more than 10000") as info:
        messages.validate("completion-batch-request", body, where="body")
    assert info.value.where == "body.queries"
    assert time.perf_counter() - started < 1.0  # the validator's own error took seconds


def test_small_exponents_take_the_fast_path_and_stay_exact():
    assert messages.loads(b"[1e-05, 2E+5, 1e99, -0.0]") == [1e-05, 2e5, 1e99, -0.0]
    assert messages.loads(b"") is None and messages.loads(None) is None


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**18, 10**18)
    | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=5), inner,
                                                                  max_size=5),
    max_leaves=30)


@given(json_values)
def test_dumps_then_loads_is_the_identity(value):
    assert messages.loads(messages.dumps(value)) == value


def test_dumps_refuses_nan():
    with pytest.raises(ValueError, match="not JSON compliant"):
        messages.dumps({"x": math.nan})


def test_stamp_splits_nanoseconds():
    assert messages.stamp(1_700_000_000_123_456_789) == {"sec": 1_700_000_000,
                                                         "nsec": 123_456_789}
    messages.validate("time", messages.stamp(0))


def test_an_error_reply_lists_the_first_ten_faults_only():
    """A batch of 5000 bad queries must not make an error reply of 5000 details."""
    body = {"queries": [{"x": ["bad"]} for _ in range(5000)]}
    with pytest.raises(InvalidMessageError) as info:
        messages.validate("completion-batch-request", body, where="body")
    details = info.value.to_body()["error"]["details"]
    assert [d["where"] for d in details] == [f"body.queries[{i}].x[0]" for i in range(10)]
    assert info.value.where == "body.queries[0].x[0]"


@pytest.mark.parametrize("document", [
    {"x": [1.0], "given": {"\ud800": 1.0}},  # a lone surrogate: text jsonschema-rs cannot take
    {"x": [1.0], "given": {"a": 1.0}, "deep": functools.reduce(lambda d, _: [d], range(5000), [])},
], ids=["surrogate", "deep"])
def test_a_document_the_validator_cannot_walk_is_an_invalid_message(document):
    with pytest.raises(InvalidMessageError, match="does not follow schema 'completion-request'"):
        messages.validate("completion-request", document, where="body")



def _clear_schema_caches():
    for cached in (messages.load_schema, messages._registry, messages.validator,
                   messages._length_limits):
        cached.cache_clear()


@pytest.fixture
def cyclic_schemas(tmp_path, monkeypatch):
    """A schema folder of two types that refer to each other (a tree of messages would)."""
    base = messages.SCHEMA_BASE_URI
    (tmp_path / "error.json").write_text(json.dumps({"$id": f"{base}error.json"}))
    for name, other in (("node", "edge"), ("edge", "node")):
        (tmp_path / f"{name}.json").write_text(json.dumps({
            "$schema": "https://json-schema.org/draft/2020-12/schema", "$id": f"{base}{name}.json",
            "title": name, "description": name, "type": "object",
            "properties": {"next": {"$ref": f"{other}.json"}, "v": {"type": "integer"}}}))
    monkeypatch.setenv(messages.SCHEMA_DIR_ENV, str(tmp_path))
    _clear_schema_caches()
    yield
    monkeypatch.delenv(messages.SCHEMA_DIR_ENV)
    _clear_schema_caches()


@pytest.mark.timeout(10)
def test_bundling_schemas_that_refer_to_each_other_ends_and_embeds_each_once(cyclic_schemas):
    bundled = messages.bundled_schema("node")
    assert list(bundled["$defs"]) == ["sensorimotor.edge"]
    assert bundled["properties"]["next"] == {"$ref": "#/$defs/sensorimotor.edge"}


def test_a_bundle_of_schemas_that_refer_to_each_other_stands_alone(cyclic_schemas):
    # the embedded schema's reference back to the root used to point at a $defs entry the
    # bundle does not hold
    standalone = jsonschema_rs.validator_for(messages.bundled_schema("node"))
    for doc in ({"next": {"next": {"v": 1}}}, {"next": {"next": {"v": "x"}}}):
        assert standalone.is_valid(doc) == messages.is_valid("node", doc)
