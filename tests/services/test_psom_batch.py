"""The PSOM server's batch processes: the server's limits and model replacements reach them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sensorimotor.psom import PSOM
from sensorimotor.service.errors import InvalidMessageError
from sensorimotor_services.psom_server.batch import BatchProcesses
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
