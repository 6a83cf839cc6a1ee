"""``pneumpc study run``: a grid / Latin-hypercube study into a folder (SPEC 12).

Outputs in the study folder:

* ``results.parquet`` -- one row per run: the study keys (dotted names), the
  metric columns of :data:`~pneumpc.studies.spec.METRIC_COLUMNS`, ``error``,
  ``fingerprint`` and ``run_dir``;
* ``pareto.csv`` -- the non-dominated complete runs, system energy against
  RMSE (stalled runs are never on the front: they did not track);
* ``report.html`` -- Pareto scatter, each key's effect on each metric, the
  front as a table;
* ``study.json`` -- ``runs``, ``new_runs``, ``reused``, ``failed``,
  ``wall_time_s`` and how it ran;
* ``runs/<fingerprint>/metrics.json`` -- one folder per run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from pneumpc.runs.records import finished_run
from pneumpc.studies.engine import (
    RUNS, STUDY_JSON, RunTask, dask_client, execute, metric_row, prepare_study_dir,
    warm_numba, warm_workers, write_table,
)
from pneumpc.studies.pareto import pareto_mask
from pneumpc.studies.spec import StudySpec, expand

__all__ = ["run_study", "StudyResult", "point_configs"]


@dataclass
class StudyResult:
    """What :func:`run_study` did: the table and the counts of ``study.json``."""

    out_dir: Path
    table: pd.DataFrame
    summary: dict[str, Any]


def point_configs(spec: StudySpec) -> list[tuple[dict[str, Any], Any]]:
    """``(key values, ExperimentConfig)`` of every run of ``spec``, in order."""
    from pneumpc.experiments.config import apply_overrides
    from pneumpc.experiments.registry import get_experiment

    out = []
    for pt in expand(spec):
        cfg = apply_overrides(get_experiment(pt.experiment), {**spec.fixed, **pt.overrides()})
        keys = dict(pt.values)
        if len(spec.experiments) > 1:
            keys = {"experiment": pt.experiment, **keys}
        out.append((keys, cfg))
    return out


def _table(points: list[tuple[dict[str, Any], Any]], rows: list[dict[str, Any] | None],
           fps: list[str], out: Path) -> pd.DataFrame:
    recs = []
    for (keys, _cfg), row, fp in zip(points, rows, fps):
        r = dict(keys)
        if row is None:
            row = metric_row({"status": "missing"})
        r.update(row)
        r["fingerprint"] = fp
        r["run_dir"] = f"{RUNS}/{fp}"
        recs.append(r)
    return pd.DataFrame.from_records(recs)


def run_study(spec: StudySpec, out_dir: str | Path, *, workers: int | None = None,
              scheduler: str | None = None, progress: bool = True) -> StudyResult:
    """Run (or resume) ``spec`` into ``out_dir``; see the module docstring.

    Raises
    ------
    PneumpcInputError
        A folder holding another study, or a scheduler that cannot be reached
        (before anything is simulated).
    KeyboardInterrupt
        After what finished has been written (``study.json`` says
        ``"interrupted"``).
    """
    from pneumpc._version import __version__
    from pneumpc.experiments.fingerprint import config_fingerprint
    from pneumpc.runs.runner import write_json

    t_start = time.perf_counter()
    out = prepare_study_dir(out_dir, spec.identity())
    points = point_configs(spec)
    fps = [config_fingerprint(cfg) for _, cfg in points]
    rows: list[dict[str, Any] | None] = [None] * len(points)
    todo: list[int] = []
    seen: dict[str, int] = {}
    for i, fp in enumerate(fps):
        if fp in seen:       # the same configuration twice (e.g. a repeated grid value)
            continue
        seen[fp] = i
        m = finished_run(out / RUNS / fp, fp)
        if m is not None:
            rows[i] = metric_row(m)
        else:
            todo.append(i)
    reused = len(seen) - len(todo)
    summary: dict[str, Any] = {
        "identity": spec.identity(), "study_file": str(spec.path) if spec.path else None,
        "pneumpc_version": __version__, "runs": len(points), "distinct_runs": len(seen),
        "new_runs": 0, "reused": reused, "failed": 0, "status": "running",
        "workers": workers, "scheduler": scheduler,
    }
    write_json(out / STUDY_JSON, summary)

    def fill_duplicates() -> None:
        for i, fp in enumerate(fps):
            if rows[i] is None and seen.get(fp) is not None and rows[seen[fp]] is not None:
                rows[i] = rows[seen[fp]]

    last_write = [time.perf_counter()]

    finished = [0]

    def on_result(j: int, row: dict[str, Any]) -> None:
        rows[todo[j]] = row
        finished[0] += 1
        if time.perf_counter() - last_write[0] > 10.0:  # keep the table on disk as it grows
            fill_duplicates()
            write_table(_table(points, rows, fps, out), out / "results.parquet")
            last_write[0] = time.perf_counter()

    stats = None
    bar = None
    try:
        if todo:
            def warm() -> None:
                summary["numba_warm_s"] = warm_numba([points[i][1] for i in todo])

            tasks = [RunTask(points[i][1], str(out / RUNS / fps[i]), spec.timeseries) for i in todo]
            with dask_client(workers, scheduler, prepare=warm) as client:
                summary["workers"] = len(client.scheduler_info().get("workers", {}))
                summary["workers_warm_s"] = warm_workers(client, [t.cfg for t in tasks])
                if progress:
                    from tqdm import tqdm

                    bar = tqdm(total=len(tasks), unit="run", desc="study", dynamic_ncols=True)

                def cb(done: int, total: int) -> None:
                    if bar is not None:
                        bar.update(done - bar.n)
                stats = execute(client, tasks, on_result, cb)
        summary["status"] = "complete"
    except KeyboardInterrupt:
        summary["status"] = "interrupted"
        raise
    finally:
        if bar is not None:
            bar.close()
        for i in todo:  # finished on a worker but not yet reported when we stopped
            if rows[i] is None:
                m = finished_run(out / RUNS / fps[i], fps[i])
                if m is not None:
                    rows[i] = metric_row(m)
                    finished[0] += 1
        fill_duplicates()
        table = _table(points, rows, fps, out)
        write_table(table, out / "results.parquet")
        front = table[pareto_mask(table, ["energy_system_J", "rmse_mm"])]
        front.to_csv(out / "pareto.csv", index=False)
        summary["new_runs"] = finished[0]     # also right when interrupted mid-way
        summary["failed"] = int((table["status"] == "failed").sum())
        summary["missing"] = int((table["status"] == "missing").sum())
        summary["compute_wall_s"] = stats.compute_wall_s if stats else 0.0
        summary["wall_time_s"] = time.perf_counter() - t_start
        write_json(out / STUDY_JSON, summary)
        if summary["status"] == "complete":
            from pneumpc.studies.report import study_report

            study_report(table, spec.keys, out / "report.html",
                         title=f"Study of {', '.join(spec.experiments)}",
                         objectives=("energy_system_J", "rmse_mm"), summary=summary)
    return StudyResult(out, table, summary)
