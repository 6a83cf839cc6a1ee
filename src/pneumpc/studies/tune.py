"""``pneumpc study tune``: multi-objective Optuna search, trials on Dask (SPEC 12).

The sampler is Optuna's multi-objective TPE (``optuna.samplers.TPESampler``,
seeded from the tune file; constraints reach it through
``Trial.set_constraint``, Optuna 5): with the tens of
trials a closed-loop tuning affords it finds the front faster than NSGA-II
(Optuna's default for several objectives), whose first generation of 50 is
random search. Every objective is minimised; each ``[constraints]`` entry
is an upper bound on a metric, given to the sampler as ``metric - bound <=
0`` so it learns the feasible region.

Trials run on the Dask workers through Optuna's ask-and-tell interface, as
many at once as there are workers (``constant_liar`` keeps concurrent
trials apart). The Optuna storage is a journal file in the output folder
(``optuna-journal.log``), so a tune that is stopped resumes where it was:
``--trials N`` is the total, and only the missing trials run. Trials that
were running when a tune was killed are marked failed on resume. Each
trial's run folder is ``runs/<fingerprint>/`` as in ``study run``, so a
configuration already simulated is never simulated again.

Outputs: ``trials.parquet`` (trial number, state, the keys, the metric
columns, ``feasible``), ``pareto.csv`` (feasible, non-dominated trials in
the objectives), ``report.html``, ``study.json``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pandas as pd

from pneumpc.errors import PneumpcInputError
from pneumpc.runs.records import finished_run
from pneumpc.studies.engine import (
    RUNS, STUDY_JSON, RunTask, dask_client, metric_row, prepare_study_dir, run_task,
    warm_numba, warm_workers, write_table,
)
from pneumpc.studies.pareto import pareto_mask
from pneumpc.studies.run import StudyResult
from pneumpc.studies.spec import TuneSpec

__all__ = ["tune_study"]

STUDY_NAME = "pneumpc-tune"
JOURNAL = "optuna-journal.log"


def _optuna() -> Any:
    try:
        import optuna
    except ImportError:  # pragma: no cover - the [studies] extra is missing
        raise PneumpcInputError("tuning needs Optuna: pip install 'pneumpc[studies]'") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def _storage(out: Path) -> Any:
    optuna = _optuna()
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    return optuna, JournalStorage(JournalFileBackend(str(out / JOURNAL)))


def _config(spec: TuneSpec, params: dict[str, Any]) -> Any:
    from pneumpc.experiments.config import apply_overrides
    from pneumpc.experiments.registry import get_experiment

    return apply_overrides(get_experiment(spec.experiment), {**spec.fixed, **params})


def _suggest(trial: Any, spec: TuneSpec) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, (lo, hi) in spec.search.items():
        if key in spec.integer_keys:
            out[key] = trial.suggest_int(key, int(lo), int(hi))
        else:
            out[key] = trial.suggest_float(key, lo, hi)
    return out


def _constraint_values(spec: TuneSpec, row: dict[str, Any]) -> list[float]:
    """``metric - bound`` per constraint (<= 0 feasible); a stall or a NaN is infeasible."""
    vals = []
    for m, bound in spec.constraints.items():
        v = row.get(m)
        vals.append(float(v) - bound if v == v and v is not None else 1e9)
    if row.get("stalled"):
        vals.append(1.0)  # a run that stalled did not track: never feasible
    return vals


def tune_study(spec: TuneSpec, out_dir: str | Path, *, trials: int, workers: int | None = None,
               scheduler: str | None = None, progress: bool = True) -> StudyResult:
    """Run (or resume) the tune ``spec`` into ``out_dir`` until ``trials`` trials exist.

    Raises
    ------
    PneumpcInputError
        A folder holding another study or tune, or an unreachable scheduler.
    KeyboardInterrupt
        After the finished trials have been told and written.
    """
    from pneumpc._version import __version__
    from pneumpc.experiments.fingerprint import config_fingerprint
    from pneumpc.runs.runner import write_json

    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise PneumpcInputError(f"--trials {trials!r} must be an integer >= 1")
    t_start = time.perf_counter()
    out = prepare_study_dir(out_dir, spec.identity())
    optuna, storage = _storage(out)
    from optuna.trial import TrialState

    study = optuna.create_study(study_name=STUDY_NAME, storage=storage,
                                directions=["minimize"] * len(spec.objectives), load_if_exists=True)
    for ft in study.get_trials(deepcopy=False, states=(TrialState.RUNNING, TrialState.WAITING)):
        study.tell(ft.number, state=TrialState.FAIL)  # left running by a killed tune
    finished = (TrialState.COMPLETE, TrialState.FAIL, TrialState.PRUNED)
    have = len(study.get_trials(deepcopy=False, states=finished))
    # the seed moves on with the trials already made, so a resumed tune does not
    # draw the same start-up points again (the journal keeps everything else)
    study.sampler = optuna.samplers.TPESampler(seed=spec.seed + have, multivariate=True,
                                               constant_liar=True)
    todo = max(0, trials - have)
    summary: dict[str, Any] = {"identity": spec.identity(), "tune_file": str(spec.path),
                               "pneumpc_version": __version__, "sampler": "TPESampler (multi-objective, "
                               f"constraints via Trial.set_constraint, seed {spec.seed}+trials made)", "status": "running",
                               "objectives": list(spec.objectives)}
    write_json(out / STUDY_JSON, summary)
    new = 0
    bar = None
    try:
        if todo:
            from distributed import as_completed

            with dask_client(workers, scheduler,
                             prepare=lambda: warm_numba([_config(spec, {})])) as client:
                nw = max(1, len(client.scheduler_info().get("workers", {})))
                summary["workers"] = nw
                summary["workers_warm_s"] = warm_workers(client, [_config(spec, {})])
                if progress:
                    from tqdm import tqdm

                    bar = tqdm(total=todo, unit="trial", desc="tune", dynamic_ncols=True)
                pending: dict[Any, Any] = {}
                asked = 0
                ac = as_completed()

                def launch() -> None:
                    nonlocal asked
                    trial = study.ask()
                    params = _suggest(trial, spec)
                    cfg = _config(spec, params)
                    fp = config_fingerprint(cfg)
                    trial.set_user_attr("fingerprint", fp)
                    asked += 1
                    m = finished_run(out / RUNS / fp, fp)
                    if m is not None:
                        fut = client.submit(metric_row, m, pure=False)  # reuse, no simulation
                    else:
                        fut = client.submit(run_task, RunTask(cfg, str(out / RUNS / fp)), pure=False)
                    pending[fut.key] = trial
                    ac.add(fut)

                while asked < todo and len(pending) < nw:
                    launch()
                for fut in ac:
                    trial = pending.pop(fut.key)
                    try:
                        row = fut.result()
                    except Exception as exc:  # noqa: BLE001 - the worker died
                        row = metric_row({"status": "failed", "reason": repr(exc)})
                    _tell(study, trial, spec, row)
                    new += 1
                    if bar is not None:
                        bar.update(1)
                    if asked < todo:
                        launch()
        summary["status"] = "complete"
    except KeyboardInterrupt:
        summary["status"] = "interrupted"
        raise
    finally:
        if bar is not None:
            bar.close()
        table = _trials_table(study, spec, out)
        if len(table):
            write_table(table, out / "trials.parquet")
        feas = table["feasible"] if len(table) else pd.Series(dtype=bool)
        front = pareto_mask(table, list(spec.objectives), feasible=feas) if len(table) else feas
        (table[front] if len(table) else table).to_csv(out / "pareto.csv", index=False)
        summary.update(trials=len(table), new_trials=new,
                       failed=int((table["status"] != "complete").sum()) if len(table) else 0,
                       feasible=int(feas.sum()) if len(table) else 0,
                       pareto=int(front.sum()) if len(table) else 0,
                       wall_time_s=time.perf_counter() - t_start)
        write_json(out / STUDY_JSON, summary)
        if summary["status"] == "complete" and len(table):
            from pneumpc.studies.report import study_report

            study_report(table, spec.keys, out / "report.html",
                         title=f"Tuning of {spec.experiment}", objectives=spec.objectives,
                         summary=summary, feasible=feas)
    return StudyResult(out, table, summary)


def _tell(study: Any, trial: Any, spec: TuneSpec, row: dict[str, Any]) -> None:
    from optuna.trial import TrialState

    trial.set_user_attr("row", {k: (None if isinstance(v, float) and v != v else v)
                                for k, v in row.items()})
    values = [row.get(o) for o in spec.objectives]
    if row.get("status") != "complete" or any(v is None or v != v for v in values):
        trial.set_user_attr("constraints", [1e9])
        study.tell(trial, state=TrialState.FAIL)
        return
    cons = _constraint_values(spec, row)
    trial.set_user_attr("constraints", cons)
    names = [*spec.constraints, "stalled"]
    for name, c in zip(names, cons):
        trial.set_constraint(name, c)  # read by the sampler: <= 0 is feasible
    study.tell(trial, [float(v) for v in values])


def _trials_table(study: Any, spec: TuneSpec, out: Path) -> pd.DataFrame:
    recs = []
    for ft in study.get_trials(deepcopy=False):
        row = dict(ft.user_attrs.get("row") or metric_row({"status": "missing"}))
        rec: dict[str, Any] = {"trial": ft.number, "state": ft.state.name}
        rec.update({k: ft.params.get(k) for k in spec.keys})
        rec.update({k: (float("nan") if v is None else v) for k, v in row.items()})
        cons = ft.user_attrs.get("constraints")
        rec["feasible"] = bool(cons is not None and all(c <= 0 for c in cons)
                               and ft.state.name == "COMPLETE")
        fp = ft.user_attrs.get("fingerprint", "")
        rec["fingerprint"] = fp
        rec["run_dir"] = f"{RUNS}/{fp}" if fp else ""
        recs.append(rec)
    return pd.DataFrame.from_records(recs)
