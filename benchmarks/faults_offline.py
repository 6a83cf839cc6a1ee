"""The fault campaign's detection figures on the in-process twin, back to back (SPEC 20).

    .venv/bin/python benchmarks/faults_offline.py --circuit DPC [--extra-delay 1] [--thresholds FILE]

Runs the circuit's reference experiment (PTest5-Nm5 / VTest6) for 4 s of
tracking once without a fault and once per fault of the standard campaign
(:func:`pneumpc.rig.campaign.campaign_faults`, comms faults left out: they
need a link), on :class:`pneumpc.rig.twin.TwinRig` stepped as ``rig run --io
sim`` steps it, with the fault detector live in the loop (its reactions
act). ``--extra-delay N`` adds N samples to the twin's output delay (a
Modbus link adds one, issue 19). No clock, no Modbus: the figures do not
depend on the machine's load, so they can be measured on a shared machine;
``pneumpc rig faults`` is the real-time campaign over Modbus TCP.

Prints one JSON document: per fault the first alarm after the onset, the
detection time [ms], whether it names the target, the action, and the
alarms before the onset (false alarms); when the fault could first show
(``observable_ms``: its valve or pump asked to act, the carriage moving;
``latent``: never in its window) and the detection time counted from there;
and the baseline's alarms.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--circuit", default="DPC", choices=["DPC", "VC"])
    ap.add_argument("--extra-delay", type=int, default=0)
    ap.add_argument("--thresholds", default=None)
    ap.add_argument("--duration", type=float, default=4.0)
    ap.add_argument("--only", default="", help="comma-separated KIND:TARGET of the campaign's faults "
                    "to run (default: all), e.g. stuck:y,stuck-open:EV1")
    args = ap.parse_args()

    from pneumpc.diagnosis import FaultDetector, load_thresholds, score_detection
    from pneumpc.experiments.build import make_parts
    from pneumpc.experiments.registry import get_experiment
    from pneumpc.loop import ControlLoop, n_samples
    from pneumpc.rig.campaign import REFERENCE, TARGET_KINDS, campaign_faults
    from pneumpc.rig.faults import observable_from
    from pneumpc.rig.twin import TwinRig

    c = args.circuit
    cfg = get_experiment(REFERENCE[c])
    Ts = float(cfg.params.timing.Ts)
    t0 = 7.4 if c == "VC" else 1.0          # fault clock: from the first write (VC: pre-charge first)
    faults = [f for f in campaign_faults(c, t0, 1.5) if not f.kind.startswith("comms")]
    if args.only:
        keep = {x.strip() for x in args.only.split(",") if x.strip()}
        faults = [f for f in faults if f"{f.kind}:{f.target}" in keep]
    th = load_thresholds(c, args.thresholds)
    _, ctrl, sup, sp = make_parts(cfg)
    n_steps = n_samples(args.duration, Ts)
    rows = []
    t_begin = time.time()
    for f in [None, *faults]:
        tw = TwinRig(c, cfg.params, cfg.plant, faults=() if f is None else (f,), seed=cfg.seed,
                     delay_samples=int(cfg.params.timing.d_hw) + args.extra_delay)
        det = FaultDetector(c, cfg.params, th)      # timing.delay, as calibrated (D-DG9)
        loop = ControlLoop(ctrl, sp, n_steps=n_steps, Ts=Ts, circuit=c, supervisor=sup,
                           diagnosis=det)
        loop.warmup()
        tw.reset()
        loop.start()
        pending, pre, err = None, 0, []
        track: dict[str, list] = {"t": [], "mode": [], "pump": [], "y": [], "pa": [], "pb": []}
        while not loop.done:
            if pending is not None:
                tw.write(pending)
            m = tw.tick()
            cmd = loop.decide(m)
            pending = cmd.outputs
            if cmd.phase == "track":
                y_true = tw.truth()["y"]
                err.append(abs(cmd.yd - y_true))
                for key, v in (("t", cmd.k * Ts), ("mode", cmd.mode), ("pump", cmd.pump_on), ("y", y_true),
                               ("pa", m.pa), ("pb", m.pb)):
                    track[key].append(v)
            else:
                pre += 1
        alarms = det.alarm_dicts
        if f is None:
            rows.append({"fault": "none", "alarms": alarms})
            continue
        onset = f.start_s - pre * Ts          # on the tracking clock
        sc = score_detection(f.target, alarms, onset, onset + f.duration_s)
        # when it could first show (its component asked to act, the carriage moving; D-DG5)
        obs = observable_from(f, c, np.array(track["t"]), np.array(track["mode"]), np.array(track["pump"]),
                              np.array(track["y"]), onset, onset + f.duration_s, np.array(track["pa"]),
                              np.array(track["pb"]), cfg.params.gas.P_atm)
        after = None if obs is None or sc["detection_ms"] is None else sc["detection_ms"] - obs * 1e3
        rows.append({"fault": f.spec, "kind": f.kind, "target": f.target, **sc,
                     "observable_ms": None if obs is None else obs * 1e3, "latent": obs is None,
                     "detection_after_observable_ms": after,
                     "within_300ms_of_observable_and_isolated": bool(sc["isolated"] and after is not None
                                                                     and after <= 300.0),
                     "target_kind": f.kind in TARGET_KINDS,
                     "within_300ms_and_isolated": bool(sc["isolated"] and sc["detection_ms"] is not None
                                                       and sc["detection_ms"] <= 300.0),
                     "max_abs_error_mm": float(np.max(err) * 1e3), "alarms": alarms})
    tgt = [r for r in rows[1:] if r["target_kind"]]
    doc = {"circuit": c, "experiment": cfg.name, "extra_delay_samples": args.extra_delay,
           "only": args.only or "all",
           "thresholds": th.source, "baseline_alarms": rows[0]["alarms"],
           "target_faults": len(tgt), "target_met": sum(r["within_300ms_and_isolated"] for r in tgt),
           "met_from_observable": sum(r["within_300ms_of_observable_and_isolated"] for r in tgt),
           "latent": [r["fault"] for r in tgt if r["latent"]],
           "faults": rows[1:], "wall_time_s": time.time() - t_begin}
    print(json.dumps(doc, indent=1, default=lambda o: None if isinstance(o, float) and math.isnan(o) else str(o)))


if __name__ == "__main__":
    main()
