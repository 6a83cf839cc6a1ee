"""``pneumpc study run`` and ``pneumpc study tune`` (SPEC 12).

Bad files, keys, values, output folders and schedulers raise
:class:`~pneumpc.errors.PneumpcConfigError` / :class:`~pneumpc.errors.PneumpcInputError`
before anything runs (exit status 2); Ctrl-C stops cleanly, keeps every
finished run and exits with 130.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from pneumpc.cli.run import _sigterm_as_interrupt

__all__ = ["study"]

_WORKERS = click.option("--workers", type=int, default=None,
                        help="Local Dask worker processes (one thread each); default: one per core.")
_SCHED = click.option("--scheduler", default=None, metavar="ADDRESS",
                      help="Use an existing Dask cluster, e.g. tcp://127.0.0.1:8786 "
                           "(started with `dask scheduler` and `dask worker`).")
_QUIET = click.option("--quiet", is_flag=True, help="No progress bar.")


@click.group()
def study() -> None:
    """Sweeps, Latin-hypercube samples and multi-objective tuning on Dask (SPEC 12)."""


def _finish(summary: dict, out: Path, what: str) -> None:
    keys = ("runs", "new_runs", "reused", "failed", "wall_time_s") if what == "run" else (
        "trials", "new_trials", "failed", "feasible", "pareto", "wall_time_s")
    click.echo(json.dumps({k: summary.get(k) for k in keys}))
    click.echo(f"results: {out / ('results.parquet' if what == 'run' else 'trials.parquet')}, "
               f"{out / 'pareto.csv'}, {out / 'report.html'}", err=True)


@study.command("run")
@click.argument("study_file", type=click.Path(path_type=Path, dir_okay=False))
@click.option("--out", "out", required=True, type=click.Path(path_type=Path, file_okay=False),
              help="Study folder (resumed if it holds this study).")
@_WORKERS
@_SCHED
@_QUIET
def run_cmd(study_file: Path, out: Path, workers: int | None, scheduler: str | None,
            quiet: bool) -> None:
    """Run every configuration of STUDY_FILE (grid x Latin hypercube); resumable."""
    from pneumpc.studies.run import run_study
    from pneumpc.studies.spec import load_study

    spec = load_study(study_file)
    try:
        with _sigterm_as_interrupt():
            res = run_study(spec, out, workers=workers, scheduler=scheduler, progress=not quiet)
    except KeyboardInterrupt:
        click.echo(f"interrupted: every finished run is kept in {out}; run the same command "
                   "again to resume", err=True)
        sys.exit(130)
    _finish(res.summary, out, "run")
    if res.summary.get("failed"):
        click.echo(f"{res.summary['failed']} run(s) failed; their errors are in results.parquet "
                   "(column 'error') and in their metrics.json", err=True)


@study.command("tune")
@click.argument("tune_file", type=click.Path(path_type=Path, dir_okay=False))
@click.option("--out", "out", required=True, type=click.Path(path_type=Path, file_okay=False),
              help="Tuning folder (the Optuna journal in it makes a tune resumable).")
@click.option("--trials", type=click.IntRange(min=1), required=True,
              help="Total number of trials (a resumed tune runs only the missing ones).")
@_WORKERS
@_SCHED
@_QUIET
def tune_cmd(tune_file: Path, out: Path, trials: int, workers: int | None,
             scheduler: str | None, quiet: bool) -> None:
    """Multi-objective Optuna search of TUNE_FILE's keys, trials on Dask; resumable."""
    from pneumpc.studies.spec import load_tune
    from pneumpc.studies.tune import tune_study

    spec = load_tune(tune_file)
    try:
        with _sigterm_as_interrupt():
            res = tune_study(spec, out, trials=trials, workers=workers, scheduler=scheduler,
                             progress=not quiet)
    except KeyboardInterrupt:
        click.echo(f"interrupted: every finished trial is kept in {out}; run the same command "
                   "again to resume", err=True)
        sys.exit(130)
    _finish(res.summary, out, "tune")


