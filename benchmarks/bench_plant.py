"""Plant speed benchmark: simulated seconds per wall second (SPEC 4; issue #3).

Runs each plant through the ``Plant.step`` interface (Python per sample,
compiled sub-steps) for ``--sim-seconds`` of a busy mode pattern -- a new
mode every 3 samples cycling through M1..M5, and for VC the 150/200 kPa
pump hysteresis computed from the measured tank pressure -- after a
warm-up run that triggers numba compilation. Prints JSON:

    {"results": [{"circuit", "sub_step_s", "sim_seconds", "wall_seconds",
                  "realtime_factor"}], "machine": {...}}

Usage::

    python benchmarks/bench_plant.py [--sim-seconds 128] [--sub-steps 0.0005,0.00025]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numba
import numpy as np

from pneumpc.plant import DPCPlant, PlantOptions, VCPlant


def run(cls, sub_step: float, sim_seconds: float) -> float:
    plant = cls(options=PlantOptions(sub_step_s=sub_step))
    m = plant.reset(pt=200e3) if cls is VCPlant else plant.reset()
    n = int(round(sim_seconds / plant.Ts))
    pattern = (2, 5, 1, 3, 4, 1, 2, 1, 3, 1)
    pump = False
    t0 = time.perf_counter()
    for k in range(n):
        mode = pattern[(k // 3) % len(pattern)]
        if m.pt < 150e3:
            pump = True
        elif m.pt >= 200e3:
            pump = False
        m = plant.step(mode, pump)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-seconds", type=float, default=128.0)
    ap.add_argument("--sub-steps", default="0.0005,0.00025")
    ap.add_argument("--repeat", type=int, default=3, help="best of N runs")
    args = ap.parse_args()
    results = []
    for cls in (DPCPlant, VCPlant):
        for h in (float(s) for s in args.sub_steps.split(",")):
            run(cls, h, 1.0)  # warm-up / compile
            wall = min(run(cls, h, args.sim_seconds) for _ in range(args.repeat))
            results.append({
                "circuit": cls.circuit, "sub_step_s": h, "sim_seconds": args.sim_seconds,
                "wall_seconds": round(wall, 4), "realtime_factor": round(args.sim_seconds / wall, 1),
            })
    machine = {
        "platform": platform.platform(), "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(), "python": platform.python_version(),
        "numpy": np.__version__, "numba": numba.__version__,
    }
    print(json.dumps({"results": results, "machine": machine}, indent=2))


if __name__ == "__main__":
    main()
