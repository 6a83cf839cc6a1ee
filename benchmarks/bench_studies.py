"""Study engine benchmark: speedup on 1 vs 2 workers and per-run overhead (SPEC 12; issue 10).

Runs the same ``--runs``-run study (``--experiment`` with ``plant.mass_scale``
spread over 0.8..1.6, ``--n-patterns`` patterns each) twice in one process,
each time into a fresh folder so every run is simulated: on a local Dask
cluster of 1 worker, then of 2 workers (``--workers``). From what the engine
records it reports, per worker count:

* ``compute_wall_s`` (study.json: first submission to last result) and
  ``wall_time_s`` (the whole ``run_study`` call, cluster start included);
* ``sim_s``: the sum of the runs' ``sim_time_s`` column (the closed-loop
  simulation alone, inside the worker task);
* ``in_task_overhead_s``: sum of ``task_time_s - sim_time_s`` (fingerprint,
  time series to pandas, metrics, writing ``metrics.json``);
* ``scheduling_gap_s``: ``workers * compute_wall_s - sum(task_time_s)``, the
  worker time not spent in a task (dispatch, result transfer, the client's
  bookkeeping, start and end imbalance);
* ``overhead_fraction`` = (in-task overhead + scheduling gap) / ``sim_s``
  (target <= 0.10) and ``per_run_overhead_ms``;
* the speedup ``compute_wall_s(1) / compute_wall_s(N)`` (target >= 1.7 on 2
  workers) and the same for ``wall_time_s``.

The first run on each worker process loads the compiled numba kernels from
the cache inside the simulation; ``first_run_extra_s`` estimates that cost
(the slowest ``sim_time_s`` minus the median, per worker count) -- it is in
``sim_s``, not in the overhead.

Also recorded: nproc, CPU model, load average before and after, versions,
UTC time. Prints JSON to stdout and saves it under ``benchmarks/results/``
(``--save``, default ``benchmarks/results/studies-<date>.json``; ``--no-save``).

Usage::

    python benchmarks/bench_studies.py [--runs 64] [--workers 1,2] [--n-patterns 2]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _load() -> list[float]:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return []


def _study_file(folder: Path, experiment: str, runs: int, n_patterns: int) -> Path:
    values = ", ".join(f"{v:.6f}" for v in np.linspace(0.8, 1.6, runs))
    p = folder / "bench-study.toml"
    p.write_text(f'experiment = "{experiment}"\n[set]\nn_patterns = {n_patterns}\n'
                 f'[grid]\n"plant.mass_scale" = [{values}]\n')
    return p


def measure(spec, out: Path, workers: int) -> dict:
    from pneumpc.studies.run import run_study

    res = run_study(spec, out, workers=workers, progress=False)
    s = res.summary
    t = res.table
    if s["new_runs"] != len(t) or s["failed"]:
        raise SystemExit(f"benchmark study did not simulate every run cleanly: {s}")
    sim = float(t["sim_time_s"].sum())
    task = float(t["task_time_s"].sum())
    wall = float(s["compute_wall_s"])
    n_workers = int(s["workers"])
    in_task = task - sim
    gap = n_workers * wall - task
    sims = t["sim_time_s"].to_numpy(float)
    return {
        "workers": n_workers,
        "runs": int(len(t)),
        "compute_wall_s": wall,
        "wall_time_s": float(s["wall_time_s"]),
        "numba_warm_s": float(s.get("numba_warm_s", 0.0)),
        "sim_s": sim,
        "task_s": task,
        "in_task_overhead_s": in_task,
        "scheduling_gap_s": gap,
        "overhead_fraction": (in_task + gap) / sim,
        "per_run_overhead_ms": 1e3 * (in_task + gap) / len(t),
        "per_run_in_task_overhead_ms": 1e3 * in_task / len(t),
        "per_run_sim_ms_median": 1e3 * float(np.median(sims)),
        "first_run_extra_s": float(sims.max() - statistics.median(sims)),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=64)
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    ap.add_argument("--experiment", default="PTest5")
    ap.add_argument("--n-patterns", type=int, default=2)
    ap.add_argument("--save", type=Path, default=None,
                    help="JSON file (default benchmarks/results/studies-<date>.json)")
    ap.add_argument("--no-save", action="store_true")
    a = ap.parse_args(argv)
    counts = [int(w) for w in a.workers.split(",") if w.strip()]

    import dask
    import distributed

    import pneumpc
    from pneumpc.studies.spec import load_study

    load_before = _load()
    started = _dt.datetime.now(_dt.timezone.utc)
    results = []
    with tempfile.TemporaryDirectory(prefix="pneumpc-bench-studies-") as tmp:
        spec = load_study(_study_file(Path(tmp), a.experiment, a.runs, a.n_patterns))
        for w in counts:
            results.append(measure(spec, Path(tmp) / f"w{w}", w))
    load_after = _load()
    base = results[0]
    for r in results:
        r["speedup_compute"] = base["compute_wall_s"] / r["compute_wall_s"]
        r["speedup_wall"] = base["wall_time_s"] / r["wall_time_s"]
    out = {
        "benchmark": "studies",
        "study": {"experiment": a.experiment, "n_patterns": a.n_patterns, "runs": a.runs,
                  "key": "plant.mass_scale in 0.8..1.6"},
        "results": results,
        "targets": {"speedup_2_workers": 1.7, "overhead_fraction": 0.10},
        "machine": {
            "nproc": os.cpu_count(),
            "cpu_model": _cpu_model(),
            "load_average_before": load_before,
            "load_average_after": load_after,
            "python": platform.python_version(),
            "platform": platform.platform(),
            "pneumpc": pneumpc.__version__,
            "dask": dask.__version__,
            "distributed": distributed.__version__,
            "utc_start": started.isoformat(timespec="seconds"),
            "utc_end": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        },
    }
    text = json.dumps(out, indent=2)
    print(text)
    if not a.no_save:
        path = a.save or (Path(__file__).parent / "results"
                          / f"studies-{started.date().isoformat()}.json")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text + "\n")
        print(f"saved {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
