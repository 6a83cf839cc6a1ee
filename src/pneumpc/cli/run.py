"""``pneumpc run``, ``pneumpc reproduce`` and ``pneumpc experiments`` (SPEC 10.2).

Bad names, keys, values and output folders raise
:class:`~pneumpc.errors.PneumpcConfigError` / :class:`~pneumpc.errors.PneumpcInputError`
(exit status 2, the message says what is allowed); ``pneumpc.cli.main``
maps them.
"""

from __future__ import annotations

import contextlib
import signal
import sys
from pathlib import Path
from typing import Any, Iterator

import click

from pneumpc.experiments.variants import VARIANTS  # the choices of --variant

__all__ = ["run", "reproduce", "experiments"]


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """Treat SIGTERM like Ctrl-C so the run is saved and marked incomplete."""

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    try:
        old = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)

_VARIANT = click.option(
    "--variant", type=click.Choice(list(VARIANTS)), default=None,
    help="Reading of the source (SPEC 10.2): 'rig' (default) behaves as the rig did; 'rig-0.2' is the "
         "0.2 reading; 'literal' is the printed models as they stand (docs/fidelity.md). Applied "
         "before --config and --set.")


_TRAJECTORY = click.option(
    "--trajectory", "trajectory", metavar="FILE",
    help="Setpoint profile instead of the standard one (SPEC 17.1): a CSV with columns t_s,y_m or a "
         "TOML [trajectory] table (docs/trajectories.md); or the name of an example "
         "(steps, pick-and-place, ...). The run lasts as long as the profile. Same as "
         "--set trajectory.file=FILE, applied last.")


def _resolve(name: str, config_file: Path | None, sets: tuple[str, ...],
             params_files: Path | tuple[Path, ...] | None = None, variant: str | None = None,
             trajectory: str | None = None):
    from pneumpc.experiments.config import apply_overrides, apply_params_files, load_config_file, parse_set_options
    from pneumpc.experiments.registry import get_experiment

    cfg = get_experiment(name)
    if variant is not None:
        cfg = apply_overrides(cfg, {"variant": variant})
    # model parameters, e.g. the params.toml of `pneumpc identify`; repeatable, merged left to
    # right (SPEC 17.3), each file recorded in the configuration's overrides
    cfg = apply_params_files(cfg, params_files)
    if config_file is not None:
        cfg = load_config_file(cfg, config_file)
    if sets:
        cfg = apply_overrides(cfg, parse_set_options(sets))
    if trajectory is not None:  # SPEC 17.1; a relative path is the working directory's
        cfg = apply_overrides(cfg, {"trajectory.file": trajectory})
    return cfg


def _name_from_config(config_file: Path | None) -> str:
    """The experiment a configuration file is for (its ``experiment`` key)."""
    from pneumpc.errors import PneumpcInputError
    from pneumpc.experiments.config import read_toml

    if config_file is None:
        raise PneumpcInputError("missing experiment NAME (e.g. `pneumpc run PTest5 --out DIR`; "
                                "`pneumpc experiments` lists them), or give --config FILE")
    exp = read_toml(config_file).get("experiment")
    if not isinstance(exp, str) or not exp:
        raise PneumpcInputError(f"config file {str(config_file)!r} has no 'experiment' key; give the "
                                f"NAME: pneumpc run NAME --config {config_file}")
    return exp


def _summary(m: dict[str, Any]) -> list[str]:
    def f(v: Any, spec: str = ".3f") -> str:
        return "—" if v is None else format(v, spec)

    sse = ", ".join("#" if v is None else f"{v:.3f}{fl}" for v, fl in zip(m["sse_mm"], m["sse_flags"]))
    if len(m["sse_mm"]) > 8:
        sse = f"{len(m['sse_mm'])} dwells, flags: " + "".join(fl or "." for fl in m["sse_flags"])
    e = m["energy_J"]
    s = m["solve_time_ms"]
    lines = [
        f"{m['experiment']} ({m['circuit']}): RMSE {f(m['rmse_mm'])} mm, MAE {f(m['mae_mm'])} mm, "
        f"MSSE {f(m['msse_mm'])} mm, MOS {f(m['mos_mm'])} mm",
        f"  SSE [mm]: {sse}",
        f"  energy: pump {e['pump']:.1f} J, valve {e['valve']:.1f} J, system {e['system']:.1f} J; "
        f"{m['mode_switches']} mode switches",
        f"  solve time: median {f(s['median'])} ms, p99 {f(s['p99'])} ms, max {f(s['max'])} ms",
    ]
    if m["circuit"] == "VC":
        lines.append(f"  tank: pre-charge {m['init_time_s']:.2f} s / {m['init_energy_J']:.1f} J, "
                     f"pressure drop {m['tank_pressure_drop_kPa']:.1f} kPa, "
                     f"{len(m['replenishments'])} replenishment(s)")
    if m.get("stalled"):
        lines.append("  STALLED: the carriage never reached the setpoint in at least one dwell (SSE '#')")
    return lines


@click.command("run")
@click.argument("name", required=False)
@click.option("--out", "out", type=click.Path(file_okay=False, path_type=Path),
              help="Run folder to write (metrics.json, timeseries.parquet, figures).")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="Change one setting, e.g. controller.Nm=5, params.geometry.M=2.0, plant.noise_y=1e-6, "
                   "n_patterns=3, metrics.settle_samples=20. Repeatable.")
@click.option("--config", "config_file", type=click.Path(dir_okay=False, path_type=Path),
              help="TOML file of settings (write one with --print-config); --set applies after it.")
