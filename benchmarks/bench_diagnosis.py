"""Fault-detector cost per sample (SPEC 20, issue 19: <= 0.1 ms per sample).

    .venv/bin/python benchmarks/bench_diagnosis.py [--circuit DPC] [--repeats 5] [--samples 2000]

Feeds a :class:`pneumpc.diagnosis.FaultDetector` the readings and commands
of a simulated fault-free run of the campaign's reference experiment
(PTest5-Nm5 / VTest6), sample by sample as the loop does
(``update`` -> ``substitute`` -> ``commanded``), and times each sample with
``perf_counter``. Prints one JSON document: median, p99 and max per sample
[ms], the target and whether it is met, and the machine's load average
(the machine is shared: say what load the figures were measured under), and
the same figures in thread CPU time, which the OS's other processes do not
inflate.
The compile (numba, cached) happens before timing.

Both backends are timed on the same samples, repeat by repeat in turn (so a change of the
machine's load hits both alike): the compiled detector (the default; its figures are the
top-level ``per_sample_*`` keys) and its Python reference (``backend="python"``, D-DG10), and
``compiled_vs_python`` gives the ratio python / compiled of each figure.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--circuit", default="DPC", choices=["DPC", "VC"])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--samples", type=int, default=2000, help="samples timed per repeat")
    ap.add_argument("--thresholds", default=None, help="thresholds file (default: the packaged one)")
    args = ap.parse_args()

    from pneumpc.diagnosis import FaultDetector, load_thresholds
    from pneumpc.experiments.registry import get_experiment
    from pneumpc.runs.runner import simulate_experiment
    from pneumpc.rig.campaign import REFERENCE
    from pneumpc.signals import Measurement

    cfg = get_experiment(REFERENCE[args.circuit])
    res = simulate_experiment(cfg)
    d = res.data
    n = d["t_s"].size
    th = load_thresholds(args.circuit, args.thresholds)
    dets = {b: FaultDetector(args.circuit, cfg.params, th, backend=b) for b in ("numba", "python")}
    meas = [Measurement(float(d["t_s"][k]), float(d["y_m"][k]), float(d["pa_Pa"][k]),
                        float(d["pb_Pa"][k]), float(d["pt_Pa"][k]), float(d["n_a_rpm"][k]),
                        float(d["n_b_rpm"][k])) for k in range(n)]
    modes = d["mode"].astype(int).tolist()
    pumps = d["pump_on"].astype(bool).tolist()
    for det in dets.values():
        for k in range(min(n, 50)):          # compile / load the kernels
            det.update(meas[k])
            det.commanded(modes[k], pumps[k])
    load0 = os.getloadavg()
    wall = {b: [] for b in dets}
    cpus = {b: [] for b in dets}
    alarms = {b: 0 for b in dets}
    for _ in range(args.repeats):
        for b, det in dets.items():
            times, cpu = wall[b], cpus[b]
            det.reset()
            for i in range(args.samples):
                k = i % n
                if k == 0 and i:
                    alarms[b] += len(det.alarms)
                    det.reset()
                t0 = time.perf_counter()
                c0 = time.thread_time_ns()
                det.update(meas[k])
                det.substitute(meas[k])
                det.commanded(modes[k], pumps[k])
                cpu.append((time.thread_time_ns() - c0) * 1e-6)
                times.append(time.perf_counter() - t0)
            alarms[b] += len(det.alarms)

    def figures(x: list[float]) -> dict[str, float]:
        a = np.asarray(x)
        return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)),
                "max": float(np.max(a)), "mean": float(np.mean(a))}

    times, cpu = wall["numba"], cpus["numba"]
    py_wall, py_cpu = figures([t * 1e3 for t in wall["python"]]), figures(cpus["python"])
    ms = np.asarray(times) * 1e3
    cms = np.asarray(cpu)
    doc = {
        "benchmark": "fault detector per sample (update + substitute + commanded)",
        "circuit": args.circuit, "experiment": cfg.name, "samples_timed": int(ms.size),
        "per_sample_ms": {"median": float(np.median(ms)), "p99": float(np.percentile(ms, 99)),
                          "max": float(np.max(ms)), "mean": float(np.mean(ms))},
        # CPU time of the thread: what the detector costs, without the time the OS gave other
        # processes in between (on a shared machine the wall-clock p99 is the scheduler's)
        "per_sample_cpu_ms": {"median": float(np.median(cms)), "p99": float(np.percentile(cms, 99)),
                              "max": float(np.max(cms)), "mean": float(np.mean(cms))},
        "target_ms": 0.1, "target_met_median": bool(np.median(ms) <= 0.1),
        "target_met_p99_wall": bool(np.percentile(ms, 99) <= 0.1),
        "target_met_p99_cpu": bool(np.percentile(cms, 99) <= 0.1),
        "backend": "numba",
        "python_reference": {"per_sample_ms": py_wall, "per_sample_cpu_ms": py_cpu,
                             "alarms_on_the_fault_free_run": alarms["python"]},
        # the same samples, the same repeats: how much the compiled detector saves
        "compiled_vs_python": {
            "cpu_median_ratio": py_cpu["median"] / float(np.median(cms)),
            "cpu_p99_ratio": py_cpu["p99"] / float(np.percentile(cms, 99)),
            "cpu_mean_ratio": py_cpu["mean"] / float(np.mean(cms)),
            "wall_median_ratio": py_wall["median"] / float(np.median(ms))},
        "alarms_on_the_fault_free_run": alarms["numba"],
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "processor": platform.processor() or platform.machine(),
                    "load_average_before": load0, "load_average_after": os.getloadavg()},
    }
    print(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
