"""A results folder with known content for the dashboard tests (SPEC 18).

``results/`` holds a reproduction (three finished runs, one failed, one
still being written), and ``studies/payload`` a study of three runs, laid out
as ``pneumpc reproduce`` and ``pneumpc study run`` write them. The values
are chosen so the tests can check what the API and the pages show.
"""

from __future__ import annotations

import json
import os
import socket
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

N = 501          # samples of each run (5 s at Ts = 10 ms)


def series(circuit: str, amp_m: float) -> pd.DataFrame:
    t = np.arange(N) * 0.01
    yd = amp_m * (t > 0.5)
    y = yd * (1 - np.exp(-(t - 0.5).clip(0) / 0.2))
    df = pd.DataFrame({
        "t_s": t, "yd_m": yd, "y_m": y, "pa_Pa": 3e5 + 1e4 * np.sin(t), "pb_Pa": 2e5 + 0 * t,
        "pt_Pa": (6e5 + 0 * t) if circuit == "VC" else np.nan, "n_a_rpm": 1000.0 + 0 * t,
        "n_b_rpm": 0.0 * t, "mode": (np.arange(N) // 50) % 5 + 1, "pump_on": 1,
        "e_system_J": 2.0 * t, "e_pump_J": 1.5 * t, "e_valve_J": 0.5 * t, "fallback": "",
    })
    return df


def write_run(d: Path, name: str, circuit: str, rmse: float, energy: float, *, status: str = "complete",
              ts: bool = True, amp_m: float = 0.1) -> None:
    d.mkdir(parents=True)
    m = {"experiment": name, "circuit": circuit, "status": status, "complete": status == "complete",
         "rmse_mm": rmse, "msse_mm": rmse / 10, "mae_mm": rmse / 2, "stalled": False,
         "energy_J": {"system": energy, "pump": 0.75 * energy, "valve": 0.25 * energy}}
    if status == "failed":
        m.update(rmse_mm=None, msse_mm=None, reason="RuntimeError: boom")
    (d / "metrics.json").write_text(json.dumps(m))
    (d / "status.json").write_text(json.dumps({"status": status, "experiment": name}))
    if ts:
        series(circuit, amp_m).to_parquet(d / "timeseries.parquet", index=False)


@pytest.fixture(scope="session")
def results(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``BASE/results`` (a reproduction) and ``BASE/studies/payload`` (a study); returns BASE."""
    base = tmp_path_factory.mktemp("dash")
    r = base / "results"
    write_run(r / "PTest5", "PTest5", "DPC", 1.25, 40.0, amp_m=0.1)
    write_run(r / "PTest6", "PTest6", "DPC", 2.5, 55.0, amp_m=0.05)
    write_run(r / "VTest6", "VTest6", "VC", 3.75, 70.0)
    write_run(r / "PTest1", "PTest1", "DPC", 0, 0, status="failed", ts=False)
    # a run still being written by a live process: status.json and Parquet parts only
    w = r / "PTest2"
    (w / "timeseries.parts").mkdir(parents=True)
    series("DPC", 0.1).iloc[:200].to_parquet(w / "timeseries.parts" / "part-00000.parquet", index=False)
    (w / "status.json").write_text(json.dumps({"status": "running", "experiment": "PTest2",
                                               "host": socket.gethostname(), "pid": os.getpid()}))
    (r / "report.html").write_text("<html></html>")
    (r / "figures").mkdir()
    # a study: study.json, results.parquet, runs/<fingerprint>/metrics.json
    s = base / "studies" / "payload"
    rows = []
    for i, (mass, rmse, e) in enumerate([(0.5, 1.0, 50.0), (1.0, 2.0, 40.0), (2.0, 3.0, 60.0)]):
        fp = f"fp{i}"
        write_run(s / "runs" / fp, "PTest5", "DPC", rmse, e, ts=(i == 0))
        rows.append({"params.geometry.M": mass, "rmse_mm": rmse, "energy_system_J": e, "stalled": False,
                     "status": "complete", "fingerprint": fp, "run_dir": f"runs/{fp}"})
    pd.DataFrame(rows).to_parquet(s / "results.parquet", index=False)
    (s / "study.json").write_text(json.dumps({"status": "complete", "runs": 3,
                                              "identity": {"keys": ["params.geometry.M"], "base": "PTest5"}}))
    return base
