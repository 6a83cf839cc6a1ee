"""Twin calibration benchmark (SPEC 15, issue 13): ``python benchmarks/bench_identify_twin.py``.

Makes closed-loop logs with the twin (hidden payload ``params.geometry.M`` = 1.3 kg,
``plant.friction_scale`` = 1.2, dead volume ``params.geometry.V_a0`` = 8 mL), then fits
those three keys from the defaults with :func:`pneumpc.ident.twin.fit_twin` and prints
one JSON object: per log, the wall time of the fit, the replays and the relative error
of each key. Logs: PTest5-Nm5 (7.5 s, DPC), VTest6 (7.5 s, VC), DPC-long-Nm5 (88.5 s),
and PTest5-Nm5 with pressure/position noise. ``--quick`` skips the long log.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time

from pneumpc.experiments.config import apply_overrides
from pneumpc.experiments.registry import get_experiment
from pneumpc.runs.runner import simulate_experiment
from pneumpc.ident.twin import fit_twin

HIDDEN = {"params.geometry.M": 1.3, "plant.friction_scale": 1.2, "params.geometry.V_a0": 8e-6}
CASES = [
    ("PTest5-Nm5", "DPC", {}),
    ("VTest6", "VC", {}),
    ("PTest5-Nm5+noise", "DPC", {"plant.noise_p": 300.0, "plant.noise_y": 2e-6, "seed": 5}),
    ("DPC-long-Nm5", "DPC", {}),
]


def main(argv: list[str]) -> None:
    quick = "--quick" in argv
    out = {"benchmark": "identify twin, 3 keys", "keys": list(HIDDEN), "truth": HIDDEN,
           "cpu_count": os.cpu_count(), "python": platform.python_version(), "logs": []}
    for name, circuit, extra in CASES:
        if quick and "long" in name:
            continue
        cfg = apply_overrides(get_experiment(name.split("+")[0]), {**HIDDEN, **extra})
        t0 = time.perf_counter()
        res = simulate_experiment(cfg)
        log = res.to_pandas()
        t_log = time.perf_counter() - t0
        # VC: pre-charge as long as the logged run did (what metrics.json says for a run folder)
        fit = fit_twin(log, circuit, list(HIDDEN),
                       precharge_s=res.init_time_s if circuit == "VC" else None)
        out["logs"].append({
            "log": name, "circuit": circuit, "duration_s": float(log.t_s.iloc[-1]),
            "log_simulation_s": round(t_log, 2), "fit_wall_s": round(fit.elapsed_s, 2),
            "replays": fit.replays, "nfev": fit.nfev,
            "rel_error": {k: fit.fitted[k] / v - 1.0 for k, v in HIDDEN.items()},
            "rel_std": {k: fit.std[k] / fit.fitted[k] for k in HIDDEN},
            "max_abs_rel_error": max(abs(fit.fitted[k] / v - 1.0) for k, v in HIDDEN.items()),
        })
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main(sys.argv[1:])
