"""The PSOM server's model store: uploads, limits, persistence, concurrent replace."""

from __future__ import annotations

import json
import logging
import re
import threading

import numpy as np
import pytest

from sensorimotor.psom import PSOM, equidistant_nodes, grid_points
from sensorimotor_services.psom_server.errors import (
    BuiltinModelError,
    ModelRejectedError,
    UnknownModelError,
)
from sensorimotor_services.psom_server.settings import ModelLimits
from sensorimotor_services.psom_server.store import ModelStore


def line(k: float = 1.0) -> dict:
    return {"nodes": [[0.0, 0.5, 1.0]],
            "prototypes": [[0.0, 0.0], [0.5, 0.25 * k], [1.0, k]], "dims": ["u", "v"]}


def builtin() -> PSOM:
    nodes = [equidistant_nodes(0, 1, 3), equidistant_nodes(0, 1, 3)]
    G = grid_points(nodes)
    return PSOM(nodes).fit(np.c_[G, G.sum(axis=1)], dims=["a", "b", "sum"])


def test_put_replace_delete_and_their_persistence(tmp_path):
    store = ModelStore(tmp_path, {"plane": builtin})
    store.load()
    assert store.names() == ["plane"] and store.get("plane").source == "builtin"
    model, created = store.put("line", line())
    assert created and model.info()["grid_shape"] == [3] and model.dims == ("u", "v")
    _, created = store.put("line", line(2.0))
    assert not created
    store.put("gone", line())
    store.delete("gone")
    with pytest.raises(UnknownModelError, match="line, plane"):
        store.get("gone")
    again = ModelStore(tmp_path, {"plane": builtin})
    again.load()
    assert again.names() == ["line", "plane"]
    assert again.get("line").content_hash == store.get("line").content_hash
    assert again.get("line").psom.prototypes_[2, 1] == 2.0
    assert not list(tmp_path.glob(".*.tmp"))


def test_builtins_are_read_only(tmp_path):
    store = ModelStore(tmp_path, {"plane": builtin})
    store.load()
    before = store.get("plane")
    with pytest.raises(BuiltinModelError, match="'plane' is a built-in model and cannot be "
                       "replaced.*another name") as caught:
        store.put("plane", line())
    assert caught.value.code == "conflict" and caught.value.status == 409
    with pytest.raises(BuiltinModelError, match="cannot be deleted"):
        store.delete("plane")
    assert store.get("plane") is before and not list(tmp_path.iterdir())


def test_files_of_earlier_versions_cannot_hide_or_shadow_a_builtin(tmp_path, caplog):
    (tmp_path / "plane.deleted").write_bytes(b"")  # a tombstone of an earlier version
    (tmp_path / "plane.psom.json").write_text(json.dumps(line()))  # an old replacement
    store = ModelStore(tmp_path, {"plane": builtin})
    with caplog.at_level(logging.WARNING):
        store.load()
    assert store.names() == ["plane"] and store.get("plane").source == "builtin"
    assert "plane.deleted" in caplog.text and "rename the file" in caplog.text


def test_a_broken_file_or_builtin_is_skipped(tmp_path):
    (tmp_path / "broken.psom.json").write_text("{not json")

    def failing() -> PSOM:
        raise ValueError("cannot build")

    store = ModelStore(tmp_path, {"bad": failing, "plane": builtin})
    store.load()
    assert store.names() == ["plane"]


@pytest.mark.parametrize("doc, fault", [
    ({"nodes": [[0.0, 1.0]], "prototypes": [[3.0, 3.0], [3.0, 3.0]]}, "degenerate"),
    ({"nodes": [list(range(40))] * 2, "prototypes": [[0.0, 1.0]] * 1600}, "1600 grid nodes"),
    ({"nodes": [[0.0, 1.0]], "prototypes": [[0.0] * 70, [1.0] * 70]}, "embedding dimension"),
    ({"nodes": [[0.0, 1.0]] * 9, "prototypes": [[0.0], [1.0]]}, "grid axes"),
    ({"nodes": [[0.0, 1.0]], "prototypes": [[0.0, 1.0], [1.0, 2.0]],
      "options": {"n_starts": 100}}, "n_starts"),
    ({"nodes": [[0.0, 1.0]], "prototypes": [[0.0, 1.0], [1.0, 2.0]],
      "options": {"surprise": 1}}, "options"),
    ({"nodes": [[1.0, 1.0]], "prototypes": [[0.0], [1.0]]}, "(?i)duplicate|distinct"),
    ({"nodes": [[0.0, 1.0]], "prototypes": [[0.0, 1.0], [1.0, 2.0]], "dims": ["a", "a"]},
     "unique"),
])
def test_degenerate_or_huge_uploads_are_refused(tmp_path, doc, fault):
    store = ModelStore(tmp_path, {}, ModelLimits(max_nodes=1000, max_embedding_dim=64,
                                                 max_values=10_000))
    with pytest.raises(ModelRejectedError, match=fault):
        store.put("m", doc)
    assert store.names() == [] and not list(tmp_path.iterdir())


@pytest.mark.parametrize("dims, fault", [(["a"], "1 names for 2 dimensions"),
                                         (["a", "b", "c"], "3 names"),
                                         (["a", "a"], r"repeated: \['a'\]")])
def test_wrong_dimension_names_are_refused_where_they_are(tmp_path, dims, fault):
    store = ModelStore(tmp_path, {})
    doc = {"nodes": [[0.0, 1.0]], "prototypes": [[0.0, 1.0], [1.0, 2.0]], "dims": dims}
    with pytest.raises(ModelRejectedError, match=fault) as info:
        store.put("m", doc)
    assert info.value.where == "dims"


