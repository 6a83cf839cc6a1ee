"""Rig benchmark (SPEC 13, issue 11): the real-time loop against the virtual rig over Modbus TCP.

    .venv/bin/python benchmarks/bench_rig.py [--repeats 3] [--out DIR] [--skip-budget]

1. ``pneumpc rig serve --circuit DPC`` on a free localhost port (its own
   process), then ``pneumpc rig run PTest5-Nm5 --io modbus://127.0.0.1:PORT``
   for the full 7.5 s, ``--repeats`` times: overrun fraction, period p99,
   I/O round-trip p99 and RMSE from each run's metrics.json;
2. ``pneumpc run PTest5-Nm5`` (simulated) as the RMSE reference;
3. the time-budget case ``pneumpc run PTest5 --set controller.Nm=8 --set
   controller.Ndelta=2 --set controller.time_budget_ms=2``: solve p99 and
   the fraction of solves proven optimal (skipped with --skip-budget or if
   the configuration key does not exist);
4. the live dashboard (SPEC 18, issue 21): ``pneumpc rig run PTest5 --io sim``
   without and with ``--live`` (alternating, ``--repeats`` times each) while
   a client reads ``GET /api/live``: the loop's overrun fraction with and
   without, how far each sample trails the loop when the client gets it
   (receive time - the loop's publish time, same clock; the first event, the
   history, left out), the updates per second and the datagrams dropped.
   ``--live-only`` runs this section alone.

Prints one JSON document: the figures, the targets of the issue and whether
each is met, and the machine (cores, CPU, load average before and after --
the machine is shared, so say what load the figures were measured under).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import select
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd

BIN = Path(sys.executable).parent / "pneumpc"


def free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def wait_for_server(port: int, timeout: float = 60.0) -> None:
    from pymodbus.client import ModbusTcpClient

    t0 = time.time()
    while time.time() - t0 < timeout:
        c = ModbusTcpClient("127.0.0.1", port=port, timeout=1.0, retries=0)
        try:
            if c.connect() and not c.read_input_registers(0, count=2, device_id=1).isError():
                return
        except Exception:  # noqa: BLE001 - not up yet
            pass
        finally:
            c.close()
        time.sleep(0.5)
    raise RuntimeError(f"rig serve did not answer on port {port} within {timeout} s")


def _live_client(base: str, lags: list[float], stamps: list[float], stop: threading.Event,
                 hub_lags: list[float] | None = None) -> None:
    """Read /api/live until the server goes: each sample's lag [ms] (and its part up to the
    dashboard's receipt, ``hub_lags``), each non-empty event's time [s]."""
    import httpx

    first = True
    try:
        with httpx.stream("GET", base + "api/live", timeout=httpx.Timeout(5.0, read=None)) as r:
            for line in r.iter_lines():
                if stop.is_set():
                    return
                if not line.startswith("data: "):
                    continue
                now = time.time()
                msg = json.loads(line[6:])
                if msg["samples"]:
                    if not first:
                        lags.extend((now - x["wall_s"]) * 1e3 for x in msg["samples"])
                        if hub_lags is not None:
                            hub_lags.extend((x["recv_s"] - x["wall_s"]) * 1e3 for x in msg["samples"])
                        stamps.append(now)
                    first = False
    except (httpx.HTTPError, OSError):
        return


def _rig_run(d: Path, live: bool, duration: float) -> dict:
    """One ``rig run PTest5 --io sim`` (with --live: a client on /api/live); its loop figures."""
    cmd = [str(BIN), "rig", "run", "PTest5", "--io", "sim", "--out", str(d), "--force",
           "--duration", str(duration)] + (["--live", "--live-port", "0"] if live else [])
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    lags: list[float] = []
    hub_lags: list[float] = []
    stamps: list[float] = []
    stop = threading.Event()
    th = None
    text = b""
    fd = proc.stdout.fileno()
    while live and th is None and proc.poll() is None:
        if select.select([fd], [], [], 0.5)[0]:
            text += os.read(fd, 4096)
            m = re.search(rb"live dashboard: (\S+?)#/live", text)
            if m:
                th = threading.Thread(target=_live_client, args=(m.group(1).decode(), lags, stamps, stop, hub_lags),
                                      daemon=True)
                th.start()
    rest, _ = proc.communicate()
    stop.set()
    if th is not None:
        th.join(timeout=10)
    m = json.loads((d / "metrics.json").read_text())
    lp = m["loop"]
    r = {"live": live, "status": m["status"], "overrun_fraction": lp["overrun_fraction"],
         "overruns": lp["overruns"], "samples": lp["samples"], "period_p99_ms": lp["period_ms"]["p99"],
         "exit": proc.returncode}
    if live:
        lv = m.get("live", {})
        span = (stamps[-1] - stamps[0]) if len(stamps) > 1 else float("nan")
        r.update(datagrams_sent=lv.get("sent"), datagrams_dropped=lv.get("dropped"),
                 samples_received=len(lags),
                 lag_ms={"median": float(np.median(lags)), "p99": float(np.percentile(lags, 99)),
                         "max": float(np.max(lags))} if lags else None,
                 lag_to_dashboard_ms={"median": float(np.median(hub_lags)),
                                      "p99": float(np.percentile(hub_lags, 99)),
                                      "max": float(np.max(hub_lags))} if hub_lags else None,
                 updates_per_s=(len(stamps) - 1) / span if len(stamps) > 1 else None)
    return r


def live_section(out: Path, repeats: int, duration: float = 7.5) -> tuple[dict, dict]:
    """Section 4: overruns without and with --live, the live lag and rate (SPEC 18)."""
    runs = []
    for i in range(repeats):
        for live in (False, True):
            runs.append(_rig_run(out / f"live{int(live)}-{i}", live, duration))
    off = [r for r in runs if not r["live"]]
    on = [r for r in runs if r["live"]]
    lag_p99 = max((r["lag_ms"]["p99"] for r in on if r["lag_ms"]), default=float("nan"))
    lag_max = max((r["lag_ms"]["max"] for r in on if r["lag_ms"]), default=float("nan"))
    rate = min((r["updates_per_s"] for r in on if r["updates_per_s"]), default=float("nan"))
    worst = {"overrun_fraction_without": max(r["overrun_fraction"] for r in off),
             "overrun_fraction_with": max(r["overrun_fraction"] for r in on),
             "lag_p99_ms": lag_p99, "lag_max_ms": lag_max, "updates_per_s_min": rate,
             "datagrams_dropped": sum(r["datagrams_dropped"] or 0 for r in on)}
    targets = {"live_lag_max_ms<=200": lag_max <= 200.0,
               "live_updates_per_s>=10": rate >= 10.0,
               "live_overrun_fraction<=0.01": worst["overrun_fraction_with"] <= 0.01,
               "live_all_complete": all(r["status"] == "complete" for r in runs)}
    return {"experiment": "PTest5", "io": "sim", "duration_s": duration, "repeats": repeats,
            "runs": runs, "worst": worst}, targets


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--skip-budget", action="store_true")
    ap.add_argument("--live-only", action="store_true", help="only section 4 (the live dashboard)")
    a = ap.parse_args()
    out = a.out or Path(tempfile.mkdtemp(prefix="bench_rig_"))
    out.mkdir(parents=True, exist_ok=True)
    load_before = os.getloadavg()
    doc: dict = {"machine": {"cpus": os.cpu_count(), "cpu": cpu_model(),
                             "python": platform.python_version(), "load_average_before": load_before}}
    if a.live_only:
        doc["live"], targets = live_section(out, a.repeats)
        doc["targets_met"] = targets
        doc["machine"]["load_average_after"] = os.getloadavg()
        doc["out"] = str(out)
        print(json.dumps(doc, indent=2))
        return

    # 2. the simulated reference
    sim = subprocess.run([str(BIN), "run", "PTest5-Nm5", "--out", str(out / "sim"), "--force",
                          "--quiet"], capture_output=True, text=True)
    if sim.returncode != 0:
        raise SystemExit(sim.stderr)
    rmse_sim = json.loads((out / "sim" / "metrics.json").read_text())["rmse_mm"]

    # 1. the rig over Modbus TCP
    port = free_port()
    srv = subprocess.Popen([str(BIN), "rig", "serve", "--circuit", "DPC", "--port", str(port)],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    runs = []
    try:
        wait_for_server(port)
        for i in range(a.repeats):
            d = out / f"rig{i}"
            r = subprocess.run([str(BIN), "rig", "run", "PTest5-Nm5", "--io",
                                f"modbus://127.0.0.1:{port}", "--out", str(d), "--force"],
                               capture_output=True, text=True)
            m = json.loads((d / "metrics.json").read_text())
            lp = m["loop"]
            runs.append({"status": m["status"], "rmse_mm": m.get("rmse_mm"),
                         "overrun_fraction": lp["overrun_fraction"], "overruns": lp["overruns"],
                         "period_ms": lp["period_ms"], "io_ms": lp["io_ms"],
                         "compute_ms": lp["compute_ms"], "io_errors": lp["io_errors"],
                         "scheduling": lp["scheduling"], "load_average": m["rig"]["load_average"],
                         "exit": r.returncode})
    finally:
        srv.terminate()
        srv.wait(timeout=10)
    worst = {
        "overrun_fraction": max(r["overrun_fraction"] for r in runs),
        "period_p99_ms": max(r["period_ms"]["p99"] for r in runs),
        "io_p99_ms": max(r["io_ms"]["p99"] for r in runs),
        "rmse_mm": max(r["rmse_mm"] for r in runs if r["rmse_mm"] is not None),
    }
    doc["rig"] = {"experiment": "PTest5-Nm5", "duration_s": 7.5, "repeats": a.repeats,
                  "runs": runs, "worst": worst, "rmse_simulated_mm": rmse_sim}
    targets = {
        "overrun_fraction<=0.01": worst["overrun_fraction"] <= 0.01,
        "period_p99_ms<=10.5": worst["period_p99_ms"] <= 10.5,
        "io_p99_ms<=5": worst["io_p99_ms"] <= 5.0,
        "rmse<=1.5*sim+1mm": worst["rmse_mm"] <= 1.5 * rmse_sim + 1.0,
        "all_complete": all(r["status"] == "complete" for r in runs),
    }

    # 3. the time budget
    if not a.skip_budget:
        d = out / "budget"
        b = subprocess.run([str(BIN), "run", "PTest5", "--set", "controller.Nm=8", "--set",
                            "controller.Ndelta=2", "--set", "controller.time_budget_ms=2",
                            "--out", str(d), "--force", "--quiet"], capture_output=True, text=True)
        if b.returncode == 0:
            df = pd.read_parquet(d / "timeseries.parquet")
            s = df.loc[df.fallback == "", "solve_ms"].to_numpy()
            s = s[np.isfinite(s)]
            entry = {"solve_ms": {"median": float(np.median(s)), "p99": float(np.percentile(s, 99)),
                                  "max": float(np.max(s))},
                     "rmse_mm": json.loads((d / "metrics.json").read_text())["rmse_mm"]}
            if "proven_optimal" in df:
                entry["proven_fraction"] = float(df["proven_optimal"].mean())
                entry["every_solve_recorded"] = bool(df["proven_optimal"].notna().all())
                targets["budget_every_solve_recorded"] = entry["every_solve_recorded"]
            doc["time_budget"] = entry
            targets["budget_solve_p99_ms<=2.5"] = entry["solve_ms"]["p99"] <= 2.5
        else:
            doc["time_budget"] = {"error": b.stderr.strip().splitlines()[-1:]}
    # 4. the live dashboard
    doc["live"], live_targets = live_section(out, a.repeats)
    targets.update(live_targets)
    doc["targets_met"] = targets
    doc["machine"]["load_average_after"] = os.getloadavg()
    doc["out"] = str(out)
    print(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()
