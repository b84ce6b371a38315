"""Benchmarks behind ``sensorimotor bench NAME``; each prints one JSON document.

A benchmark is a module of this package with ``DESCRIPTION``,
``add_arguments(parser)`` and ``run(args) -> dict``. Speed goals are checked by
these commands, never by timed tests; each compares against a peer in the same
run, because a ratio survives a noisy machine better than a time.
"""

BENCHMARKS: dict[str, str] = {
    "completion": "sensorimotor_services.bench.completion",
    "gateway": "sensorimotor_services.bench.gateway",
    "soak": "sensorimotor_services.bench.soak",
}