def test_bad_names_are_refused(tmp_path):
    store = ModelStore(tmp_path, {})
    for name in ("a/b", "*", "", "x" * 65, "../up"):
        with pytest.raises(ModelRejectedError, match="cannot name"):
            store.put(name, line())


def test_readers_never_see_a_half_replaced_model(tmp_path):
    store = ModelStore(None, {})
    store.put("line", line(1.0))
    stop = threading.Event()
    seen: set[float] = set()

    def writer() -> None:
        k = 0
        while not stop.is_set():
            store.put("line", line(2.0 if k % 2 else 1.0))
            k += 1

    thread = threading.Thread(target=writer)
    thread.start()
    try:
        for _ in range(300):
            model = store.get("line")
            seen.add(float(model.psom.complete([1.0, None]).x[1]))
    finally:
        stop.set()
        thread.join()
    assert all(abs(v - 1.0) < 1e-9 or abs(v - 2.0) < 1e-9 for v in seen), seen


def test_whole_number_counts_in_options_are_counts(tmp_path):
    """JSON does not tell 2 from 2.0 (a completion query's n_starts took 2.0 already)."""
    store = ModelStore(tmp_path, {})
    model, _ = store.put("m", {**line(), "options": {"n_starts": 2.0, "max_iter": 10.0}})
    assert (model.psom.n_starts, model.psom.max_iter) == (2, 10)
    with pytest.raises(ModelRejectedError, match="n_starts must be an integer"):
        store.put("m", {**line(), "options": {"n_starts": 2.5}})


def square(**options) -> dict:
    """A 3 x 3 grid in 3 dimensions: d = 2, 9 nodes, D = 3, 27 prototype values."""
    axis = [0.0, 0.5, 1.0]
    doc = {"nodes": [axis, axis], "prototypes": [[u, v, u * v] for u in axis for v in axis]}
    return {**doc, "options": options} if options else doc


# 9 nodes x D 3 x (d + 1) 3 x max_iter 10 x n_starts 2
SQUARE_WORK = 9 * 3 * 3 * 10 * 2
AT_THE_LIMITS = {"max_axes": 2, "max_nodes": 9, "max_embedding_dim": 3, "max_values": 27,
                 "max_iter": 10, "max_n_starts": 2, "max_work": SQUARE_WORK}


def test_an_upload_exactly_at_every_limit_is_served(tmp_path):
    store = ModelStore(tmp_path, {}, ModelLimits(**AT_THE_LIMITS))
    model, _ = store.put("m", square(max_iter=10, n_starts=2))
    assert model.work_per_start == SQUARE_WORK / 2
    assert model.info()["n_nodes"] == 9 and model.info()["grid_shape"] == [3, 3]


@pytest.mark.parametrize("limit, fault, where", [
    ("max_axes", "2 grid axes; at most 1", "nodes"),
    ("max_nodes", "9 grid nodes; at most 8", "nodes"),
    ("max_embedding_dim", "embedding dimension 3; at most 2", "prototypes[0]"),
    ("max_values", "9 x 3 prototype values; at most 26", "prototypes"),
    ("max_iter", "max_iter at most 9", "options.max_iter"),
    ("max_n_starts", "n_starts at most 1", "options.n_starts"),
    ("max_work", "work units (nodes x D x (d+1) x max_iter x n_starts)", "options"),
])
def test_an_upload_one_over_any_limit_is_refused_there(tmp_path, limit, fault, where):
    """The work is nodes x D x (d + 1) x max_iter x n_starts: one unit over is refused."""
    limits = ModelLimits(**{**AT_THE_LIMITS, limit: AT_THE_LIMITS[limit] - 1})
    store = ModelStore(tmp_path, {}, limits)
    with pytest.raises(ModelRejectedError, match=re.escape(fault)) as refused:
        store.put("m", square(max_iter=10, n_starts=2))
    assert refused.value.where == where
    assert store.names() == [] and not list(tmp_path.iterdir())


def test_the_default_limits_serve_64_starts_and_1000_iterations_but_no_more(tmp_path):
    store = ModelStore(tmp_path, {})
    model, _ = store.put("m", square(max_iter=1000, n_starts=64))
    assert (model.psom.max_iter, model.psom.n_starts) == (1000, 64)
    for options, where in (({"n_starts": 65}, "options.n_starts"),
                           ({"max_iter": 1001}, "options.max_iter")):
        with pytest.raises(ModelRejectedError) as refused:
            store.put("m", square(**options))
        assert refused.value.where == where


def test_a_constant_dimension_is_not_a_degenerate_model(tmp_path):
    """Only a model whose every prototype is the same vector is degenerate."""
    store = ModelStore(tmp_path, {})
    doc = {"nodes": [[0.0, 1.0]], "prototypes": [[0.0, 5.0], [1.0, 5.0]], "dims": ["u", "k"]}
    model, _ = store.put("flat", doc)
    assert model.psom.complete([0.5, None]).x[1] == pytest.approx(5.0)


def test_prototypes_beyond_1e100_are_refused_at_their_row(tmp_path):
    """Larger values overflow the squared distances of a completion (the PSOM itself only
    refuses beyond 1e150)."""
    store = ModelStore(tmp_path, {})
    doc = square()
    doc["prototypes"][4] = [0.5, 0.5, -1e120]
    with pytest.raises(ModelRejectedError, match=r"within \+-1e\+100") as refused:
        store.put("m", doc)
    assert refused.value.where == "prototypes[4]"
    doc["prototypes"][4] = [0.5, 0.5, -1e100]
    assert store.put("m", doc)[1]
