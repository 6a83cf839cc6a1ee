"""The fault detector's fault-free runs: calibration and the no-alarm check (SPEC 20).

``pneumpc rig calibrate-detector --circuit C`` simulates the fault-free
runs of :func:`fault_free_configs` -- the published tests of the circuit
(SPEC 6.2, 6.3) with three measurement-noise seeds, the campaign's
reference experiment, and the payload runs at 0.5-2x the nominal mass (SPEC 14, D-K9) -- and
writes the thresholds of :mod:`pneumpc.diagnosis.thresholds` from them. Re-run
it whenever the twin's default reading changes (new plant keys, a
recalibration): the thresholds follow the plant they were set on.

:func:`alarms_on` replays the detector over a run's time series (the
detector is a function of the recorded readings and commands, so a replay
equals the live detector on a run where it took no degrade or safe
reaction).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, Callable, Iterable

from pneumpc.diagnosis import Thresholds, calibrate, replay_alarms
from pneumpc.diagnosis.thresholds import THRESHOLDS_FILE

__all__ = ["fault_free_configs", "calibrate_detector", "alarms_on", "write_thresholds",
           "PACKAGED_THRESHOLDS", "SEEDS"]

SEEDS = (0, 1, 2)
#: the packaged thresholds file (the one the detector loads by default)
PACKAGED_THRESHOLDS = Path(__file__).resolve().parents[1] / "diagnosis" / THRESHOLDS_FILE


def fault_free_configs(circuit: str, *, seeds: Iterable[int] = SEEDS, long: bool = True,
                       payload: bool = True) -> list[Any]:
    """The fault-free experiments of ``circuit``: published tests x seeds (with the long test if
    ``long``), the fault campaign's reference experiment x seeds, and the payload runs."""
    from pneumpc.report.comparison import payload_configs
    from pneumpc.experiments.registry import get_experiment
    from pneumpc.rig.campaign import REFERENCE

    p = "P" if circuit == "DPC" else "V"
    names = [f"{p}Test{i}" for i in range(1, 7)] + ([f"{circuit}-long"] if long else [])
    if REFERENCE[circuit] not in names:
        names.append(REFERENCE[circuit])
    out = []
    for n in names:
        base = get_experiment(n)
        for s in seeds:
            out.append(dataclasses.replace(base, seed=int(s), name=f"{base.name}_seed{s}"))
    if payload:
        out += [c for c in payload_configs() if c.circuit == circuit]
    return out


def _series(cfg: Any) -> dict[str, Any]:
    from pneumpc.runs.runner import simulate_experiment

    res = simulate_experiment(cfg)
    return {k: res.data[k] for k in ("t_s", "y_m", "pa_Pa", "pb_Pa", "pt_Pa", "n_a_rpm",
                                     "n_b_rpm", "mode", "pump_on")}


def alarms_on(cfg: Any, series: dict[str, Any] | None = None,
              thresholds: Thresholds | None = None) -> list[dict[str, Any]]:
    """The detector's alarms on experiment ``cfg`` (simulated now unless ``series`` is given)."""
    s = series if series is not None else _series(cfg)
    return [a.to_dict() for a in replay_alarms(cfg.circuit, s, params=cfg.params,
                                               thresholds=thresholds)]


def calibrate_detector(circuit: str, *, seeds: Iterable[int] = SEEDS, long: bool = True,
                       payload: bool = True,
                       echo: Callable[[str], None] = print) -> tuple[Thresholds, list[Any], list]:
    """Simulate the fault-free runs and set the thresholds from them.

    Returns ``(thresholds, configs, series)``.
    """
    cfgs = fault_free_configs(circuit, seeds=seeds, long=long, payload=payload)
    series = []
    for i, c in enumerate(cfgs):
        echo(f"[{i + 1}/{len(cfgs)}] {c.name}")
        series.append(_series(c))
    params = cfgs[0].params
    src = (f"pneumpc rig calibrate-detector --circuit {circuit}: {len(cfgs)} fault-free runs "
           f"({', '.join(sorted({c.name.split('_seed')[0] for c in cfgs}))}; seeds "
           f"{', '.join(str(s) for s in seeds)})")
    th = calibrate(circuit, series, params=params, source=src)
    # the check the thresholds were built to pass: no alarm on any calibration run
    hits = {c.name: a for c, sr in zip(cfgs, series) if (a := alarms_on(c, sr, th))}
    th = dataclasses.replace(th, extra={"runs_with_alarms": sorted(hits)})
    return th, cfgs, series


def write_thresholds(th: Thresholds, path: str | Path = PACKAGED_THRESHOLDS) -> Path:
    """Write (or replace) ``th``'s circuit block in the thresholds file ``path``."""
    path = Path(path)
    doc = json.loads(path.read_text()) if path.exists() else {}
    doc[th.circuit] = th.to_dict()
    path.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    return path
