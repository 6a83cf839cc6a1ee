"""``pneumpc openloop`` and ``pneumpc calibrate``: plant-only runs (SPEC 4, 2.6)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from pneumpc.errors import PneumpcInputError


def _param_key(key: str) -> str:
    """The ``SystemParams`` key of a ``--set`` key: ``params.geometry.M`` (the form ``run``
    takes, SPEC 17.3) or the old ``geometry.M`` (still accepted, with a deprecation note, D-WF3)."""
    if key.startswith("params."):
        return key[len("params."):]
    click.echo(f"note: --set {key}=... is deprecated; write --set params.{key}=... "
               "(the key prefix `pneumpc run` uses)", err=True)
    return key


def _params(set_: tuple[str, ...], params_file: tuple[Path, ...] | Path | None,
            variant: str = "literal"):
    from pneumpc.params import load_params, reading_params, with_overrides

    files = [params_file] if isinstance(params_file, Path) else list(params_file or ())
    base = reading_params(variant)
    for f in files:  # repeatable, merged left to right (SPEC 17.3)
        base = load_params(f, base=base)
    overrides = {}
    for item in set_:
        if "=" not in item:
            raise PneumpcInputError(f"--set {item!r} must look like KEY=VALUE, e.g. params.geometry.M=2.0")
        k, v = item.split("=", 1)
        overrides[_param_key(k.strip())] = v.strip()
    return with_overrides(base, overrides) if overrides else base


def _options(opts: tuple[str, ...], variant: str = "literal"):
    from pneumpc.params import _parse_scalar
    from pneumpc.plant import reading_options

    changes = {}
    for item in opts:
        if "=" not in item:
            raise PneumpcInputError(
                f"--option {item!r} must look like NAME=VALUE, e.g. thermal=true")
        k, v = item.split("=", 1)
        val = _parse_scalar(v.strip())
        if isinstance(val, int) and not isinstance(val, bool):
            val = float(val)
        changes[k.strip()] = val
    return reading_options(variant).replace(**changes)


@click.command("openloop")
@click.option("--circuit", type=click.Choice(["DPC", "VC"], case_sensitive=False), required=True,
              help="Which rig to simulate.")
@click.option("--schedule", required=True,
              help='Mode schedule, e.g. "M2:0.3,M1:1" (VC pump on: "M1:6.5:P").')
@click.option("--out", "out", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Output directory (timeseries.parquet, energy.json, openloop.png).")
@click.option("--csv", is_flag=True, help="Also write timeseries.csv.")
@click.option("--set", "set_", multiple=True, metavar="KEY=VALUE",
              help="Override a parameter, e.g. --set params.geometry.M=2.0 (repeatable; the "
                   "old form geometry.M=2.0 still works, with a deprecation note).")
@click.option("--params", "params_file", multiple=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Start from this TOML parameter file (repeatable: merged left to right).")
@click.option("--option", "opt", multiple=True, metavar="NAME=VALUE",
              help="Plant option, e.g. --option thermal=true --option sub_step_s=0.00025.")
@click.option("--init", "init", multiple=True, metavar="KEY=VALUE",
              help="Initial state for reset, e.g. --init pt=200000 --init y=0.05.")
@click.option("--no-plot", is_flag=True, help="Skip the PNG figure.")
@click.option("--variant", type=click.Choice(["rig", "rig-0.2", "literal"]), default="rig", show_default=True,
              help="Reading of the source for the rig parameters and plant options, as `pneumpc run "
                   "--variant` (SPEC 17.3): 'rig', the calibrated twin, or 'literal', the printed models. "
                   "--params, --set and --option apply after it.")
def openloop(circuit: str, schedule: str, out: Path, csv: bool, set_: tuple[str, ...],
             params_file: tuple[Path, ...], opt: tuple[str, ...], init: tuple[str, ...],
             no_plot: bool, variant: str) -> None:
    """Run a plant open loop through a fixed mode schedule and write its time series."""
    from pneumpc.params import _parse_scalar
    from pneumpc.plant import make_plant, run_open_loop

    params = _params(set_, params_file, variant)
    plant = make_plant(circuit, params, _options(opt, variant))
    initial = {}
    for item in init:
        if "=" not in item:
            raise PneumpcInputError(f"--init {item!r} must look like KEY=VALUE, e.g. pt=200000")
        k, v = item.split("=", 1)
        initial[k.strip()] = _parse_scalar(v.strip())
    res = run_open_loop(plant, schedule, initial=initial)
    paths = res.write(out, csv=csv)
    if not no_plot:
        fig = res.plot()
        fig.savefig(out / "openloop.png", dpi=120)
        paths.append(out / "openloop.png")
    click.echo(json.dumps({"energy_J": res.energy, "files": [str(p) for p in paths]}, indent=2))


@click.command("calibrate")
@click.option("--n-max", type=float, default=None,
              help="Speed normalisation bound [RPM] for the P_max search (default: params).")
@click.option("--n-tank", type=float, default=None,
              help="Tank polytropic index for the search (default: params).")
@click.option("--search/--no-search", default=True,
              help="Also search P_max minimising the worst residual (default: yes).")
@click.option("--set", "set_", multiple=True, metavar="KEY=VALUE",
              help="Override a parameter, e.g. --set params.pumps.A.n_max=3000 (repeatable).")
def calibrate(n_max: float | None, n_tank: float | None, search: bool,
              set_: tuple[str, ...]) -> None:
    """VC tank pre-charge (atmosphere -> 200 kPa, pump A) vs the published 6.43 s / 412.73 J."""
    from pneumpc.plant.calibration import calibrate_p_max, precharge

    params = _params(set_, None)
    out = {"current": precharge(params).to_dict()}
    if search:
        nm = params.pumps.A.n_max if n_max is None else n_max
        nt = params.gas.n_tank if n_tank is None else n_tank
        out["best"] = calibrate_p_max(nm, nt, params=params).to_dict()
    click.echo(json.dumps(out, indent=2))