@click.option("--params", "params_file", multiple=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Model parameters as TOML (the params.toml of `pneumpc identify`, or "
                   "`pneumpc params --export`). Repeatable: merged left to right (a later file's "
                   "keys win); --config and --set apply after them.")
@click.option("--csv", is_flag=True, help="Also write timeseries.csv.")
@click.option("--force", is_flag=True, help="Overwrite a run already in --out.")
@click.option("--print-config", is_flag=True, help="Print the resolved configuration as TOML and exit.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@_VARIANT
@_TRAJECTORY
def run(name: str, out: Path | None, sets: tuple[str, ...], config_file: Path | None,
        params_file: tuple[Path, ...], csv: bool, force: bool, print_config: bool, quiet: bool,
        variant: str | None, trajectory: str | None) -> None:
    """Run experiment NAME (PTest1..6, VTest1..6, DPC-long, VC-long, PTest5-Nm5, ...; any case).

    NAME may be left out with --config FILE: the file's `experiment` key names it (the files
    `--print-config`, `pneumpc study export` and a run's config.toml write have one).

    Writes OUT/metrics.json, OUT/timeseries.parquet (time series written as the run goes, so an
    interrupted run keeps what it had and is marked incomplete in OUT/status.json), OUT/NAME.png
    and OUT/config.toml. `pneumpc experiments` lists the names.
    """
    from pneumpc.errors import PneumpcInputError
    from pneumpc.experiments.keys import commented_toml

    if name is None:
        name = _name_from_config(config_file)
    cfg = _resolve(name, config_file, sets, params_file, variant, trajectory)
    if print_config:
        click.echo(commented_toml(cfg), nl=False)  # each key's unit as a comment (SPEC 17.3)
        return
    if out is None:
        raise PneumpcInputError("missing --out DIR: the folder the run is written to")
    from tqdm import tqdm

    from pneumpc.runs.records import prepare_run_dir
    from pneumpc.runs.runner import run_experiment

    prepare_run_dir(out, force=force)  # reported before anything is simulated
    if not quiet:  # the compile stage is announced, not hidden behind a bar at 0 % (D-P12)
        from pneumpc.runs.warmup import prepare_kernels

        prepare_kernels([cfg], echo=lambda msg: click.echo(msg, err=True))
    bar = tqdm(total=cfg.n_steps, unit="sample", desc=cfg.name, disable=quiet, dynamic_ncols=True)
    last = [0]

    def progress(done: int, total: int) -> None:
        bar.update(done - last[0])
        last[0] = done

    try:
        with _sigterm_as_interrupt():
            outcome = run_experiment(cfg, out, force=True, csv=csv, progress=progress)
    except KeyboardInterrupt:
        bar.close()
        click.echo(f"interrupted: the samples recorded so far are in {out}/timeseries.parquet "
                   f"(status.json says 'incomplete')", err=True)
        raise
    bar.close()
    for line in _summary(outcome.metrics):
        click.echo(line)
    click.echo(f"wrote {out} ({outcome.wall_time_s:.1f} s)")


@click.command("reproduce")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Folder for report.md, report.html, tables/, figures/ and one folder per experiment.")
@click.option("--quick", is_flag=True, help="Reduced set: PTest5, VTest6 and shortened long tests, with their "
              "seeds and readings, 18 runs (measured 36-46 s once the kernels are compiled, 3.5 min on a fresh "
              "clone, which compiles them first; 2 shared cores, load average ~7; README).")
@click.option("--jobs", type=click.IntRange(min=1), default=None,
              help="Worker processes (default: number of cores).")
@click.option("--only", "only", multiple=True, metavar="NAME", help="Run only these experiments. Repeatable.")
@click.option("--csv", is_flag=True, help="Also write each run's timeseries.csv.")
@click.option("--force", is_flag=True, help="Overwrite runs already in --out (complete runs of the same "
              "configuration and pneumpc version are reused otherwise; a failed run is moved "
              "aside to NAME.failed-<time>; a run a live process is writing is never touched).")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@_VARIANT
@click.option("--params", "params_file", multiple=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Rig parameters as TOML (`pneumpc params --export`, or the params.toml of "
                   "`pneumpc identify`) for every run. Repeatable: merged left to right; the report "
                   "lists each file and what differs from the defaults.")
def reproduce(out: Path, quick: bool, jobs: int | None, only: tuple[str, ...], csv: bool, force: bool,
              quiet: bool, variant: str | None, params_file: tuple[Path, ...]) -> None:
    """Run all experiments in parallel and write the reproduction report.

    The main tables use the default reading ('rig'); the published tests also run under the
    literal reading (folders NAME@literal), reported beside it.
    """
    from pneumpc.studies.reproduce import reproduce as _reproduce

    with _sigterm_as_interrupt():
        s = _reproduce(out, quick=quick, jobs=jobs, force=force, names=list(only) or None, csv=csv,
                       progress=not quiet, variant=variant, params_file=params_file or None)
    click.echo(f"ran {len(s.ran)} experiment(s)" + (f", reused {len(s.reused)}" if s.reused else "")
               + f" in {s.wall_time_s:.0f} s")
    click.echo(f"report: {s.report['md']} and {s.report['html']}")
    if s.failed:
        for n, msg in s.failed.items():
            click.echo(f"FAILED {n}: {msg}", err=True)
        sys.exit(1)


@click.command("experiments")
def experiments() -> None:
    """List the registered experiments (`pneumpc run NAME --print-config` shows one in full)."""
    from pneumpc.experiments.registry import EXPERIMENTS

    w = max(len(n) for n in EXPERIMENTS)
    for n, c in EXPERIMENTS.items():
        click.echo(f"{n:<{w}}  {c.circuit:<3}  {c.n_patterns:>2} patterns  {c.description}")
