"""The PSOM server's batch processes: the server's limits and model replacements reach them."""

from __future__ import annotations

import json
import multiprocessing

import numpy as np
import pytest

from sensorimotor.psom import PSOM
from sensorimotor.psom.errors import QueryError
from sensorimotor.service.errors import InternalServiceError, InvalidMessageError
from sensorimotor_services.psom_server.batch import BatchProcesses, _answer_batch, _worker_main
from sensorimotor_services.psom_server.settings import ModelLimits
from sensorimotor_services.psom_server.store import ServedModel

NODES = [[0.0, 1.0]]
PROTOTYPES = [[0.0, 1.0], [1.0, 2.0]]  # the line (s, s + 1), s in [0, 1]
BATCH = json.dumps({"queries": [{"x": [3.0, None]}]}).encode()


def line(margin: float) -> ServedModel:
    return ServedModel.of("line", PSOM(NODES, margin=margin).fit(PROTOTYPES, dims=["a", "b"]),
                          "uploaded")


def answer(batches: BatchProcesses, model: ServedModel) -> list[float]:
    return json.loads(batches.run(model, BATCH).payload)["results"][0]["x"]


@pytest.fixture()
def one_process():
    batches = BatchProcesses(1)
    yield batches
    batches.close()


def test_a_model_replaced_with_other_options_is_answered_with_the_new_ones(one_process):
    """Same numbers, another margin: the process must not answer from its cached old model."""
    narrow, wide = line(0.1), line(5.0)
    assert answer(one_process, narrow)[0] == pytest.approx(1.1)  # stops at the margin
    assert answer(one_process, wide)[0] == pytest.approx(3.0)
    direct = wide.psom.complete([3.0, np.nan]).x
    np.testing.assert_allclose(answer(one_process, wide), direct)


def test_batches_are_checked_against_the_servers_limits():
    batches = BatchProcesses(1, limits=ModelLimits(max_batch_work=1.0))
    try:
        with pytest.raises(InvalidMessageError, match="work units, over the limit"):
            batches.run(line(0.1), BATCH)
    finally:
        batches.close()
    unlimited = BatchProcesses(1)
    try:
        assert len(answer(unlimited, line(0.1))) == 2
    finally:
        unlimited.close()


def test_a_reply_that_breaks_its_schema_is_the_servers_fault():
    """A name no JSON writer can write (a lone surrogate: uploads refuse it) is a 500."""
    model = ServedModel.of("line", PSOM(NODES).fit(PROTOTYPES, dims=["a", "\ud800"]),
                           "uploaded")
    with pytest.raises(InternalServiceError, match="breaks its schema"):
        _answer_batch(model, json.loads(BATCH), validate_replies=True)


def test_an_overlong_batch_is_refused_quickly(one_process):
    raw = b'{"queries":[' + b'{"x":[0.1]},' * 200_000 + b'{"x":[0.1]}]}'
    with pytest.raises(InvalidMessageError, match="200001 items, more than 10000"):
        one_process.run(line(0.1), raw)


def test_a_failed_restart_of_a_dead_process_is_retried_not_waited_on(one_process, monkeypatch):
    """A batch process killed (out of memory) whose restart failed left the pool empty: every
    later batch, and the server's stop, waited for good."""
    import signal
    import threading

    import sensorimotor_services.psom_server.batch as batch
    from sensorimotor.service.errors import ServiceUnavailableError

    model = line(0.1)
    assert answer(one_process, model)  # the process is up
    dead = one_process._all[0]
    real = batch._Process

    def refused(*args, **kwargs):
        raise OSError(12, "Cannot allocate memory")

    monkeypatch.setattr(batch, "_Process", refused)
    dead.process.send_signal(signal.SIGKILL)
    dead.process.wait(10)
    with pytest.raises(InternalServiceError, match="died during the batch"):
        one_process.run(model, BATCH)
    assert one_process.stats()["processes"] == 0
    with pytest.raises(ServiceUnavailableError, match="no batch process could be started"):
        one_process.run(model, BATCH)  # said at once, not waited on
    monkeypatch.setattr(batch, "_Process", real)
    assert answer(one_process, model)  # started again for this batch
    # and a batch waiting for a busy process gives up when the pool closes
    one_process._idle.get()  # the only process is taken
    outcome = []
    waiter = threading.Thread(target=lambda: outcome.append(_error_of(one_process, model)))
    waiter.start()
    one_process.close()
    waiter.join(10)
    assert outcome == [ServiceUnavailableError]


