"""The standard fault campaign: ``pneumpc rig faults --circuit C --out DIR`` (SPEC 13).

Every fault kind of :data:`pneumpc.rig.faults.KINDS` (both directions where
it matters) is injected, one run each, in the virtual rig
(:class:`~pneumpc.rig.server.RigServer` on a free localhost port, in this
process) while the real-time loop (:func:`~pneumpc.rig.runner.run_on_rig`)
runs the circuit's reference experiment over Modbus TCP. A run without
faults is the baseline. Written: ``DIR/faults.json`` (one entry per fault
with ``fault``, ``survived``, ``detected``, ``safe_state_ms``,
``max_abs_error_mm``, ``recovered``, ``data_complete`` and the tracking
figures), ``DIR/faults.md`` and ``DIR/faults.html`` (a readable summary:
which faults degrade tracking and by how much), one run folder per fault.
"""

from __future__ import annotations

import html
import math
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from pneumpc.loop import n_samples
from pneumpc.diagnosis import score_detection
from pneumpc.rig.faults import Fault, observable_from, parse_fault

__all__ = ["run_campaign", "campaign_faults", "REFERENCE"]

#: the fault kinds SPEC 20 asks to be detected within 300 ms and isolated
TARGET_KINDS = ("stuck-open", "stuck-closed", "pump-fail", "leak", "stuck", "drift", "spike", "dropout")
#: the experiment each circuit's campaign runs (PTest5 at Nm = 3 stalls in the rig variant, SSE "#")
REFERENCE = {"DPC": "PTest5-Nm5", "VC": "VTest6"}


def campaign_faults(circuit: str, t0: float, dur: float) -> list[Fault]:
    """The standard list: every kind, both directions where it matters, onset ``t0`` [s
    after the first write], lasting ``dur`` [s]."""
    a, d = f"{t0:g}", f"{dur:g}"
    specs = [
        f"stuck:y:{a}:{d}", f"stuck:pa:{a}:{d}",
        f"spike:y:{a}:0.05:0.005", f"spike:y:{a}:0.05:-0.005",
        f"dropout:pb:{a}:{d}",
        f"drift:y:{a}:{d}:0.004", f"drift:y:{a}:{d}:-0.004",
        f"noise:pa:{a}:{d}:5000",
        f"stuck-open:EV1:{a}:{d}", f"stuck-closed:CV1:{a}:{d}",
        f"leak:rod:{a}:{d}:10",          # SPEC 20: the rod leak x10
        f"pump-fail:A:{a}:{d}",
        f"comms-delay:link:{a}:{d}:30",
        f"comms-loss:link:{a}:0.5",
    ]
    if circuit == "VC":
        specs += [f"stuck:pt:{a}:{d}", f"dropout:pt:{a}:{d}"]
    else:
        specs += [f"pump-fail:B:{a}:{d}", f"stuck-open:CV2:{a}:{d}"]
    return [parse_fault(s, circuit) for s in specs]


def _server_main(circuit: str, experiment: str, spec: str | None, watchdog_s: float,
                 conn: Any) -> None:
    """The virtual rig in its own process (as `pneumpc rig serve`); reports its port, then its
    events when told to stop."""
    from pneumpc.experiments.registry import get_experiment
    from pneumpc.rig.server import RigServer

    cfg = get_experiment(experiment)
    faults = (parse_fault(spec, circuit),) if spec else ()
    srv = RigServer(circuit, cfg.params, cfg.plant, port=0, watchdog_s=watchdog_s, faults=faults,
                    seed=cfg.seed).start()
    conn.send(srv.port)
    conn.recv()
    srv.stop()
    conn.send([(e.kind, e.k, e.wall_s, e.detail) for e in srv.events])


class _ServerProcess:
    """A virtual rig in a separate process, so it never shares the loop's interpreter lock."""

    def __init__(self, circuit: str, experiment: str, fault: Fault | None,
                 watchdog_s: float) -> None:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_server_main, daemon=True,
                                args=(circuit, experiment, fault.spec if fault else None,
                                      watchdog_s, child))
        self.proc.start()
        if not self.conn.poll(120):
            self.proc.kill()
            raise RuntimeError("the virtual rig did not start within 120 s")
        self.port = int(self.conn.recv())
        self.events: list[Any] = []

    def stop(self) -> None:
        from pneumpc.rig.twin import TwinEvent

        try:
            self.conn.send("stop")
            if self.conn.poll(30):
                self.events = [TwinEvent(*e) for e in self.conn.recv()]
        finally:
            self.proc.join(timeout=10)
            if self.proc.is_alive():
                self.proc.kill()


