"""``sensorimotor bench completion`` runs end to end (tiny sizes: figures come from the command)."""

from __future__ import annotations

import argparse

from sensorimotor_services.bench import completion


def test_bench_completion_reports_both_models_beside_scipy():
    parser = argparse.ArgumentParser()
    completion.add_arguments(parser)
    result = completion.run(parser.parse_args(["--queries", "40", "--scipy-queries", "5",
                                               "--no-progress"]))
    assert set(result["models"]) == {"puma6", "position3"}
    for figures in result["models"].values():
        assert 0 < figures["single_p50_ms"] <= figures["single_p99_ms"]
        assert set(figures["batch_qps"]) == {"1", "100", "1000"}
        assert figures["speedup_vs_scipy"] > 0 and figures["batch_1000_qps_one_thread"] > 0
        # the same minimum as scipy's LM on the same problems, not merely a fast answer
        assert figures["residual_median"] <= 1.01 * figures["scipy_residual_median"] + 1e-20
        assert figures["converged_fraction"] == 1.0
