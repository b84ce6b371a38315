"""The PSOM server's completion queries: the work limits at their bounds, named weights, and
batches that mix rows with and without a start or with different n_starts."""

from __future__ import annotations

import numpy as np
import pytest

from sensorimotor.models import build
from sensorimotor.posture import observed_tips
from sensorimotor.psom import PSOM
from sensorimotor_services.psom_server import queries
from sensorimotor_services.psom_server.errors import InvalidQueryError
from sensorimotor_services.psom_server.settings import ModelLimits
from sensorimotor_services.psom_server.store import ServedModel

NODES = [[0.0, 0.5, 1.0]]
PROTOTYPES = [[0.0, 0.0, 1.0], [0.5, 0.25, 1.5], [1.0, 1.0, 2.0]]  # (s, s^2, s + 1)
# A hand (tests/shared/test_posture.py MIRROR_CASE) whose one-start search ends in the
# mirror minimum, while 8 starts find the true posture with a 100x smaller residual.
MIRROR_CASE = np.array([0.1062, 0.0435, 0.0577, 0.2104, -0.1309])


def parabola(n_starts: int = 1) -> ServedModel:
    psom = PSOM(NODES, n_starts=n_starts).fit(PROTOTYPES, dims=["s", "sq", "s1"])
    return ServedModel.of("parabola", psom, "uploaded")


def limits_for(model: ServedModel, starts: int, batch_starts: int | None = None) -> ModelLimits:
    """Limits that let one query run exactly ``starts`` starts (and a batch ``batch_starts``)."""
    per_start = model.work_per_start
    return ModelLimits(max_work=per_start * starts,
                       max_batch_work=per_start * (batch_starts or 10_000))


@pytest.fixture(scope="module")
def hand() -> ServedModel:
    return ServedModel.of("hand-posture", build("hand-posture"), "builtin")


def test_a_query_may_ask_exactly_as_many_starts_as_the_work_limit_allows():
    model = parabola()
    limits = limits_for(model, 3)
    for batch in ([{"given": {"s": 0.3}, "n_starts": 3}],
                  [{"given": {"s": 0.3}, "n_starts": 3}, {"given": {"s": 0.6}}]):
        queries.prepare(model, batch, limits=limits)  # accepted
    for batch, where in (([{"given": {"s": 0.3}, "n_starts": 4}], "n_starts"),
                         ([{"given": {"s": 0.3}}, {"given": {"s": 0.6}, "n_starts": 4}],
                          "queries[1].n_starts")):
        with pytest.raises(InvalidQueryError, match="at most 3 starts") as refused:
            queries.prepare(model, batch, where="queries" if len(batch) > 1 else "",
                            limits=limits)
        assert refused.value.where == where


def test_a_query_without_n_starts_counts_the_models_own_starts():
    model = parabola(n_starts=4)
    limits = limits_for(model, 3)
    with pytest.raises(InvalidQueryError, match="n_starts=4"):
        queries.prepare(model, [{"given": {"s": 0.3}}], limits=limits)
    with pytest.raises(InvalidQueryError, match="n_starts=4") as refused:
        queries.prepare(model, [{"given": {"s": 0.3}, "n_starts": 1}, {"given": {"s": 0.6}}],
                        where="queries", limits=limits)
    assert refused.value.where == "queries[1].n_starts"


def test_a_batch_may_take_exactly_the_batch_work_limit():
    model = parabola(n_starts=2)
    batch = [{"given": {"s": 0.3}}, {"given": {"s": 0.6}, "n_starts": 3}]  # 2 + 3 starts
    queries.prepare(model, batch, where="queries", limits=limits_for(model, 3, 5))
    with pytest.raises(InvalidQueryError, match="split it"):
        queries.prepare(model, batch, where="queries", limits=limits_for(model, 3, 4.5))


def test_a_weight_of_zero_needs_no_value():
    """Only a dimension weighed > 0 needs a target: weight 0 just leaves it out."""
    model = parabola()
    prepared = queries.prepare(model, [{"given": {"s": 0.5}, "weights": {"sq": 0.0}}])
    np.testing.assert_array_equal(prepared.C, [[1.0, 0.0, 0.0]])
    with pytest.raises(InvalidQueryError, match="no value in 'given'") as refused:
        queries.prepare(model, [{"given": {"s": 0.5}, "weights": {"sq": 1e-9}}])
    assert refused.value.where == "weights.sq"


def test_rows_with_and_without_a_start_in_one_batch_complete_as_they_would_alone():
    model = parabola()
    batch = [{"given": {"s1": 1.6}, "s0": [0.9]}, {"given": {"sq": 0.36}},
             {"given": {"s": 0.2}, "s0": [0.1]}]
    together = queries.complete(model, queries.prepare(model, batch))
    for i, query in enumerate(batch):
        alone = queries.complete(model, queries.prepare(model, [query]))
        np.testing.assert_allclose(together.x[i], alone.x[0], atol=1e-12)
    np.testing.assert_allclose(together.x[:, 0], [0.6, 0.6, 0.2], atol=1e-6)


def test_rows_of_one_batch_get_their_own_n_starts(hand):
    """One call per distinct n_starts: the 1-start row keeps the mirror minimum, the 8-start
    row finds the true posture (a call with either count for both rows would not)."""
    tips = observed_tips(MIRROR_CASE[None]).reshape(8).tolist()
    row = {"x": [None] * 5 + tips}
    batch = [{**row, "n_starts": 1}, {**row, "n_starts": 8}, {**row, "n_starts": 1}]
    result = queries.complete(hand, queries.prepare(hand, batch))
    assert result.residual[1] < 0.1 * result.residual[0]
    assert result.residual[2] == pytest.approx(result.residual[0])
    pitch = result.x[:, 4]  # the mirror minimum tilts the hand the other way
    assert np.sign(pitch[1]) == np.sign(MIRROR_CASE[4]) != np.sign(pitch[0])


@pytest.mark.parametrize("query, where", [
    ({"x": [None, None, None]}, "x"),  # nothing given, no weights
    ({"x": [0.5, None, None], "c": [0.0, 0.0, 0.0]}, "c"),
    ({"given": {"s": 0.5}, "weights": {"s": 0.0}}, "given"),
])
def test_a_query_that_weighs_nothing_is_refused_where_it_says_so(query, where):
    with pytest.raises(InvalidQueryError, match="all weights are zero") as refused:
        queries.prepare(parabola(), [query], where="queries")
    assert refused.value.where == f"queries[0].{where}"