def _entry(fault: Fault | None, run: Any, server: Any, base: dict[str, Any] | None,
           t_track0: float, n_expected: int, Ts: float, error: str, circuit: str) -> dict[str, Any]:
    """One faults.json entry from a finished run."""
    r = run.result if run is not None else None
    e: dict[str, Any] = {"fault": fault.spec if fault else "none", "kind": fault.kind if fault else ""}
    if r is None:
        e.update(survived=False, detected=False, safe_state_ms=None, max_abs_error_mm=None,
                 recovered=False, data_complete=False, error=error)
        return e
    d = r.data
    t = d["t_s"]
    modes = d["mode"]
    err = np.abs(d["yd_m"] - d["y_true_m"]) * 1e3
    finite_cmd = bool(np.all(np.isin(modes, [1, 2, 3, 4, 5])))
    survived = not error and finite_cmd and run.status in ("complete", "incomplete") and (
        run.status == "complete" or "stopped safely" in run.reason)
    e["survived"] = bool(survived)
    e["status"] = run.status
    e["reason"] = run.reason
    loop = run.metrics.get("loop", {})
    e["io_errors"] = loop.get("io_errors", 0)
    e["overruns"] = loop.get("overruns", 0)
    e["rmse_mm"] = run.metrics.get("rmse_mm")
    if fault is not None and base is not None and e["rmse_mm"] is not None and base.get("rmse_mm") is not None:
        e["delta_rmse_mm"] = e["rmse_mm"] - base["rmse_mm"]
    # fault window on the tracking clock (the fault clock starts at the first write)
    if fault is not None:
        a = fault.start_s - t_track0
        b = a + (fault.duration_s if math.isfinite(fault.duration_s) else t[-1] - a + Ts)
    else:
        a, b = 0.0, t[-1] + Ts
    win = (t >= a) & (t < b + 1.0)
    e["max_abs_error_mm"] = float(np.nanmax(err[win])) if np.any(win & np.isfinite(err)) else None
    fb = d["fallback"]
    in_fault = (t >= a) & (t < b + 0.5)
    # detection: the loop's own verdicts (bad or stuck measurement), or for link faults the
    # link errors, overruns and the rig's watchdog (elsewhere an overrun is the machine's)
    link = fault is not None and fault.kind.startswith("comms")

    def counts(r: str) -> bool:
        return bool(r) and (link or (r != "overrun" and not r.startswith("I/O error")))

    reasons = sorted({r.split(":")[0] for r in fb[in_fault] if counts(r)})
    trips = [ev for ev in server.events if ev.kind == "watchdog"] if server is not None else []
    onset = [ev for ev in server.events if ev.kind == "fault-on"] if server is not None else []
    # SPEC 20: the fault detector's alarms (metrics.json "alarms"), scored against the fault
    alarms = run.metrics.get("alarms") or []
    e["alarms"] = alarms
    if fault is not None:
        sc = score_detection(fault.target, alarms, a, b)
    else:
        sc = score_detection("", alarms, math.inf)
    e["detection_ms"] = sc["detection_ms"]
    e["isolated"] = sc["isolated"] if not link else None
    e["action"] = sc["action"]
    e["alarm"] = sc["alarm"]
    e["false_alarms"] = sc["false_alarms"] if fault is not None else len(alarms)
    # when the fault could first show (its component asked to act; D-DG5), and the detector's
    # delay counted from there; detection_ms (SPEC 20) still counts from the onset
    obs = (observable_from(fault, circuit, t, modes, d["pump_on"], d["y_true_m"], a, b,
                           d["pa_Pa"], d["pb_Pa"]) if fault is not None else None)
    e["observable_ms"] = None if obs is None else round(obs * 1e3, 3)
    e["latent"] = bool(fault is not None and not link and obs is None)
    e["detection_after_observable_ms"] = (
        None if obs is None or sc["detection_ms"] is None else round(sc["detection_ms"] - obs * 1e3, 3))
    e["detected"] = sc["detected"] or bool(reasons) or (link and bool(trips))
    e["detected_by"] = ([f"alarm {sc['alarm']}"] if sc["detected"] else []) + reasons + (
        ["watchdog"] if trips and link else [])
    safe_ms = None
    if fault is not None and fault.kind == "comms-loss" and trips and onset:
        # the rig's watchdog switched every output off (or found them off: 0 ms)
        safe_ms = 0.0 if trips[0].detail else (trips[0].wall_s - onset[0].wall_s) * 1e3
    elif fault is not None:
        hit = np.nonzero(in_fault & np.isin(fb, [r for r in set(fb) if counts(r)]))[0]
        if hit.size:
            safe_ms = float(max(t[hit[0]] - a, 0.0) * 1e3)
    e["safe_state_ms"] = safe_ms
    # recovered: over the last second the error is back near the baseline's
    last = t >= t[-1] - 1.0
    if base is not None and fault is not None and base.get("tail_rmse_mm") is not None:
        tail = float(np.sqrt(np.nanmean(err[last] ** 2)))
        e["tail_rmse_mm"] = tail
        e["recovered"] = bool(tail <= 2.0 * base["tail_rmse_mm"] + 1.0)
    else:
        e["tail_rmse_mm"] = float(np.sqrt(np.nanmean(err[last] ** 2)))
        e["recovered"] = True
    e["data_complete"] = bool(t.size == n_expected and np.all(np.isfinite(t))
                              and (run.dir / "timeseries.parquet").exists()
                              and (run.dir / "metrics.json").exists())
    e["samples"] = int(t.size)
    return e


