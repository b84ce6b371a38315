"""The gateway's pydantic models agree with the JSON Schemas (the source of truth).

For each model, a corpus of documents (hand-made edge cases plus hypothesis-made
ones) must be accepted by both or refused by both.
"""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import TypeAdapter, ValidationError

from sensorimotor.service import messages
from sensorimotor_services.gateway.models import SCHEMA_OF

ADAPTERS = {name: TypeAdapter(model) for name, model in SCHEMA_OF.items()}


def pydantic_accepts(name: str, document) -> bool:
    try:
        ADAPTERS[name].validate_python(document)
    except ValidationError:
        return False
    return True


def agree(name: str, document) -> None:
    if _has_non_finite(document):  # refused by strict parsing before either sees it
        assert not pydantic_accepts(name, document)
        return
    assert pydantic_accepts(name, document) == messages.is_valid(name, document), (
        name, json.dumps(document)[:300])


def _has_non_finite(value) -> bool:
    if isinstance(value, float):
        return not math.isfinite(value)
    if isinstance(value, dict):
        return any(_has_non_finite(v) for v in value.values())
    if isinstance(value, list):
        return any(_has_non_finite(v) for v in value)
    return False


REPLY = {"x": [0.1, 0.2], "values": {"a": 0.1, "b": 0.2}, "s": [0.5], "residual": 0.0,
         "iterations": 3, "converged": True, "underdetermined": False}
INFO = {"name": "m", "intrinsic_dim": 1, "embedding_dim": 2, "grid_shape": [3],
        "dims": ["a", "b"], "n_nodes": 3, "content_hash": "sha256:00", "source": "uploaded"}
CASES = {
    "completion-request": [
        {"x": [1.0, None]}, {"x": [1, 2], "c": [0, 1.5]}, {"x": [1.0], "s0": [0.0],
                                                        "n_starts": 2},
        {"x": [1.0], "n_starts": 2.0}, {"x": [1.0], "n_starts": 2.5}, {"x": [1.0], "n_starts": 0},
        {"x": [1.0], "n_starts": 65}, {"x": [1.0], "n_starts": True}, {"x": []}, {"x": [True]},
        {"x": ["1"]}, {"x": [1.0], "c": [-0.1]}, {"x": [1.0], "c": None}, {"x": [1.0], "c": []},
        {"x": [1.0], "s0": []}, {"x": [1.0], "extra": 1}, {"given": {}},
        {"given": {"a": 1.0}, "weights": {"a": 0.0, "b": 2}}, {"given": {"a": False}},
        {"given": {"a": 1.0}, "weights": {"a": -1}}, {"given": {"a": 1.0}, "x": [1.0]},
        {"given": None}, {"given": [1.0]}, {}, [], "x", None, 3, {"x": None},
        {"x": [float("nan")]}, {"given": {"a": float("inf")}},
    ],
    "completion-batch-request": [
        {"queries": [{"x": [1.0]}, {"given": {"a": 1}}]}, {"queries": []},
        {"queries": [{"x": [True]}]}, {"queries": {"x": [1.0]}}, {"queries": [{"x": [1.0]}],
                                                                  "more": 1},
        {"queries": [{"x": [1.0]}] * 10_000}, {"queries": [{"x": [1.0]}] * 10_001},
    ],
    "completion-reply": [REPLY, {**REPLY, "residual": -1.0}, {**REPLY, "converged": 1},
                         {**REPLY, "iterations": 2.0}, {**REPLY, "iterations": -1},
                         {**REPLY, "x": [True]}, {k: v for k, v in REPLY.items() if k != "s"},
                         {**REPLY, "values": {"a": "1"}}, {**REPLY, "extra": 0}],
    "completion-batch-reply": [{"results": [REPLY]}, {"results": []}, {"results": [{}]}],
    "model-upload": [
        {"nodes": [[0, 1]], "prototypes": [[0, 0], [1, 1]]},
        {"nodes": [[0, 1]], "prototypes": [[0, 0], [1, 1]], "dims": None, "options": {},
         "metadata": {"by": "me"}, "format": "sensorimotor.psom", "version": 1},
        {"nodes": [[0, 1]], "prototypes": [[0, 0], [1, 1]], "format": "other"},
        {"nodes": [[0, 1]], "prototypes": [[0, 0], [1, 1]], "version": 2},
        {"nodes": [[0, 1]], "prototypes": [[0, 0], [1, 1]], "dims": ["a", ""]},
        {"nodes": [[0, 1]], "prototypes": [[0, 0], [1, 1]], "dims": ["a", 1]},
        {"nodes": [[0]], "prototypes": [[0], [1]]}, {"nodes": [], "prototypes": [[0], [1]]},
        {"nodes": [[0, 1]], "prototypes": [[0]]}, {"nodes": [[0, 1]], "prototypes": [[], []]},
        {"nodes": [[0, True]], "prototypes": [[0], [1]]}, {"nodes": [[0, 1]]},
        {"nodes": [[0, 1]] * 13, "prototypes": [[0], [1]]},
    ],
    "model-info": [INFO, {**INFO, "source": "other"}, {**INFO, "grid_shape": [1]},
                   {**INFO, "intrinsic_dim": 0}, {**INFO, "name": 1}],
    "model-list": [{"models": [INFO]}, {"models": [{}]}, {"models": None}],
    "model-put-reply": [{"created": True, "model": INFO}, {"created": "yes", "model": INFO}],
    "error": [{"error": {"code": "c", "status": 404, "message": "m"}},
              {"error": {"code": "c", "status": 404, "message": "m", "where": None,
                         "details": [{"message": "d"}, {"where": "x", "message": "e"}]}},
              {"error": {"code": "c", "status": 200, "message": "m"}},
              {"error": {"code": "c", "status": 404}}, {"error": {"code": "c", "status": 404,
                                                                  "message": "m", "x": 1}}],
    "health": [{"status": "ok", "services": {"psom": True}}, {"status": "bad", "services": {}},
               {"status": "ok", "namespace": "n", "services": {"psom": 1}}],
}


def test_every_mirrored_schema_has_cases():
    assert set(CASES) == set(SCHEMA_OF)


@pytest.mark.parametrize("name", sorted(CASES))
def test_models_and_schemas_agree_on_edge_cases(name):
    accepted = 0
    for document in CASES[name]:
        agree(name, document)
        accepted += messages.is_valid(name, document)
    assert 0 < accepted < len(CASES[name])  # each corpus has both kinds


def test_field_names_and_required_fields_match():
    for name, model in SCHEMA_OF.items():
        schema = messages.load_schema(name)
        if "properties" not in schema:
            continue
        generated = TypeAdapter(model).json_schema()
        assert set(generated["properties"]) == set(schema["properties"]), name
        assert set(generated.get("required", [])) == set(schema.get("required", [])), name


numbers = st.one_of(st.floats(allow_nan=False, allow_infinity=False, width=32),
                    st.integers(-5, 70), st.booleans(), st.none(), st.text(max_size=2))
fields = st.sampled_from(["x", "c", "s0", "n_starts", "given", "weights", "extra"])
value = st.one_of(numbers, st.lists(numbers, max_size=4),
                  st.dictionaries(st.sampled_from(["a", "b"]), numbers, max_size=2))
near_queries = st.dictionaries(fields, value, max_size=4)


@settings(max_examples=400, deadline=None)
@given(near_queries)
def test_models_and_schemas_agree_on_made_up_queries(document):
    agree("completion-request", document)
    agree("completion-batch-request", {"queries": [document]})
