"""``pneumpc compare`` and ``pneumpc export``: acting on finished runs (SPEC 17.3).

Thin wrappers: the work is :func:`pneumpc.runs.compare.compare_runs` and
:func:`pneumpc.runs.export.export_run`. A folder that is not a finished run
raises :class:`~pneumpc.errors.PneumpcInputError` (exit status 2, naming it).
"""

from __future__ import annotations

from pathlib import Path

import click

__all__ = ["compare", "export"]


@click.command("compare")
@click.argument("run_dirs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--out", "out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Folder for compare.html, metrics.csv (a row per run), overlay.png and energy.png.")
def compare(run_dirs: tuple[Path, ...], out: Path) -> None:
    """Compare finished runs side by side: overlays of position (with setpoint), error,
    pressures, modes and cumulative energy, and a metrics table."""
    from pneumpc.runs.compare import compare_runs

    res = compare_runs(list(run_dirs), out)
    for row in res.table.itertuples(index=False):
        click.echo(f"{row.run}: RMSE {row.rmse_mm:.3f} mm, system energy {row.energy_system_J:.1f} J")
    click.echo(f"wrote {out / 'compare.html'}, {out / 'metrics.csv'}, {out / 'overlay.png'}, "
               f"{out / 'energy.png'}")


@click.command("export")
@click.argument("run_dir", type=click.Path(path_type=Path))
@click.option("--format", "fmt", required=True, type=click.Choice(["mat", "csv"]),
              help="mat: MATLAB (scipy.io.savemat), one variable per column plus `metrics` "
                   "(a struct) and `config`; csv: the time series, and the metrics beside it "
                   "as NAME.metrics.csv.")
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="The file to write (ending in .mat or .csv).")
def export(run_dir: Path, fmt: str, out: Path) -> None:
    """Export a finished run's time series and metrics for MATLAB or as CSV."""
    from pneumpc.runs.export import export_run

    for p in export_run(run_dir, fmt, out):
        click.echo(f"wrote {p}")
