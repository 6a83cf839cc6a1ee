"""The benchmark machinery (``pneumpc bench``) on a tiny run; timings are not asserted."""

from __future__ import annotations

import json

from click.testing import CliRunner

from pneumpc.cli import cli
from pneumpc.bench.solve_time import run_benchmark
from pneumpc.bench.minlp import available


def test_run_benchmark_structure_and_exactness():
    res = run_benchmark(circuits=("DPC",), horizons=((2, 3),), bonmin=False, n_steps=40, mpc=False)
    rows = res["results"]
    assert {r["solver"] for r in rows} == {"bnb", "exhaustive"}
    keys = {"circuit", "Nm", "Ndelta", "Np", "solver", "median_ms", "p99_ms", "max_ms",
            "solves", "exact", "mean_nodes"}
    for r in rows:
        assert keys <= set(r)
        assert r["solves"] == 40 and r["Np"] == 6
    assert all(r["exact"] is True for r in rows)
    assert "cpu_count" in res["machine"] and "loadavg_1_5_15" in res["machine_before"]
    json.dumps(res)


def test_bench_cli_help():
    out = CliRunner().invoke(cli, ["bench", "--help"])
    assert out.exit_code == 0 and "--json" in out.output and "--quick" in out.output


def test_bonmin_reports_or_skips():
    from pneumpc.bench.solve_time import record_problems
    from pneumpc.bench.minlp import bonmin_benchmark

    if not available()[0]:
        assert "skipped" in bonmin_benchmark({})
        return
    probs, _, _ctrl = record_problems("DPC", 3, 3, n_steps=30)
    res = bonmin_benchmark({("DPC", 3, 3): probs}, n_max=2)
    r = res["DPC"]
    assert r["solves"] == 2 and r["median_ms"] > 0
    assert r["failed"] == 2 or r["gap_max"] >= -1e-12      # never better than the exact optimum


def test_mpc_benchmark_rows():
    """The conventional MPC's QP timing rows (SPEC 19); timings are recorded, not asserted."""
    from pneumpc.bench.mpc import mpc_benchmark

    rows = mpc_benchmark(circuits=("DPC",), horizons=(10,), n_steps=40)
    assert len(rows) == 1
    r = rows[0]
    assert r["circuit"] == "DPC" and r["horizon"] == 10 and r["solver"] == "osqp"
    assert r["solves"] == 40 and r["failures"] == 0 and r["max_iter"] >= r["median_iter"] > 0
    assert 0 < r["median_ms"] <= r["p99_ms"] <= r["max_ms"] and r["law_median_ms"] >= r["median_ms"]
    assert 0 < r["best_of_repeats_median_ms"] <= r["best_of_repeats_max_ms"]
    # the deterministic account: iteration percentiles, capped solves, and a replay that repeats
    # the loop's solves iteration for iteration (same data, same warm starts, same order)
    assert r["median_iter"] <= r["p99_iter"] <= r["max_iter"] and r["capped"] == 0
    assert r["replay_same_iter"] == 1.0
    assert r["loadavg_before"] >= 0 and r["loadavg_after"] >= 0
    json.dumps(rows)