def run_campaign(circuit: str, out_dir: str | Path, *, duration_s: float = 4.0,
                 watchdog_s: float = 0.1, faults: list[Fault] | None = None,
                 echo: Callable[[str], None] = print) -> dict[str, Any]:
    """Run the campaign (see the module docstring); returns the faults.json content."""
    from pneumpc.runs.records import check_writable
    from pneumpc.experiments.registry import get_experiment
    from pneumpc.runs.runner import write_json
    from pneumpc.rig.io import ModbusIO
    from pneumpc.rig.runner import run_on_rig

    out = check_writable(out_dir)
    cfg = get_experiment(REFERENCE[circuit])
    Ts = float(cfg.params.timing.Ts)
    t_track0 = 6.4 if circuit == "VC" else 0.0      # fault clock: the VC pre-charge comes first
    faults = faults if faults is not None else campaign_faults(circuit, t_track0 + 1.0, 1.5)
    n_expected = n_samples(duration_s, Ts)
    entries: list[dict[str, Any]] = []
    base: dict[str, Any] | None = None
    t_begin = time.time()
    for fault in [None, *faults]:
        name = "baseline" if fault is None else fault.spec.replace(":", "_")
        srv = _ServerProcess(circuit, cfg.name, fault, watchdog_s)
        run, error = None, ""
        try:
            io = ModbusIO("127.0.0.1", srv.port, circuit, Ts)
            run = run_on_rig(cfg, io, out / name, duration_s=duration_s, force=True,
                             figures=False, faults=() if fault is None else (fault,))
        except Exception as exc:  # noqa: BLE001 - a crash is what the campaign looks for
            error = f"{type(exc).__name__}: {exc}"
        finally:
            srv.stop()
        # the pre-charge's end on the fault clock (VC): its measured length
        if run is not None and circuit == "VC":
            t_track0_run = float(run.result.init_time_s)
        else:
            t_track0_run = 0.0
        e = _entry(fault, run, srv, base, t_track0_run, n_expected, Ts, error, circuit)
        if fault is None:
            base = e
        else:
            entries.append(e)
        echo(f"{e['fault']:<32} survived={e['survived']!s:<5} detected={e['detected']!s:<5} "
             f"alarm={e.get('alarm') or '-'} after {_f(e.get('detection_ms'), '.0f')} ms "
             f"isolated={e.get('isolated')!s:<5} max|e|={_f(e['max_abs_error_mm'])} mm  "
             f"rmse={_f(e.get('rmse_mm'))} mm")
    doc = {
        "circuit": circuit, "experiment": cfg.name, "duration_s": duration_s,
        "watchdog_ms": watchdog_s * 1e3, "io": "modbus (virtual rig on 127.0.0.1)",
        "baseline": base, "faults": entries, "wall_time_s": time.time() - t_begin,
        "kinds": sorted({e["kind"] for e in entries}),
    }
    write_json(out / "faults.json", doc)
    md = _summary_md(doc)
    (out / "faults.md").write_text(md)
    (out / "faults.html").write_text(_summary_html(doc))
    return doc


def _f(v: Any, spec: str = ".2f") -> str:
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def _rows(doc: dict[str, Any]) -> list[list[str]]:
    rows = []
    for e in doc["faults"]:
        iso = e.get("isolated")
        rows.append([e["fault"], "yes" if e["survived"] else "NO", "yes" if e["detected"] else "no",
                     ", ".join(e.get("detected_by", [])) or "—", _f(e.get("detection_ms"), ".0f"),
                     "latent" if e.get("latent") else _f(e.get("observable_ms"), ".0f"),
                     "—" if iso is None else ("yes" if iso else "NO"), e.get("action") or "—",
                     _f(e["safe_state_ms"], ".0f"),
                     _f(e["max_abs_error_mm"]), _f(e.get("rmse_mm")), _f(e.get("delta_rmse_mm"), "+.2f"),
                     "yes" if e["recovered"] else "no", "yes" if e["data_complete"] else "NO"])
    return rows