def _error_of(batches: BatchProcesses, model: ServedModel) -> type | None:
    try:
        batches.run(model, BATCH)
    except Exception as exc:  # noqa: BLE001 - the test reports which one
        return type(exc)
    return None


def offset_line(k: int, name: str = "line") -> ServedModel:
    """The line (s, s + k): a model of its own content for each k."""
    return ServedModel.of(name, PSOM(NODES).fit([[0.0, float(k)], [1.0, 1.0 + k]],
                                                dims=["a", "b"]), "uploaded")


def test_more_models_than_the_process_caches_are_sent_again_when_needed(one_process):
    """The process keeps a few models by content hash; the server resends the others."""
    models = [offset_line(k) for k in range(6)]
    query = json.dumps({"queries": [{"x": [0.5, None]}]}).encode()
    for k in [*range(6), 0, 5, 1, 0]:
        reply = json.loads(one_process.run(models[k], query).payload)
        assert reply["results"][0]["x"][1] == pytest.approx(0.5 + k), k


def test_the_same_model_under_another_name_is_answered_under_that_name(one_process):
    """One content hash, two names: the cached model must not lend its errors its old name."""
    first, second = offset_line(1, "first"), offset_line(1, "second")
    assert first.content_hash == second.content_hash
    wrong = json.dumps({"queries": [{"x": [0.5]}]}).encode()
    for model in (first, second, first):
        with pytest.raises(InvalidMessageError, match=f"components for {model.name} ") as caught:
            one_process.run(model, wrong)
        assert caught.value.where == "queries[0].x"


def test_a_batch_says_whether_its_payload_was_parsed(one_process):
    """The exchange records a parsed payload as JSON, any other as text."""
    model = line(0.1)
    assert one_process.run(model, BATCH).parsed is True
    with pytest.raises(InvalidMessageError) as not_json:
        one_process.run(model, b"{oops")
    assert not_json.value.parsed is False
    with pytest.raises(InvalidMessageError) as bad_query:
        one_process.run(model, json.dumps({"queries": [{"x": [0.5]}]}).encode())
    assert bad_query.value.parsed is True


class RefusingPSOM(PSOM):
    """A PSOM whose search refuses every batch (a check of its own the server's miss)."""

    def complete_batch(self, *args, **kwargs):
        raise QueryError("refused by the PSOM's own check")


def test_a_psoms_own_refusal_in_a_batch_is_the_callers_fault_not_a_500(monkeypatch):
    """The batch loop run here (its jobs queued first, None last ends it): a PSOM error is a
    422 'invalid_request', not an internal error."""
    import signal

    monkeypatch.setattr(signal, "signal", lambda *args: None)  # the loop ignores SIGINT
    model = ServedModel.of("refusing", RefusingPSOM(NODES).fit(PROTOTYPES, dims=["a", "b"]),
                           "uploaded")
    parent, child = multiprocessing.Pipe()
    for message in (ModelLimits(), (model.name, model.content_hash, model.pickled, BATCH, True),
                    None):
        parent.send(message)
    _worker_main(child)
    status, body, parsed = parent.recv()
    assert (status, parsed) == ("err", True)
    assert body["error"]["code"] == "invalid_request" and body["error"]["status"] == 422
    assert "refused by the PSOM's own check" in body["error"]["message"]


def test_a_model_sent_again_is_kept_as_the_newest_in_the_process(one_process):
    """A model the process had evicted was sent again but stayed the oldest entry of its
    cache, so the next new model evicted it while the server thought it was still there:
    the batch after that failed with 'KeyError in a batch' (500)."""
    models = [offset_line(k) for k in range(6)]
    query = json.dumps({"queries": [{"x": [0.5, None]}]}).encode()
    for k in (0, 1, 2, 3, 4, 1, 5, 1):
        reply = json.loads(one_process.run(models[k], query).payload)
        assert reply["results"][0]["x"][1] == pytest.approx(0.5 + k), k
