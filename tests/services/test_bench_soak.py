"""``sensorimotor bench soak`` runs end to end at a small size (the figures come from the
command: 300 req/s for 60 s is a bench run, not a test)."""

from __future__ import annotations

import argparse

from sensorimotor_services.bench import soak


def test_bench_soak_counts_every_request_and_its_recorded_exchange():
    parser = argparse.ArgumentParser()
    soak.add_arguments(parser)
    args = parser.parse_args(["--seconds", "2", "--rate", "40", "--warmup", "0.5", "--no-arm"])
    result = soak.run(args)
    load = result["load"]
    assert load["sent"] == 80
    assert load["answered"] + load["refused_in_flight_cap"] == load["sent"]
    assert load["errors"] == 0, load["error_examples"]
    assert load["p50_ms"] > 0 and load["p99_ms"] >= load["p50_ms"]
    assert sum(k["n"] for k in load["by_kind"].values()) == load["answered"]
    recorded = result["recorded"]
    assert recorded["recording_complete"] and recorded["recorder_exit"] == 0
    assert recorded["exchanges"] == load["answered"]
    assert recorded["zenoh_exchanges_for_http"] == recorded["http_exchanges"]
    assert set(result["memory_mib"]) == {"router", "recorder", "psom", "gateway"}
    assert all(m["start"] > 0 and m["end"] > 0 for m in result["memory_mib"].values())
    assert set(result["targets_met"]) >= {"zero_errors", "p99_le_20ms", "recorded_eq_answered",
                                          "memory_growth_le_10pct", "rate_and_duration"}