_HEAD = ["fault", "survived", "detected", "by", "detection [ms]", "observable from [ms]", "isolated",
         "action",
         "safe state [ms]", "max abs error [mm]",
         "RMSE [mm]", "ΔRMSE [mm]", "recovered", "data complete"]


def _verdict(doc: dict[str, Any]) -> list[str]:
    base = doc["baseline"] or {}
    out = [f"Baseline (no fault): RMSE {_f(base.get('rmse_mm'))} mm over {doc['duration_s']:g} s."]
    worse = [e for e in doc["faults"] if (e.get("delta_rmse_mm") or 0) > 0.5]
    worse.sort(key=lambda e: -(e.get("delta_rmse_mm") or 0))
    if worse:
        out.append("Faults that degrade tracking (RMSE more than 0.5 mm above the baseline): "
                   + "; ".join(f"{e['fault']} (+{e['delta_rmse_mm']:.2f} mm)" for e in worse) + ".")
    mild = [e["fault"] for e in doc["faults"] if e not in worse]
    if mild:
        out.append("Within 0.5 mm of the baseline: " + ", ".join(mild) + ".")
    # SPEC 20's targets: actuator and sensor faults detected within 300 ms and isolated
    tgt = [e for e in doc["faults"] if e["kind"] in TARGET_KINDS]
    ok = [e for e in tgt if e.get("isolated") and e.get("detection_ms") is not None
          and e["detection_ms"] <= 300.0]
    out.append(f"Fault detection (SPEC 20): {len(ok)} of {len(tgt)} actuator and sensor faults "
               f"detected within 300 ms of their onset and isolated"
               + (f"; not: {', '.join(e['fault'] for e in tgt if e not in ok)}." if len(ok) < len(tgt)
                  else ".")
               + f" Alarms on the baseline run: {len(base.get('alarms') or [])}.")
    # the same, counted from when each fault could first show (its component asked to act)
    late = [e for e in tgt if e not in ok and e.get("isolated") and e.get("detection_after_observable_ms")
            is not None and e["detection_after_observable_ms"] <= 300.0]
    latent = [e["fault"] for e in tgt if e.get("latent")]
    if late or latent:
        out.append("Counted from when the fault could first show instead (its valve or pump asked "
                   "to act, the carriage moving): "
                   + (f"{len(late)} more within 300 ms and isolated ({', '.join(e['fault'] for e in late)})"
                      if late else "no more within 300 ms")
                   + (f"; latent throughout its window (nothing asked its component to act): "
                      f"{', '.join(latent)}" if latent else "") + ".")
    bad = [e["fault"] for e in doc["faults"] if not (e["survived"] and e["data_complete"])]
    out.append("Every fault survived with complete data." if not bad else
               "NOT survived or incomplete: " + ", ".join(bad) + ".")
    return out


def _summary_md(doc: dict[str, Any]) -> str:
    lines = [f"# Fault campaign: {doc['circuit']} ({doc['experiment']})", "",
             f"Virtual rig over Modbus TCP on 127.0.0.1, watchdog {doc['watchdog_ms']:g} ms, "
             f"{doc['duration_s']:g} s of tracking per run (SPEC 13).", ""]
    lines += _verdict(doc) + [""]
    lines.append("| " + " | ".join(_HEAD) + " |")
    lines.append("|" + "---|" * len(_HEAD))
    lines += ["| " + " | ".join(r) + " |" for r in _rows(doc)]
    lines += ["", "max abs error: |yd - y_true| during the fault and 1 s after; safe state: time "
              "from the fault's onset to the first fallback sample (comms-loss: to the rig's "
              "watchdog switching every output off); observable from: the first sample after the "
              "onset at which the fault could show in a residual (its valve or pump asked to act, "
              "the carriage moving; latent: at none)."]
    return "\n".join(lines) + "\n"


def _summary_html(doc: dict[str, Any]) -> str:
    esc = html.escape
    head = "".join(f"<th>{esc(h)}</th>" for h in _HEAD)
    body = "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>" for r in _rows(doc))
    verdict = "".join(f"<p>{esc(v)}</p>" for v in _verdict(doc))
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>Fault campaign "
            f"{esc(doc['circuit'])}</title><style>body{{font-family:sans-serif;margin:2em}}"
            f"table{{border-collapse:collapse}}td,th{{border:1px solid #999;padding:3px 8px}}"
            f"</style></head><body><h1>Fault campaign: {esc(doc['circuit'])} "
            f"({esc(doc['experiment'])})</h1>{verdict}<table><tr>{head}</tr>{body}</table>"
            f"</body></html>\n")
