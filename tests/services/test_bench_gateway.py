"""``sensorimotor bench gateway`` runs end to end (tiny sizes: figures come from the command)."""

from __future__ import annotations

import argparse

from sensorimotor_services.bench import gateway


def test_bench_gateway_measures_every_layer():
    parser = argparse.ArgumentParser()
    gateway.add_arguments(parser)
    args = parser.parse_args(["--queries", "5", "--requests", "10", "--duration", "0.3",
                              "--concurrency", "2", "--kinds", "fk"])
    result = gateway.run(args)
    fk = result["kinds"]["fk"]
    for layer in ("in_process", "zenoh", "http"):
        assert fk[layer]["n"] == 10 and fk[layer]["p50_ms"] > 0
    for layer in ("zenoh", "http"):
        sustained = fk[layer]["sustained"]
        assert sustained["errors"] == 0 and sustained["requests"] > 0
    assert fk["http"]["errors"] == 0
    assert set(fk["targets_met"]) == {"http_p50_le_3ms", "http_ge_500_req_per_s_zero_errors",
                                      "zenoh_p50_le_1ms"}
