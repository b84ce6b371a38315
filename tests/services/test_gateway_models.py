"""The gateway's pydantic models agree with the JSON Schemas (the source of truth).

Every model of the two schema maps (``gateway.models.SCHEMA_OF``: the PSOM messages;
``gateway.sensor_models.SCHEMA_OF``: arms, cameras, vision and attention) has a corpus of
documents, hand-made edge cases with both accepted and refused ones, plus hypothesis-made
ones (made-up queries; mutations of each corpus's accepted documents): each must be
accepted by both or refused by both. Field names and required fields must match at every
level of nesting.
"""

from __future__ import annotations

import copy
import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import TypeAdapter, ValidationError

from sensorimotor.service import messages
from sensorimotor_services.gateway import models, sensor_models

SCHEMA_OF = {**models.SCHEMA_OF, **sensor_models.SCHEMA_OF}
"""Every mirrored schema and its model."""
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

# -- arms, cameras, vision, attention (gateway.sensor_models) --------------------------------
HOME = sensor_models.HOME
TIME = {"sec": 1, "nsec": 2}
POSE = {"position": {"x": 0.1, "y": 0.2, "z": 0.3},
        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
K = [100.0, 0.0, 0.5, 0, 100.0, 0.5, 0, 0, 1]
"""A pinhole camera matrix the camera-image schema accepts."""
IMAGE = {"timestamp": TIME, "camera": "table", "sequence": 0, "width": 1, "height": 1,
         "encoding": "mono8", "step": 1, "data": "AA=="}
REQUESTS = [{"joints": HOME}, {"joints": []}, {"joints": [True]}, {"joints": ["1"]},
            {"joints": HOME, "speed": 0}, {"joints": HOME, "speed": 1.0, "timeout_s": 5},
            {"joints": HOME, "timeout_s": 601}, {"joints": HOME, "x": 1}, {}, IMAGE,
            {**IMAGE, "encoding": "bgr8"}, {**IMAGE, "width": 0},
            {**IMAGE, "intrinsics": {"K": [1.0] * 9}}, {**IMAGE, "intrinsics": {"K": [1.0] * 8}},
            {**IMAGE, "camera": "a b"}]
"""Tried on every request model (each refuses the others' documents)."""
ARM = {"arm": "puma", "urdf": "puma.urdf", "n_joints": 6, "joint_names": list("abcdef"),
       "limits": [[-3.0, 3.0]] * 6, "base": POSE, "scale": 1.0, "park": HOME, "max_speed": 2.0,
       "model": "puma-ik"}
STATE = {"arm": "puma", "timestamp": TIME, "sequence": 3, "sim_time": 1.5, "joints": HOME,
         "target": HOME, "moving": False, "command": 0, "tool": POSE}
MOVE = {"arm": "puma", "outcome": "settled", "command": 1, "joints": HOME, "target": HOME,
        "tool": POSE, "duration_ms": 12.5, "timestamp": TIME}
FRAMES = {"received": 5, "processed": 4, "dropped": 1, "failed": 0}
OBJECT = {"class": "duck", "confidence": 0.9, "roi": [1, 2, 30, 40], "fixation": {"u": 1.5, "v": 2},
          "centroid": {"u": 1.0, "v": 2.0}, "area": 12, "position": {"x": 0.1, "y": 0.2, "z": 0},
          "height": 0.05}
VISION = {"timestamp": TIME, "camera": "table", "sequence": 4, "objects": [OBJECT],
          "frames": FRAMES, "latency_ms": 30.0}
TIPS = {"timestamp": TIME, "camera": "hand", "sequence": 2,
        "fingertips": [{"finger": "thumb", "u": 1.0, "v": 2.0, "visible": True},
                       {"finger": "index", "u": 3, "v": 4}], "frames": FRAMES, "latency_ms": 5.0}
POSTURE = {"timestamp": TIME, "camera": "hand", "sequence": 2, "model": "hand-posture",
           "posture": {"open": 0.1, "fist": -0.2}, "residual": 0.01, "frames": FRAMES,
           "latency_ms": 5.0}
NO_POSTURE = {**POSTURE, "posture": None, "residual": None, "reason": "unknown_model: no such"}


def _without(document: dict, *keys: str) -> dict:
    return {k: v for k, v in document.items() if k not in keys}


def _with_object(**changes) -> dict:
    return {**VISION, "objects": [{**OBJECT, **changes}]}


def _with_tip(**changes) -> dict:
    return {**TIPS, "fingertips": [{**TIPS["fingertips"][0], **changes}]}


SENSOR_CASES = {
    "arm-fk-request": [*REQUESTS, {"joints": [0.0] * 16}, {"joints": [0.0] * 17},
                       {"joints": HOME, "speed": 1.0}],
    "arm-move-request": [*REQUESTS, {"joints": HOME, "speed": -1.0},
                         {"joints": HOME, "timeout_s": 600}, {"joints": HOME, "speed": None}],
    "camera-image": [*REQUESTS, {**IMAGE, "pose": POSE, "frame_id": "f"},
                     {**IMAGE, "intrinsics": {"K": K, "fov_deg": 60}},
                     {**IMAGE, "intrinsics": {"K": [100.0, 0, 0.5, 0.0, 100, 0.5, 0.0, 0, 1.0]}},
                     *({**IMAGE, "intrinsics": {"K": [*K[:i], value, *K[i + 1:]]}}
                       for i, value in ((0, 0), (0, -1.0), (0, 1e6), (0, 1.1e6), (1, -1e6),
                                        (1, 2e6), (2, -5.0), (3, 1e-9), (3, False), (4, 0.0),
                                        (6, 1), (8, 1.5), (8, True), (8, "1"))),
                     {**IMAGE, "intrinsics": {"K": K[:8]}}, {**IMAGE, "intrinsics": {"K": K + [1]}},
                     {**IMAGE, "intrinsics": {}}, {**IMAGE, "width": 4097},
                     {**IMAGE, "sequence": -1}, {**IMAGE, "step": 0}, {**IMAGE, "data": 1},
                     _without(IMAGE, "data")],
    "time": [TIME, {"sec": 1.0, "nsec": 0}, {"sec": 0, "nsec": 999_999_999},
             {"sec": 1, "nsec": 1_000_000_000}, {"sec": -1, "nsec": 0}, {"sec": 1.5, "nsec": 0},
             {"sec": True, "nsec": 0}, {"sec": "1", "nsec": 0}, {"sec": 1},
             {**TIME, "extra": 0}, None],
    "pose": [POSE, {"position": {"x": 1, "y": 2, "z": 3}, "orientation": POSE["orientation"]},
             {**POSE, "position": {"x": 1, "y": 2}}, {**POSE, "position": {"x": 1, "y": 2, "z": 3,
                                                                        "w": 4}},
             {**POSE, "orientation": {"x": 0, "y": 0, "z": 0}},
             {**POSE, "orientation": {"x": 0, "y": 0, "z": 0, "w": False}},
             {**POSE, "position": None}, {**POSE, "extra": 1}, _without(POSE, "orientation")],
    "arm-info": [ARM, {**ARM, "n_joints": 6.0}, {**ARM, "n_joints": 0}, {**ARM, "n_joints": 1.5},
                 {**ARM, "limits": [[-1.0]]}, {**ARM, "limits": [[-1.0, 1.0, 2.0]]},
                 {**ARM, "limits": [[-1, True]]}, {**ARM, "limits": []}, {**ARM, "scale": 0},
                 {**ARM, "scale": -1.0}, {**ARM, "park": []}, {**ARM, "park": [0.0] * 17},
                 {**ARM, "max_speed": 0}, {**ARM, "arm": "a b"}, {**ARM, "arm": ""},
                 {**ARM, "arm": "x" * 65}, {**ARM, "arm": "puma\n"}, {**ARM, "urdf": 1},
                 {**ARM, "joint_names": [1]}, {**ARM, "base": {}}, _without(ARM, "model"),
                 {**ARM, "extra": 1}],
    "arm-list": [{"arms": [ARM]}, {"arms": []}, {"arms": [ARM, {**ARM, "arm": "redundant"}]},
                 {"arms": [{}]}, {"arms": [{**ARM, "scale": 0}]}, {"arms": ARM}, {},
                 {"arms": [], "extra": 1}],
    "arm-state": [STATE, _without(STATE, "sequence", "sim_time"), {**STATE, "sim_time": -1.0},
                  {**STATE, "sequence": -1}, {**STATE, "sequence": 2.0}, {**STATE, "moving": 0},
                  {**STATE, "command": -1}, {**STATE, "command": 1.5}, {**STATE, "joints": []},
                  {**STATE, "target": [True]}, {**STATE, "target": [0.0] * 17},
                  {**STATE, "tool": None}, {**STATE, "timestamp": {"sec": 1}},
                  _without(STATE, "moving"), {**STATE, "extra": 1}],
    "arm-fk-reply": [{"arm": "puma", "joints": HOME, "tool": POSE},
                     {"arm": "redundant", "joints": [0, 0, 0, 0], "tool": POSE},
                     {"arm": "no such", "joints": HOME, "tool": POSE},
                     {"arm": "puma", "joints": [0.0] * 17, "tool": POSE},
                     {"arm": "puma", "joints": ["1"], "tool": POSE},
                     {"arm": "puma", "joints": HOME},
                     {"arm": "puma", "joints": HOME, "tool": POSE, "moving": False}],
    "arm-move-reply": [MOVE, _without(MOVE, "duration_ms", "timestamp"),
                       {**MOVE, "outcome": "preempted"}, {**MOVE, "outcome": "timeout"},
                       {**MOVE, "outcome": "done"}, {**MOVE, "outcome": None},
                       {**MOVE, "command": 0}, {**MOVE, "command": 2.0},
                       {**MOVE, "duration_ms": -1.0}, {**MOVE, "duration_ms": None},
                       {**MOVE, "timestamp": {"sec": 1, "nsec": -1}}, {**MOVE, "target": []},
                       _without(MOVE, "target"), {**MOVE, "extra": 1}],
    "vision-objects": [
        VISION, {**VISION, "objects": []}, _without(VISION, "frames", "latency_ms"),
        _with_object(roi=[1.0, 2, 3, 4]), {**VISION, "objects": [_without(
            OBJECT, "centroid", "area", "height")]},
        {**VISION, "objects": [{**_without(OBJECT, "class"), "class_": "duck"}]},
        _with_object(**{"class": 1}), _with_object(confidence=1.5),
        _with_object(confidence=-0.1), _with_object(confidence=1), _with_object(roi=[1, 2, 3]),
        _with_object(roi=[1.5, 2, 3, 4]), _with_object(fixation={"u": 1}),
        _with_object(centroid={"u": 1, "v": 2, "w": 3}), _with_object(area=-1),
        _with_object(area=True), _with_object(position={"x": 0, "y": 0}),
        _with_object(height="high"), _with_object(extra=1),
        {**VISION, "frames": _without(FRAMES, "dropped")}, {**VISION, "frames": {**FRAMES, "x": 0}},
        {**VISION, "frames": _without(FRAMES, "failed")}, {**VISION, "frames": {**FRAMES,
                                                                               "failed": -1}},
        {**VISION, "latency_ms": -1.0}, {**VISION, "sequence": -1}, {**VISION, "camera": "a b"},
        {**VISION, "camera": "table\n"}, {**VISION, "objects": OBJECT},
        _without(VISION, "timestamp"), {**VISION, "extra": 1}],
    "fingertips": [
        TIPS, {**TIPS, "fingertips": []}, _without(TIPS, "frames", "latency_ms"),
        _with_tip(finger="ring"), _with_tip(finger="little"), _with_tip(finger="toe"),
        _with_tip(finger=None), _with_tip(visible=1), _with_tip(u="1"), _with_tip(extra=0),
        {**TIPS, "fingertips": [{"finger": "thumb", "u": 1.0}]}, {**TIPS, "latency_ms": -1},
        {**TIPS, "frames": {}}, {**TIPS, "camera": ""}, _without(TIPS, "sequence"),
        {**TIPS, "posture": None}],
    "hand-posture": [
        POSTURE, NO_POSTURE, _without(POSTURE, "residual", "frames", "latency_ms"),
        {**POSTURE, "posture": {}}, _without(POSTURE, "posture"),
        {**POSTURE, "posture": {"open": "x"}}, {**POSTURE, "posture": {"open": True}},
        {**POSTURE, "posture": [0.1]}, {**POSTURE, "residual": -1.0},
        {**POSTURE, "residual": "0"}, {**NO_POSTURE, "reason": None},
        {**NO_POSTURE, "reason": 1}, {**POSTURE, "model": None}, _without(POSTURE, "model"),
        {**POSTURE, "frames": {**FRAMES, "processed": 1.5}}, {**POSTURE, "extra": 1}],
    "attention-locate-reply": [
        {"fingertips": TIPS, "posture": POSTURE}, {"fingertips": TIPS, "posture": NO_POSTURE},
        {"fingertips": TIPS}, {"fingertips": POSTURE, "posture": POSTURE},
        {"fingertips": TIPS, "posture": None}, {"fingertips": _with_tip(finger="toe")["fingertips"],
                                                "posture": POSTURE},
        {"fingertips": TIPS, "posture": {**POSTURE, "residual": -1.0}},
        {"fingertips": TIPS, "posture": POSTURE, "extra": 1}, {}],
}
CASES.update(SENSOR_CASES)


def test_the_schema_maps_do_not_overlap_and_every_mirrored_schema_has_cases():
    assert not set(models.SCHEMA_OF) & set(sensor_models.SCHEMA_OF)
    assert set(CASES) == set(SCHEMA_OF)
    assert not set(SENSOR_CASES) & set(models.SCHEMA_OF)


@pytest.mark.parametrize("name", sorted(CASES))
def test_models_and_schemas_agree_on_edge_cases(name):
    accepted = 0
    for document in CASES[name]:
        agree(name, document)
        accepted += messages.is_valid(name, document)
    assert 0 < accepted < len(CASES[name])  # each corpus has both kinds


def _resolve(node: dict, root: dict) -> dict:
    """``node``, or what its local ``$ref`` points at (both schemas are self-contained)."""
    while "$ref" in node:
        target = root
        for part in node["$ref"].removeprefix("#/").split("/"):
            target = target[part]
        node = target
    return node


def _objects(node, root: dict, where: str = "") -> dict[str, tuple[set, set]]:
    """(property names, required names) of every object with properties in a schema, by
    where it sits (``.objects[].fixation``); a union of several objects is not entered
    (the completion query's two forms: the corpus covers them)."""
    if not isinstance(node, dict):
        return {}
    node = _resolve(node, root)
    found = {}
    if "properties" in node:
        found[where] = (set(node["properties"]), set(node.get("required", [])))
        for key, value in node["properties"].items():
            found |= _objects(value, root, f"{where}.{key}")
    if isinstance(node.get("items"), dict):
        found |= _objects(node["items"], root, f"{where}[]")
    if isinstance(node.get("additionalProperties"), dict):
        found |= _objects(node["additionalProperties"], root, f"{where}{{}}")
    for union in ("anyOf", "oneOf"):
        branches = [b for b in node.get(union, []) if "properties" in _resolve(b, root)]
        if len(branches) == 1:  # e.g. an object or null
            found |= _objects(branches[0], root, where)
    return found


def test_field_names_and_required_fields_match_at_every_level():
    for name, model in SCHEMA_OF.items():
        schema = messages.bundled_schema(name)
        generated = TypeAdapter(model).json_schema()
        expected, got = _objects(schema, schema), _objects(generated, generated)
        assert got == expected, name
        assert expected or "properties" not in schema, name


def test_the_level_walk_sees_nested_objects():
    walked = _objects(messages.bundled_schema("attention-locate-reply"),
                      messages.bundled_schema("attention-locate-reply"))
    assert {".fingertips.fingertips[]", ".posture.frames", ".posture.timestamp"} <= set(walked)
    walked = _objects(messages.bundled_schema("vision-objects"),
                      messages.bundled_schema("vision-objects"))
    assert walked[".objects[]"][1] == {"class", "confidence", "roi", "fixation", "position"}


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


def _locations(document, at: tuple = ()) -> list[tuple]:
    """Every place in a document: the root, each key of each object, each list item."""
    found = [at]
    if isinstance(document, dict):
        for key, value in document.items():
            found += _locations(value, (*at, key))
    elif isinstance(document, list):
        for i, value in enumerate(document):
            found += _locations(value, (*at, i))
    return found


def _mutated(document, at: tuple, action: str, value):
    """``document`` with the value at ``at`` replaced, removed, or given a sibling key."""
    if not at:
        return value
    document = copy.deepcopy(document)
    parent = document
    for part in at[:-1]:
        parent = parent[part]
    last = at[-1]
    if action == "replace":
        parent[last] = value
    elif action == "remove":
        del parent[last]
    elif isinstance(parent, dict):
        parent["extra"] = value
    else:
        parent.insert(last, value)
    return document


ACCEPTED = {name: [d for d in docs if messages.is_valid(name, d)]
            for name, docs in SENSOR_CASES.items()}
odd_values = st.one_of(value, st.sampled_from([
    "", "table", "a b", "settled", "done", "thumb", "toe", "mono8", -1, 0, 1, 1.5, 1e9,
    999_999_999, 1_000_000_000, [0.0] * 16, [0.0] * 17, [1, 2, 3, 4], {"u": 1, "v": 2}, TIME,
    POSE, FRAMES]))


@settings(max_examples=1500, deadline=None)
@given(st.data())
def test_models_and_schemas_agree_on_mutated_sensor_documents(data):
    """Each accepted sensor document with one thing changed, anywhere in it."""
    name = data.draw(st.sampled_from(sorted(ACCEPTED)), label="schema")
    document = data.draw(st.sampled_from(ACCEPTED[name]), label="document")
    at = data.draw(st.sampled_from(_locations(document)), label="at")
    action = data.draw(st.sampled_from(["replace", "remove", "add"]), label="action")
    agree(name, _mutated(document, at, action, data.draw(odd_values, label="value")))
