"""``pneumpc study calibrate``: fit the twin to the published short tests (SPEC 16).

A calibration file names the levers (configuration keys, SPEC 16.1) with
their plausible ranges, the tests and the noise seeds::

    tests = "short"                       # the twelve published short tests (default)
    seeds = [0, 1, 2]                     # every trial runs every test on each seed
    sampler_seed = 1
    [set]                                 # fixed keys of every run
    "controller.pump_model" = "lag"
    [search]                              # the levers
    "plant.motor_time_scale" = [1.0, 3.0]         # two floats: a continuous range
    "plant.valve_extra_delay" = [0, 1]            # two integers: an integer range
    "controller.friction_rule" = ["literal", "breakaway"]   # strings: a choice

**The score** (:func:`score_trial`). For every test and every published
column the twin's value is the median over the seeds; the 72 cells of SPEC
16.3 (:func:`pneumpc.experiments.fidelity.score_cells`) are then in band or
not. The objective Optuna minimises is the sum over the cells of their
distance outside the band (0 in band; 1 = one band half-width of log ratio,
or one tolerance of the start time; each capped at 1), so a trial that
brings a cell nearer its band is rewarded before the cell enters it. A
trial in which any run stalls (a move never made) or fails is disqualified:
each such run adds :data:`STALL_LOSS`, more than all cells together, so a
calibration may not buy cells with a stall. So is a trial that breaks the
component fact the pump models were fitted to (the VC tank pre-charge of
SPEC 2.6: 6.43 s and 412.73 J, within 5 %; :data:`PRECHARGE_FACT`), so the
pump levers stay where the source's own measurement puts them.
The long tests are not in the objective: they are the validation (SPEC
16.2).

**Execution.** Trials run one after the other (Optuna's TPE sampler, seeded);
the runs of a trial (tests x seeds) go to the Dask workers of the study
engine, in run folders ``DIR/runs/<fingerprint>/`` as in ``study run``, so
a calibration that is stopped resumes without simulating any run again and
its Optuna journal (``optuna-journal.log``) continues the search.

**Ablation** (:func:`ablate`): with the best trial's keys, each lever in turn
is put back to its base value and the loss and cells are scored again: the
table of which levers mattered (docs/fidelity.md).

Outputs: ``trials.parquet`` (trial, state, the keys, ``loss``, ``cells``,
``stalled``), ``best.toml`` (the best trial's keys, loadable with
``--config``), ``ablation.csv``, ``motor.csv`` (stage 1), ``study.json`` (the identity, the
motor stage's choice, the best trial, wall time).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import pandas as pd

from pneumpc.data import short_tests
from pneumpc.errors import PneumpcConfigError
from pneumpc.experiments.config import apply_overrides, get_key, read_toml
from pneumpc.experiments.fidelity import SHORT_TESTS, median_metrics, score_cells, twin_value
from pneumpc.experiments.registry import get_experiment
from pneumpc.runs.records import read_run
from pneumpc.studies.engine import (
    RUNS, STUDY_JSON, RunTask, dask_client, execute, prepare_study_dir, warm_numba, write_table,
)

__all__ = ["CalibrationSpec", "load_calibration", "score_trial", "TrialScore", "calibrate",
           "ablate", "STALL_LOSS"]

#: SPEC 2.6 component fact the twin must keep while it is calibrated: charging the VC tank from
#: atmosphere to 200 kPa took 6.43 s and 412.73 J of pump energy (within 5 %); every VC run's
#: pre-charge is checked against it
PRECHARGE_FACT = {"init_time_s": 6.43, "init_energy_J": 412.73}
PRECHARGE_TOL = 0.05
#: loss added per stalled or failed run: a trial with one is disqualified (it can never beat a
#: trial without, whose loss is at most the number of cells), graded so the sampler learns
STALL_LOSS = 100.0
JOURNAL = "optuna-journal.log"
STUDY_NAME = "pneumpc-calibrate"


@dataclass(frozen=True)
class CalibrationSpec:
    """A parsed calibration file (see the module docstring)."""

    tests: tuple[str, ...]
    seeds: tuple[int, ...]
    fixed: Mapping[str, Any]
    search: Mapping[str, tuple[Any, ...]]
    sampler_seed: int = 1
    source: str = ""
    #: points enqueued as the first trials (after ``baseline``), e.g. a screening's best
    start: tuple[Mapping[str, Any], ...] = ()
    #: stage 1 (optional): key -> grid values of the motor stage, scored on the source's
    #: motor-fit table (SPEC 16.5); its best point is fixed for the search
    motor: Mapping[str, tuple[Any, ...]] = field(default_factory=dict)

    def kind(self, key: str) -> str:
        """``"float"``, ``"int"`` or ``"choice"`` for a search key."""
        v = self.search[key]
        if all(isinstance(x, str) for x in v):
            return "choice"
        if len(v) == 2 and all(isinstance(x, int) and not isinstance(x, bool) for x in v):
            return "int"
        return "float"

    def identity(self) -> dict[str, Any]:
        return {"kind": "calibrate", "tests": list(self.tests), "seeds": list(self.seeds),
                "fixed": {k: _plain(v) for k, v in self.fixed.items()},
                "search": {k: [_plain(x) for x in v] for k, v in self.search.items()},
                "sampler_seed": self.sampler_seed, "start": [dict(p) for p in self.start],
                "motor": {k: list(v) for k, v in self.motor.items()}}


def _plain(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


def load_calibration(path: str | Path) -> CalibrationSpec:
    """Read and check a calibration file; every key is tried on every test's configuration.

    Raises
    ------
    PneumpcConfigError
        Unknown or misspelt keys, bad ranges, an unknown test, no seeds.
    """
    data = read_toml(path, "calibration file")
    allowed = {"tests", "seeds", "sampler_seed", "set", "search", "start", "motor"}
    bad = sorted(set(data) - allowed)
    if bad:
        raise PneumpcConfigError(f"{path}: unknown entr{'y' if len(bad) == 1 else 'ies'} "
                                 f"{', '.join(bad)}; a calibration file has {', '.join(sorted(allowed))}")
    tests = data.get("tests", "short")
    if tests == "short":
        tests = list(SHORT_TESTS)
    if not isinstance(tests, list) or not tests or not all(isinstance(t, str) for t in tests):
        raise PneumpcConfigError(f"{path}: tests = {tests!r} must be \"short\" or a list of test names")
    known = {r["test"].lower(): r["test"] for r in short_tests()}
    names = []
    for t in tests:
        if t.lower() not in known:
            raise PneumpcConfigError(f"{path}: test {t!r} has no published numbers; use the short "
                                     f"tests {', '.join(known.values())}")
        names.append(known[t.lower()])
    seeds = data.get("seeds", [0, 1, 2])
    if (not isinstance(seeds, list) or not seeds
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)):
        raise PneumpcConfigError(f"{path}: seeds = {seeds!r} must be a non-empty list of integers >= 0")
    fixed = dict(data.get("set", {}))
    search_raw = data.get("search", {})
    if not isinstance(search_raw, dict) or not search_raw:
        raise PneumpcConfigError(f"{path}: [search] must name at least one key = [low, high] or a "
                                 "list of choices")
    search: dict[str, tuple[Any, ...]] = {}
    for key, v in search_raw.items():
        if not isinstance(v, list) or len(v) < 2:
            raise PneumpcConfigError(f"{path}: [search] {key} = {v!r}; give [low, high] or a list "
                                     "of at least two choices")
        if not all(isinstance(x, str) for x in v):
            if len(v) != 2 or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                      for x in v):
                raise PneumpcConfigError(f"{path}: [search] {key} = {v!r}; a numeric range is "
                                         "[low, high]")
            if v[0] >= v[1]:
                raise PneumpcConfigError(f"{path}: [search] {key} = {v!r}: low must be below high")
        search[key] = tuple(v)
    seed = data.get("sampler_seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise PneumpcConfigError(f"{path}: sampler_seed = {seed!r} must be an integer")
    start = data.get("start", [])
    if not isinstance(start, list) or not all(isinstance(p, dict) for p in start):
        raise PneumpcConfigError(f"{path}: start must be [[start]] tables of search keys")
    for p in start:
        extra = sorted(set(p) - set(search))
        if extra:
            raise PneumpcConfigError(f"{path}: [[start]] names {', '.join(extra)}, which [search] "
                                     "does not")
    motor = data.get("motor", {})
    if not isinstance(motor, dict) or not all(isinstance(v, list) and v for v in motor.values()):
        raise PneumpcConfigError(f"{path}: [motor] must give each key a non-empty list of values")
    both = sorted(set(motor) & set(search))
    if both:
        raise PneumpcConfigError(f"{path}: {', '.join(both)} is in both [motor] and [search]; the "
                                 "motor stage fixes its keys before the search")
    spec = CalibrationSpec(tuple(names), tuple(seeds), fixed, search, seed, str(path),
                           tuple(dict(p) for p in start),
                           {k: tuple(v) for k, v in motor.items()})
    # every key and both ends of every range must be accepted by every test (clear errors now)
    for name in spec.tests:
        base = apply_overrides(get_experiment(name), fixed)
        for key, v in list(search.items()) + list(spec.motor.items()):
            for x in v:
                apply_overrides(base, {key: x})
    return spec


# --------------------------------------------------------------------------- scoring
@dataclass
class TrialScore:
    """The score of one set of runs (a trial).

    Attributes
    ----------
    loss : float
        Sum over the cells of the distance outside the band (each <= 1), plus
        :data:`STALL_LOSS` for each run that stalled or failed (disqualified).
    cells : int
        Cells in band (of ``n_cells``), on the per-cell median over the seeds.
    n_cells : int
    stalled : list of str
        ``"TEST/seed"`` of every stalled or failed run, and ``"TEST/seed: pre-charge"``
        of every VC run whose tank pre-charge breaks :data:`PRECHARGE_FACT`.
    values : dict
        ``test -> column -> [value per seed]`` for every published column.
    cell_table : list
        The :class:`~pneumpc.experiments.fidelity.Cell` of every scored cell.
    """

    loss: float
    cells: int
    n_cells: int
    stalled: list[str]
    values: dict[str, dict[str, list[float | None]]] = field(default_factory=dict)
    cell_table: list[Any] = field(default_factory=list)


def score_trial(metrics: Mapping[str, Sequence[Mapping[str, Any]]]) -> TrialScore:
    """Score runs against the published short tests (SPEC 16.2, 16.3).

    Parameters
    ----------
    metrics : mapping
        Test name -> its metrics.json dicts, one per seed.
    """
    published = {r["test"]: r for r in short_tests()}
    stalled: list[str] = []
    values: dict[str, dict[str, list[float | None]]] = {}
    cells = []
    for name, runs in metrics.items():
        row = published[name]
        for s, m in enumerate(runs):
            if m.get("status", "complete") != "complete" or m.get("stalled"):
                stalled.append(f"{name}/{s}")
            elif row["circuit"] == "VC" and not _precharge_ok(m):
                stalled.append(f"{name}/{s}: pre-charge")
        cols = [c for c in row if c.endswith(("_mm", "_J", "_s")) and c not in ("weights",)]
        values[name] = {c: [twin_value(m, c) for m in runs] for c in cols}
        cells += score_cells(name, median_metrics(runs), row)
    inb = sum(c.in_band for c in cells)
    loss = sum(min(1.0, c.distance) for c in cells) + STALL_LOSS * len(stalled)
    return TrialScore(loss, inb, len(cells), stalled, values, cells)


def _precharge_ok(m: Mapping[str, Any]) -> bool:
    for key, ref in PRECHARGE_FACT.items():
        v = m.get(key)
        if not isinstance(v, (int, float)) or not abs(v / ref - 1.0) <= PRECHARGE_TOL:
            return False
    return True


# --------------------------------------------------------------------------- running
def _configs(spec: CalibrationSpec, keys: Mapping[str, Any]) -> list[tuple[str, int, Any]]:
    out = []
    for name in spec.tests:
        base = apply_overrides(get_experiment(name), {**spec.fixed, **keys})
        for s in spec.seeds:
            out.append((name, s, apply_overrides(base, {"seed": s})))
    return out


def run_configs(client: Any, out: Path, spec: CalibrationSpec, keys: Mapping[str, Any]
                ) -> dict[str, list[dict[str, Any]]]:
    """Run (or read back) every test x seed of ``keys``; test -> metrics per seed."""
    from pneumpc.experiments.fingerprint import config_fingerprint

    cfgs = _configs(spec, keys)
    found: dict[int, dict[str, Any]] = {}
    tasks, where = [], []
    for i, (_, _, cfg) in enumerate(cfgs):
        fp = config_fingerprint(cfg)
        run_dir = out / RUNS / fp
        m = read_run(run_dir, fp)
        if m is not None and m.get("status") == "complete":
            found[i] = m
        else:
            tasks.append(RunTask(cfg, str(run_dir)))
            where.append((i, run_dir, fp))
    if tasks:
        execute(client, tasks, lambda j, row: None)
        for i, run_dir, fp in where:
            found[i] = read_run(run_dir, fp) or {"status": "failed", "reason": "no metrics.json"}
    res: dict[str, list[dict[str, Any]]] = {n: [] for n in spec.tests}
    for i, (name, _, _) in enumerate(cfgs):
        res[name].append(found[i])
    return res


#: SPEC 16.5: the source's fit percentages of the printed motor ARX on the measured speeds of
#: closed-loop PTest3/5/6, k = 1, 6, 9 steps ahead [%]
MOTOR_FIT_TABLE: Mapping[tuple[str, str], tuple[float, float, float]] = {
    ("A", "PTest3"): (95.98, 70.52, 59.31), ("A", "PTest5"): (96.17, 72.39, 60.62),
    ("A", "PTest6"): (96.16, 70.54, 59.86), ("B", "PTest3"): (95.84, 69.25, 56.68),
    ("B", "PTest5"): (97.04, 79.57, 57.22), ("B", "PTest6"): (97.09, 79.72, 72.89),
}
MOTOR_FIT_STEPS = (1, 6, 9)


def motor_fit(df: pd.DataFrame, circuit_params: Any) -> dict[str, tuple[float, float, float]]:
    """Fit percentages of the printed motor ARX on a run's logged speeds (SPEC 8, 16.5).

    The ARX is fed with the logged speed setpoint (4300 RPM while the commanded mode
    runs the pump: M2 pump A, M3 pump B), as the source identified it, and scored
    k = 1, 6, 9 steps ahead on the logged (measured) speeds.

    Parameters
    ----------
    df : DataFrame
        A DPC run's time series (``mode``, ``n_a_rpm``, ``n_b_rpm``).
    circuit_params : SystemParams
        The parameters whose printed ARX and speed setpoints are scored.

    Returns
    -------
    dict
        ``"A"`` / ``"B"`` -> (FP1, FP6, FP9) [%].
    """
    from pneumpc.ident.arx import fit_percentage, k_step_predict

    mode = df["mode"].to_numpy()
    out = {}
    for pump, col, m in (("A", "n_a_rpm", 2), ("B", "n_b_rpm", 3)):
        pp = getattr(circuit_params.pumps, pump)
        y = df[col].to_numpy(float)
        u = (mode == m) * float(pp.speed_setpoint_rpm)
        out[pump] = tuple(fit_percentage(y, k_step_predict(y, u, pp.arx, k))
                          for k in MOTOR_FIT_STEPS)
    return out


def motor_stage(client: Any, out: Path, spec: CalibrationSpec, base: Mapping[str, Any]
                ) -> pd.DataFrame:
    """Stage 1: every point of the ``[motor]`` grid, scored on the source's motor-fit table.

    Each point runs PTest3, PTest5 and PTest6 (seed of ``spec.seeds[0]``) with ``base``
    and the point's keys; the score is the mean absolute difference of the 18 fit
    percentages from :data:`MOTOR_FIT_TABLE`. Rows sorted best first.
    """
    import itertools

    from pneumpc.experiments.fingerprint import config_fingerprint

    keys = list(spec.motor)
    rows = []
    for vals in itertools.product(*(spec.motor[k] for k in keys)):
        point = dict(zip(keys, vals))
        tasks, dirs = [], []
        for name in ("PTest3", "PTest5", "PTest6"):
            cfg = apply_overrides(get_experiment(name),
                                  {**spec.fixed, **base, **point, "seed": spec.seeds[0]})
            fp = config_fingerprint(cfg)
            run_dir = out / RUNS / fp
            if read_run(run_dir, fp) is None or not (run_dir / "timeseries.parquet").exists():
                tasks.append(RunTask(cfg, str(run_dir), timeseries=True))
            dirs.append((name, cfg, run_dir))
        if tasks:
            execute(client, tasks, lambda j, row: None)
        err, row = [], dict(point)
        for name, cfg, run_dir in dirs:
            try:
                fit = motor_fit(pd.read_parquet(run_dir / "timeseries.parquet"), cfg.params)
            except (OSError, ValueError, KeyError):
                fit = {"A": (math.nan,) * 3, "B": (math.nan,) * 3}
            for pump in ("A", "B"):
                for k, v, ref in zip(MOTOR_FIT_STEPS, fit[pump], MOTOR_FIT_TABLE[(pump, name)]):
                    row[f"fp{k}_{pump}_{name}"] = v
                    err.append(abs(v - ref))
        row["mean_abs_dfp"] = float(sum(err) / len(err)) if all(map(math.isfinite, err)) else math.inf
        rows.append(row)
    return pd.DataFrame(rows).sort_values("mean_abs_dfp", kind="stable").reset_index(drop=True)


def _optuna() -> Any:
    from pneumpc.studies.tune import _optuna as load

    return load()


def _suggest(trial: Any, spec: CalibrationSpec) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, v in spec.search.items():
        kind = spec.kind(key)
        if kind == "choice":
            out[key] = trial.suggest_categorical(key, list(v))
        elif kind == "int":
            out[key] = trial.suggest_int(key, int(v[0]), int(v[1]))
        else:
            out[key] = trial.suggest_float(key, float(v[0]), float(v[1]))
    return out


def _py(v: Any) -> Any:
    """A numpy scalar as the Python number a configuration key expects."""
    if hasattr(v, "item"):
        v = v.item()
    return v


def _toml_value(v: Any) -> str:
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v)


def write_best_toml(path: Path, keys: Mapping[str, Any], header: str) -> None:
    """A config file (``--config``) setting ``keys``, grouped by section."""
    sections: dict[str, dict[str, Any]] = {}
    top: dict[str, Any] = {}
    for k, v in sorted(keys.items()):
        if "." in k:
            sec, leaf = k.rsplit(".", 1)
            sections.setdefault(sec, {})[leaf] = v
        else:
            top[k] = v
    lines = [f"# {ln}" for ln in header.splitlines()] + [""]
    lines += [f"{k} = {_toml_value(v)}" for k, v in top.items()]
    for sec, kv in sections.items():
        lines += ["", f"[{sec}]"] + [f"{k} = {_toml_value(v)}" for k, v in kv.items()]
    path.write_text("\n".join(lines) + "\n")


def calibrate(spec: CalibrationSpec, out_dir: str | Path, *, trials: int,
              workers: int | None = None, scheduler: str | None = None,
              baseline: Mapping[str, Any] | None = None,
              progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run the calibration search (resumable) and the ablation of its best trial.

    Parameters
    ----------
    spec : CalibrationSpec
    out_dir : path
        Study folder (created; a folder of another study is refused).
    trials : int
        Total number of Optuna trials (a resumed search runs only the missing ones).
    workers, scheduler
        Dask execution, as for ``study run``.
    baseline : mapping, optional
        Keys of trial 0 (enqueued first, e.g. the previous reading's values), so
        the search starts from what is known.
    progress : callable, optional
        Called with one line of text per trial.

    Returns
    -------
    dict
        The content of ``study.json``.
    """
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise PneumpcConfigError(f"--trials {trials!r} must be an integer >= 1")
    optuna = _optuna()
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    identity = spec.identity()
    out = prepare_study_dir(out_dir, identity)
    if not (out / STUDY_JSON).exists():  # a stopped calibration is found again by its identity
        (out / STUDY_JSON).write_text(json.dumps({"identity": identity}, indent=2) + "\n")
    t0 = time.perf_counter()
    storage = JournalStorage(JournalFileBackend(str(out / JOURNAL)))
    sampler = optuna.samplers.TPESampler(seed=spec.sampler_seed, n_startup_trials=10,
                                         multivariate=True)
    study = optuna.create_study(study_name=STUDY_NAME, storage=storage, sampler=sampler,
                                direction="minimize", load_if_exists=True)
    for t in study.trials:
        if t.state == optuna.trial.TrialState.RUNNING:  # killed earlier
            study.tell(t.number, state=optuna.trial.TrialState.FAIL)
    if not study.trials:
        if baseline:
            study.enqueue_trial({k: v for k, v in baseline.items()
                                 if k in spec.search and v is not None})
        for point in spec.start:
            study.enqueue_trial(dict(point))
    done = sum(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)
    some = _configs(spec, {})
    with dask_client(workers, scheduler, prepare=lambda: warm_numba([c for _, _, c in some])) as client:
        motor_keys: dict[str, Any] = {}
        if spec.motor:  # stage 1: the motor from the source's fit table, fixed for the search
            table = motor_stage(client, out, spec, dict(spec.start[0]) if spec.start else {})
            table.to_csv(out / "motor.csv", index=False)
            motor_keys = {k: _py(table.iloc[0][k]) for k in spec.motor}
            if progress is not None:
                progress(f"motor stage: {motor_keys}, mean |dFP| "
                         f"{table.iloc[0]['mean_abs_dfp']:.2f} % (motor.csv)")
            spec = dataclasses.replace(spec, fixed={**spec.fixed, **motor_keys})
        while done < trials:
            trial = study.ask()
            keys = _suggest(trial, spec)
            sc = score_trial(run_configs(client, out, spec, keys))
            trial.set_user_attr("cells", sc.cells)
            trial.set_user_attr("stalled", sc.stalled)
            study.tell(trial, sc.loss)
            done += 1
            if progress is not None:
                best = study.best_trial
                progress(f"trial {trial.number}: loss {sc.loss:.2f}, {sc.cells}/{sc.n_cells} cells"
                         + (f", stalled {', '.join(sc.stalled)}" if sc.stalled else "")
                         + f" | best #{best.number}: {best.value:.2f}, "
                           f"{best.user_attrs.get('cells')} cells")
        best = study.best_trial
        best_keys = {k: best.params[k] for k in spec.search}
        abl = ablate(client, out, spec, {**best_keys, **motor_keys}, baseline or {})
    rows = []
    for t in study.trials:
        rows.append({"trial": t.number, "state": t.state.name, **t.params,
                     "loss": t.value if t.value is not None else math.nan,
                     "cells": t.user_attrs.get("cells", math.nan),
                     "stalled": ",".join(t.user_attrs.get("stalled", []))})
    write_table(pd.DataFrame(rows), out / "trials.parquet")
    abl.to_csv(out / "ablation.csv", index=False)
    write_best_toml(out / "best.toml", {**spec.fixed, **best_keys},
                    f"best trial #{best.number} of {spec.source}: loss {best.value:.3f}, "
                    f"{best.user_attrs.get('cells')} cells in band (median of seeds "
                    f"{list(spec.seeds)})")
    info = {"identity": identity, "trials": len(study.trials), "motor": motor_keys,
            "best": {"trial": best.number, "loss": best.value, "cells": best.user_attrs.get("cells"),
                     "keys": best_keys},
            "wall_time_s": time.perf_counter() - t0}
    (out / STUDY_JSON).write_text(json.dumps(info, indent=2, default=str) + "\n")
    return info