@study.command("fidelity")
@click.argument("study_dir", type=click.Path(path_type=Path, file_okay=False, exists=True))
def fidelity_cmd(study_dir: Path) -> None:
    """Score a study of the published tests against the rig's facts (SPEC 11)."""
    from pneumpc.studies.fidelity import score_study

    table = score_study(study_dir)
    best = table.iloc[0]
    click.echo(f"{len(table)} configuration(s) scored; best: {best['acceptance_met']}/"
               f"{best['acceptance_checked']} acceptance facts, {best['facts_met']}/"
               f"{best['facts_checked']} facts met, {best['stalled_tests']} stalled test(s)")
    click.echo(f"tables: {study_dir / 'fidelity.csv'}, {study_dir / 'fidelity.md'}", err=True)


@study.command("calibrate")
@click.argument("calibration_file", type=click.Path(path_type=Path, dir_okay=False))
@click.option("--out", "out", required=True, type=click.Path(path_type=Path, file_okay=False),
              help="Calibration folder (the Optuna journal in it makes it resumable).")
@click.option("--trials", type=click.IntRange(min=1), required=True,
              help="Total number of trials (a resumed calibration runs only the missing ones).")
@click.option("--from-variant", "from_variant", default=None, metavar="VARIANT",
              help="Enqueue this reading's values of the levers as trial 0 (e.g. rig-0.2); the "
                   "ablation puts each lever back to them.")
@_WORKERS
@_SCHED
@_QUIET
def calibrate_cmd(calibration_file: Path, out: Path, trials: int, from_variant: str | None,
                  workers: int | None, scheduler: str | None, quiet: bool) -> None:
    """Fit the twin's levers to the published short tests (SPEC 16); resumable."""
    from pneumpc.studies.calibrate import calibrate, load_calibration

    spec = load_calibration(calibration_file)
    baseline = None
    if from_variant is not None:
        from pneumpc.experiments.config import apply_overrides
        from pneumpc.experiments.registry import get_experiment
        from pneumpc.experiments.config import get_key

        cfg = apply_overrides(get_experiment(spec.tests[0]), {"variant": from_variant})
        baseline = {k: get_key(cfg, k) for k in [*spec.search, *spec.motor]}
    try:
        with _sigterm_as_interrupt():
            info = calibrate(spec, out, trials=trials, workers=workers, scheduler=scheduler,
                             baseline=baseline,
                             progress=None if quiet else (lambda s: click.echo(s, err=True)))
    except KeyboardInterrupt:
        click.echo(f"interrupted: every finished run and trial is kept in {out}; run the same "
                   "command again to resume", err=True)
        sys.exit(130)
    click.echo(json.dumps(info["best"], default=str))
    click.echo(f"results: {out / 'trials.parquet'}, {out / 'best.toml'}, {out / 'ablation.csv'}",
               err=True)


@study.command("export")
@click.argument("study_dir", type=click.Path(path_type=Path, file_okay=False, exists=True))
@click.option("--trial", type=int, default=None,
              help="The row to export: a tune's trial number, or a study's row number (0 = first).")
@click.option("--best", "best", default=None, metavar="METRIC",
              help="Export the complete (tune: feasible), non-stalled row with the smallest METRIC, "
                   "e.g. rmse_mm or energy_system_J.")
@click.option("--out", "out", required=True, type=click.Path(path_type=Path, dir_okay=False),
              help="The configuration file to write (TOML); run it with `pneumpc run --config FILE`.")
def export_cmd(study_dir: Path, trial: int | None, best: str | None, out: Path) -> None:
    """Write a study's or tune's chosen row as a runnable configuration (SPEC 17.3)."""
    from pneumpc.studies.export import export_row

    chosen = export_row(study_dir, out, trial=trial, best=best)
    r = chosen.row
    click.echo(f"wrote {chosen.path}: trial {chosen.trial} of {chosen.cfg.name} "
               f"(rmse_mm {r.get('rmse_mm')}, energy_system_J {r.get('energy_system_J')})")
    click.echo(f"run it: pneumpc run --config {chosen.path} --out DIR", err=True)
