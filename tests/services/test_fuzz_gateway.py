"""The gateway fuzzed from its own OpenAPI schema (schemathesis), against real processes.

Every operation of the schema the running gateway serves at ``/openapi.json`` gets
positive cases (valid per the schema) and negative ones (each breaking the schema
somewhere), with the model name drawn at random and fixed to a served model, so
that bodies reach the PSOM server rather than stopping at 404. The gateway runs as
it would off loopback: with an API token, which every case carries unless the
negative case broke the ``Authorization`` header itself.

Checks on every answer: no 5xx, its status documented for the operation, its
content type and body those the schema documents; negative cases must be refused
(4xx). Several thousand cases in all (``FUZZ_EXAMPLES`` per operation, mode and name).
"""

from __future__ import annotations

import itertools
import os
from collections import Counter

import pytest
import requests
import schemathesis
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis.errors import Unsatisfiable
from schemathesis import GenerationMode
from schemathesis.checks import not_a_server_error
from schemathesis.core.failures import Failure, FailureGroup
from schemathesis.core.parameters import ParameterLocation
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    negative_data_rejection,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)
from trained_models import small_models_env, wait_models_ready  # tests/services/

from sensorimotor.service.config import ZenohSettings
from sensorimotor_services import registry
from sensorimotor_services.gateway.app import create_app
from sensorimotor_services.gateway.settings import GatewaySettings

GATEWAY_ENV = {"SENSORIMOTOR_GATEWAY_MAX_BODY_BYTES": str(64 * 1024),
               "SENSORIMOTOR_GATEWAY_MAX_BATCH_BODY_BYTES": str(256 * 1024),
               "SENSORIMOTOR_GATEWAY_MAX_MODEL_BODY_BYTES": str(1024 * 1024)}
PSOM_ENV = {"SENSORIMOTOR_PSOM_MAX_NODES": "1000"}
TOKEN = "5e932e93bbd8aea6b247e8fd4d50fffa"  # random: a placeholder word would be refused
AUTH = {"Authorization": f"Bearer {TOKEN}"}
EXAMPLES = int(os.environ.get("FUZZ_EXAMPLES", "40"))
MIN_CASES = 2000
LINE = {"nodes": [[0.0, 1.0]], "prototypes": [[0.0, 1.0], [1.0, 3.0]], "dims": ["a", "b"]}
REFUSALS = ["400", "401", "404", "405", "406", "413", "415", "422"]
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance,
          response_headers_conformance, response_schema_conformance]


def _operations() -> list[tuple[str, str]]:
    """(method, path) of every operation, from the gateway's own schema built in process."""
    app = create_app(GatewaySettings(), ZenohSettings(), announce=False)
    return [(method.upper(), path) for path, item in app.openapi()["paths"].items()
            for method in item]


OPERATIONS = _operations()


SENSOR_SERVICES = {
    "arm-sim": ("--camera-rate", "1", "--hand-rate", "1", "--state-rate", "1",
                "--max-speed", "20"),
    "vision": (), "attention": (),
}
"""The services behind the /v1/arms, /v1/vision and /v1/attention routes (the simulator's
cameras slow: the fuzz sends its own images, theirs only show when the models are ready)."""


@pytest.fixture(scope="module")
def fuzzed(tmp_path_factory, new_system, tools):
    """A system whose gateway wants the token; a small model to complete on."""
    system = new_system(tmp_path_factory.mktemp("fuzz"), {
        "gateway": {**GATEWAY_ENV, "SENSORIMOTOR_API_TOKEN": TOKEN}, "psom": PSOM_ENV})
    try:
        system.start_router()
        system.start_psom()
        env = small_models_env(tmp_path_factory)
        for name in SENSOR_SERVICES:
            if name in registry.available():
                process = tools.spawn("serve", name, *SENSOR_SERVICES[name], *system.common(),
                                      env=env)
                system.processes[name] = process
                system.wait_alive(name, process)
        wait_models_ready(system)
        system.start_gateway()
        with requests.Session() as session:
            assert session.put(f"{system.url}/v1/models/fuzz-line", json=LINE,
                               headers=AUTH).status_code in (200, 201)
            schema = schemathesis.openapi.from_url(f"{system.url}/openapi.json")
            # a body over its route's limit is refused with 413 before it is read: a rejection
            schema.config.checks.negative_data_rejection.expected_statuses = REFUSALS
            yield system, schema, session
    finally:
        for name in SENSOR_SERVICES:
            if name in system.processes:
                system.stop(name)
        system.close()


@pytest.fixture(scope="module")
def tally() -> Counter:
    """Cases run, by (operation, status), across the parametrized test."""
    return Counter()