def ablate(client: Any, out: Path, spec: CalibrationSpec, best: Mapping[str, Any],
           base: Mapping[str, Any]) -> pd.DataFrame:
    """Which levers mattered: the best keys, then each lever put back to its base value.

    ``base`` gives the base value of a lever; a lever without one takes the value
    the tests' configuration has without any calibration key (the registry's, with
    the file's ``[set]`` keys).
    Rows: ``lever`` (``"(best)"`` first), ``best``, ``base``, ``loss``, ``cells``,
    ``stalled``, ``edge`` (the best value lies within 5 % of its range's end).
    """
    cfg0 = apply_overrides(get_experiment(spec.tests[0]),
                           {k: v for k, v in spec.fixed.items() if k not in spec.motor})
    rows = []
    sc = score_trial(run_configs(client, out, spec, best))
    rows.append({"lever": "(best)", "best": None, "base": None, "loss": sc.loss, "cells": sc.cells,
                 "stalled": ",".join(sc.stalled), "edge": ""})
    for key, v in best.items():
        b = base.get(key, get_key(cfg0, key))
        if b == v:
            continue
        s = score_trial(run_configs(client, out, spec, {**best, key: b}))
        edge = ""
        if key in spec.search and spec.kind(key) != "choice":
            lo, hi = spec.search[key]
            if (v - lo) <= 0.05 * (hi - lo):
                edge = "low"
            elif (hi - v) <= 0.05 * (hi - lo):
                edge = "high"
        rows.append({"lever": key, "best": v, "base": b, "loss": s.loss, "cells": s.cells,
                     "stalled": ",".join(s.stalled), "edge": edge})
    return pd.DataFrame(rows)
