"""ARX under output noise (SPEC 15, issue 13): ``python benchmarks/bench_identify_arx.py``.

Eight independent 80 s PRBS records (seeds 1000-1007) of pump A's published
ARX with 5 RPM RMS white noise on the measured speed only; each estimator
(``oe``, ``iv``, ``ls``) selects a structure on the default grid. Prints one
JSON object: structures selected, worst coefficient error where (2, 1, 2)
was selected, the ``ls`` errors with (2, 1, 2) imposed, mean out-of-sample
FP of ``oe``, wall time per fit.
"""

from __future__ import annotations

import json
import os
import time

import numpy as np

from pneumpc.ident import experiments as ex
from pneumpc.ident import fit_arx
from pneumpc.params import DEFAULT_PARAMS

SEEDS = range(1000, 1008)


def main() -> None:
    true = DEFAULT_PARAMS.pumps.A.arx
    t = np.r_[true.a, true.b]
    out: dict = {"benchmark": "ARX under 5 RPM output noise, pump A, 8 seeds", "cpu_count": os.cpu_count(),
                 "load_average": os.getloadavg()[0], "estimators": {}}
    records = [ex.simulate_pump_prbs("A", seed=s, stop_pressure=float("inf"), speed_noise="output").frame
               for s in SEEDS]
    for est in ("oe", "iv", "ls"):
        structs, errs, times, fps = [], [], [], []
        for d in records:
            t0 = time.perf_counter()
            f = fit_arx(d, estimator=est)
            times.append(time.perf_counter() - t0)
            structs.append([f.na, f.nb, f.params.delay])
            if structs[-1] == [2, 1, 2]:
                errs.append(float(np.max(np.abs(np.r_[f.params.a, f.params.b] / t - 1.0))))
            fps.append([f.fp[1], f.fp[6], f.fp[9], f.fp_sim])
        row = {"structures": structs, "worst_rel_error_when_212": max(errs) if errs else None,
               "median_fit_s": float(np.median(times)), "mean_fp_1_6_9_sim": np.mean(fps, 0).tolist()}
        if est == "ls":
            fixed = [fit_arx(d, orders=(2, 1, 2), estimator="ls") for d in records]
            row["rel_error_with_212_imposed"] = [
                (np.r_[f.params.a, f.params.b] / t - 1.0).tolist() for f in fixed]
        out["estimators"][est] = row
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
