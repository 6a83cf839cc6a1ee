"""The latency of real-time Modbus runs, switch by switch, and what ``identify twin`` makes of it.

    python benchmarks/modbus_latency.py --runs 7            # JSON on stdout (issue 19, D-I14)

Each run: a virtual rig (:class:`pneumpc.rig.server.RigServer`, nominal PTest5-Nm5 twin) in
its own process, whose twin records the outputs it applied at every tick; ``rig run --io
modbus`` drives it for 4 s. Per run it prints:

* ``latency_mix``: for each switch of the logged command, the samples from the row that logged
  it to the first period it was in force, read from the twin's own record (the truth, which no
  log holds), counted per value;
* the fit of M, friction scale and dead volume from the defaults (= the nominal rig), with the
  late commands (the default) and without (``latency_jitter=False``): each key over nominal,
  the latency found, the late commands found, warnings.

Real time: the figures depend on the machine's load (printed), which is the point -- the phase
between the loop and the rig's ticker is whatever it is.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

EXPERIMENT = "PTest5-Nm5"
KEYS = ("params.geometry.M", "plant.friction_scale", "params.geometry.V_a0")


def _mode_of(bits: tuple[int, ...]) -> int:
    cv1, cv2, ev1, ev2 = bits[:4]
    return 2 if cv1 else 3 if cv2 else 4 if ev1 else 5 if ev2 else 1


def _server(conn: Any) -> None:
    """The virtual rig; its twin records (reading index, valve mode applied) at every tick."""
    from pneumpc.experiments.registry import get_experiment
    from pneumpc.rig.server import RigServer

    cfg = get_experiment(EXPERIMENT)
    srv = RigServer("DPC", cfg.params, cfg.plant, port=0, watchdog_s=0.1, seed=cfg.seed)
    twin, tick, record = srv.twin, srv.twin.tick, []

    def recorded(wall_s: float = float("nan")) -> Any:
        m = tick(wall_s)
        record.append((twin.k, _mode_of(twin.applied.as_tuple())))
        return m

    twin.tick = recorded
    srv.start()
    conn.send(srv.port)
    conn.recv()
    srv.stop()
    conn.send(record)


def _latency_mix(log: pd.DataFrame, applied: dict[int, int]) -> dict[str, int]:
    """Per switch of the logged command: samples from its row to the first period with it in force.

    For a latency ``L``, the mode in force during the period ending at reading ``rig_k + L`` of
    row ``i`` is row ``i``'s (on time) or row ``i - 1``'s (one sample late). The smallest ``L``
    for which every switch is one or the other is returned as ``{L: on time, L + 1: late}``.
    """
    rk, mode = log["rig_k"].to_numpy(), log["mode"].to_numpy()
    sw = [i for i in range(1, mode.size) if mode[i] != mode[i - 1] and rk[i] >= 0]
    for L in range(1, 8):
        fed = {i: applied.get(int(rk[i]) + L) for i in sw}
        on = [i for i in sw if fed[i] == mode[i]]
        late = [i for i in sw if fed[i] != mode[i] and fed[i] == mode[i - 1]]
        if len(on) + len(late) == len(sw):
            return {str(L): len(on), str(L + 1): len(late)}
    return {"unclear": len(sw)}


def one_run(folder: Path) -> dict[str, Any]:
    from pneumpc.experiments.registry import get_experiment
    from pneumpc.ident.twin import fit_twin
    from pneumpc.rig.io import ModbusIO
    from pneumpc.rig.runner import run_on_rig

    ctx = mp.get_context("spawn")
    conn, child = ctx.Pipe()
    proc = ctx.Process(target=_server, args=(child,), daemon=True)
    proc.start()
    try:
        port = conn.recv()
        cfg = get_experiment(EXPERIMENT)
        run = run_on_rig(cfg, ModbusIO("127.0.0.1", port, "DPC", cfg.params.timing.Ts), folder,
                         duration_s=4.0, force=True, figures=False)
    finally:
        conn.send("stop")
        record = conn.recv() if conn.poll(30) else []
        proc.join(10)
    log = pd.read_parquet(folder / "timeseries.parquet")
    res: dict[str, Any] = {"overrun_fraction": run.metrics["loop"]["overrun_fraction"],
                           "latency_mix": _latency_mix(log, dict(record))}
    for name, jitter in (("fit", True), ("fit_one_latency", False)):
        f = fit_twin(folder / "timeseries.parquet", "DPC", ",".join(KEYS), latency_jitter=jitter)
        res[name] = {"over_nominal": {k: f.fitted[k] / f.start[k] for k in KEYS},
                     "max_rel_error": max(abs(f.fitted[k] / f.start[k] - 1.0) for k in KEYS),
                     "d_hw": f.latency["value"], "late_commands": f.latency.get("late_commands"),
                     "switches": f.latency.get("switches"), "cost": 2.0 * f.cost,
                     "rms_over_noise": {ch: f.residuals[ch].get("rms_over_noise")
                                        for ch in ("pa_Pa", "pb_Pa")},
                     "warnings": f.warnings, "elapsed_s": f.elapsed_s}
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--keep", type=Path, default=None, metavar="DIR",
                    help="Keep each run's folder (log, metrics) in DIR/runN instead of a temporary one.")
    a = ap.parse_args(argv)
    out: dict[str, Any] = {"benchmark": "modbus latency per switch and identify twin", "experiment": EXPERIMENT,
                           "cpu_count": os.cpu_count(), "loadavg_before": os.getloadavg(), "runs": []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(a.runs):
            r = one_run((a.keep or Path(tmp)) / f"run{i}")
            out["runs"].append(r)
            print(f"run {i}: latency {r['latency_mix']}, max key error {r['fit']['max_rel_error']:.3%} "
                  f"(one latency: {r['fit_one_latency']['max_rel_error']:.3%})", file=sys.stderr)
    out["loadavg_after"] = os.getloadavg()
    errs = [r["fit"]["max_rel_error"] for r in out["runs"]]
    errs1 = [r["fit_one_latency"]["max_rel_error"] for r in out["runs"]]
    out["summary"] = {"runs_within_5_percent": int(np.sum(np.array(errs) <= 0.05)),
                      "runs_within_5_percent_one_latency": int(np.sum(np.array(errs1) <= 0.05)),
                      "mixed_latency_runs": sum(min(r["latency_mix"].values()) > 0 and "unclear" not in
                                                r["latency_mix"] for r in out["runs"]),
                      "worst_max_rel_error": max(errs), "worst_max_rel_error_one_latency": max(errs1)}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