def _fixed_parameters(method: str, path: str) -> list[dict]:
    """Path parameters to fix: none (schemathesis draws them), then served names, so that
    bodies reach the services rather than stopping at 404."""
    choices: list[dict] = [{}]
    if "{name}" in path:  # PUT and DELETE only on a model no other case relies on
        names = ["fuzz-target"] if method in ("PUT", "DELETE") else ["puma-position",
                                                                    "fuzz-line"]
        choices += [{"name": n} for n in names]
    if "{arm}" in path:
        choices += [{"arm": "puma"}]
    return [{"path_parameters": p} if p else {} for p in choices]


def _carry_token(case) -> None:
    """The token on every case, unless the negative case broke the header itself."""
    header = case.meta.components.get(ParameterLocation.HEADER) if case.meta else None
    if header is None or header.mode != GenerationMode.NEGATIVE:
        case.headers = {**(case.headers or {}), **AUTH}


def _fuzz(system, session, strategy, mode: GenerationMode, examples: int,
          failures: list[str], statuses: Counter) -> None:
    """Run ``examples`` cases drawn from ``strategy``; failures and statuses collected."""
    checks = CHECKS + ([negative_data_rejection] if mode == GenerationMode.NEGATIVE else [])

    @settings(max_examples=examples, deadline=None, database=None, derandomize=True,
              phases=[Phase.explicit, Phase.generate], suppress_health_check=list(HealthCheck))
    @given(case=strategy)
    def run(case) -> None:
        _carry_token(case)
        try:
            response = case.call_and_validate(base_url=system.url, session=session,
                                              checks=checks, timeout=60)
        except (Failure, FailureGroup) as exc:
            failures.append(f"[{mode.value}] {exc}"[:1500])
            return
        statuses[response.status_code] += 1

    try:
        run()
    except Unsatisfiable:  # e.g. no negative case exists for GET /healthz
        pass


@pytest.mark.parametrize(("method", "path"), OPERATIONS, ids=[f"{m} {p}" for m, p in OPERATIONS])
def test_fuzz_operation(fuzzed, tally, method, path):
    system, schema, session = fuzzed
    operation = schema[path][method]
    failures: list[str] = []
    statuses: Counter = Counter()
    examples = max(EXAMPLES // 8, 5) if path.endswith("/move") else EXAMPLES
    # the documented examples first (they must work as pasted), then drawn cases
    for strategy in operation.get_strategies_from_examples():
        _fuzz(system, session, strategy, GenerationMode.POSITIVE, 3, failures, statuses)
    for mode, fixed in itertools.product((GenerationMode.POSITIVE, GenerationMode.NEGATIVE),
                                         _fixed_parameters(method, path)):
        _fuzz(system, session, operation.as_strategy(generation_mode=mode, **fixed), mode,
              examples, failures, statuses)
    for status, count in statuses.items():
        tally[(f"{method} {path}", status)] += count
    ran = sum(statuses.values()) + len(failures)
    assert not failures, f"{len(failures)} of {ran} cases failed; first:\n" + failures[0]
    assert ran > 0


def test_fuzz_ran_thousands_of_cases_and_reached_every_outcome(fuzzed, tally):
    """After the parametrized test: enough cases, none 5xx, and bodies got past 404/422."""
    assert tally, "run the whole module: this test sums up the fuzz cases before it"
    total = sum(tally.values())
    statuses = Counter()
    for (_op, status), count in tally.items():
        statuses[status] += count
    print(f"\nfuzz: {total} cases, statuses {dict(sorted(statuses.items()))}")
    assert total >= MIN_CASES * EXAMPLES / 40, f"only {total} cases ran"
    assert not [s for s in statuses if s >= 500], statuses
    # the fuzz reached each layer: auth refusals, validation, unknown models, and successes
    for status in (200, 401, 404, 422):
        assert statuses[status] > 0, statuses
    completions = sum(c for (op, s), c in tally.items() if op.endswith("/complete") and s == 200)
    assert completions > 0, "no completion succeeded: the cases never reached the PSOM"


def test_schema_served_is_the_one_the_gateway_builds(fuzzed):
    system, schema, _ = fuzzed
    served = requests.get(f"{system.url}/openapi.json", timeout=10).json()
    app = create_app(GatewaySettings(), ZenohSettings(), announce=False)
    assert served["paths"].keys() == app.openapi()["paths"].keys()
    assert {(m.upper(), p) for p, item in served["paths"].items() for m in item} == \
        set(OPERATIONS)


def test_overflowing_completion_found_by_the_fuzz_is_a_422(fuzzed):
    """The first 5xx the fuzz found: a finite value of 1e167 overflowed the completion."""
    system, _, session = fuzzed
    response = session.post(f"{system.url}/v1/models/puma-position/complete", headers=AUTH,
                            json={"x": [None, None, None, 6.85332700003099e+167, None, None]})
    assert response.status_code == 422, response.text
    assert "overflow" in response.json()["error"]["message"]
