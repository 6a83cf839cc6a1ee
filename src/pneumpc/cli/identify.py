"""``pneumpc identify``: fit the SPEC 8 procedures to rig data (SPEC 10.2).

Each sub-command reads a CSV or Parquet time series (SI units, one row per
sample, uniform sampling) and writes to ``--out DIR``:

* ``params.json``  -- the fitted numbers and fit statistics;
* ``params.toml``  -- the same parameters as the matching section of
  ``SystemParams`` (``pneumpc.params.load_params`` reads it; keys left out
  keep their defaults);
* ``fit.png``      -- the fit against the data.

``pneumpc identify twin LOG --circuit C --fit KEYS --out DIR`` calibrates
twin configuration keys to a closed-loop log (SPEC 15,
:mod:`pneumpc.ident.twin`); it also writes ``config.toml`` (every fitted
key, for ``pneumpc run NAME --config``).

``pneumpc identify simulate KIND --out FILE`` writes a simulated data set
of the SPEC 6.4 experiment (with the published parameters) in the format
the matching procedure reads.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import click

from pneumpc.errors import PneumpcInputError

__all__ = ["identify"]


def _clean(obj: Any) -> Any:
    """JSON-safe copy: NaN/inf become null, NumPy scalars become Python numbers."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if hasattr(obj, "item") and not isinstance(obj, (str, bytes)):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _write(out: Path, report: dict[str, Any], params: dict[str, Any], fit: Any, what: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import tomli_w

    out.mkdir(parents=True, exist_ok=True)
    (out / "params.json").write_text(json.dumps(_clean(report), indent=2, allow_nan=False) + "\n")
    (out / "params.toml").write_text(
        f"# {what}: fitted by `pneumpc identify`; load with pneumpc.params.load_params\n"
        + tomli_w.dumps(_clean(params)))
    fig = fit.plot()
    fig.savefig(out / "fit.png", dpi=110)
    plt.close(fig)
    click.echo(f"wrote {out / 'params.json'}, {out / 'params.toml'}, {out / 'fit.png'}")


def _ints(text: str, name: str) -> tuple[int, ...]:
    try:
        vals = tuple(int(v) for v in text.replace(" ", "").split(",") if v != "")
    except ValueError:
        raise PneumpcInputError(f"{name} must be comma-separated integers, e.g. '1,2'; got {text!r}") from None
    return vals


_data_arg = click.argument("data", type=click.Path(dir_okay=False, path_type=Path))
_out_opt = click.option("--out", "out", required=True, type=click.Path(file_okay=False, path_type=Path),
                        help="Directory for params.json, params.toml and fit.png.")


@click.group("identify")
def identify() -> None:
    """Fit the models of SPEC 2 to measured (or simulated) rig data (SPEC 8).

    DATA is a CSV or Parquet file, SI units, one row per sample, uniform
    sampling; see docs/identification.md for the columns of each procedure.
    """


@identify.command("valve")
@_data_arg
@_out_opt
@click.option("--volume", type=float, default=574e-6, show_default=True,
              help="Receiver tank volume including tubes [m^3].")
@click.option("--train", "train", default="1,2", show_default=True, help="Cycles used for fitting.")
@click.option("--val", "val", default="3", show_default=True, help="Cycles used for validation ('' for none).")
@click.option("--charge-name", default="CV1", show_default=True, type=click.Choice(["CV1", "CV2"], case_sensitive=False),
              help="Which charge valve was tested (TOML section).")
@click.option("--exhaust-name", default="EV1", show_default=True, type=click.Choice(["EV1", "EV2"], case_sensitive=False),
              help="Which exhaust valve was tested (TOML section).")
def valve_cmd(data: Path, out: Path, volume: float, train: str, val: str, charge_name: str,
              exhaust_name: str) -> None:
    """Charge and exhaust valve: C_choked, C_unchoked, b.

    Columns: time_s, p_supply_Pa, p_receiver_Pa, charge, exhaust (0/1).
    """
    from pneumpc.ident.valve import fit_valve_pair

    fit = fit_valve_pair(data, volume=volume, train_cycles=_ints(train, "--train"),
                         val_cycles=_ints(val, "--val"), charge_name=charge_name,
                         exhaust_name=exhaust_name)
    for role in ("charge", "exhaust"):
        f = getattr(fit, role)
        click.echo(f"{role:8s} {getattr(fit, role + '_name')}: C_choked {f.params.c_choked:.4g}, "
                   f"C_unchoked {f.params.c_unchoked:.4g} m^3/(s Pa), b {f.params.b:.2f}; RMSPE "
                   f"train {f.rmspe_train_kPa:.2f} kPa, val {f.rmspe_val_kPa:.2f} kPa")
    _write(out, fit.to_dict(), fit.to_params_dict(), fit, "valves")


@identify.command("arx")
@_data_arg
@_out_opt
@click.option("--pump", default="A", show_default=True, type=click.Choice(["A", "B"], case_sensitive=False),
              help="Which pump's motor (TOML section).")
@click.option("--orders", default=None, help="Fix na,nb,delay (e.g. '2,1,2') instead of selecting them.")
@click.option("--max-na", default=4, show_default=True, type=click.IntRange(1, 10))
@click.option("--max-nb", default=3, show_default=True, type=click.IntRange(1, 10))
@click.option("--max-delay", default=5, show_default=True, type=click.IntRange(0, 50))
@click.option("--val-fraction", default=0.3, show_default=True, type=float,
              help="Trailing fraction of the record used for validation.")
@click.option("--estimator", default="oe", show_default=True,
              type=click.Choice(["oe", "iv", "ls"], case_sensitive=False),
              help="oe: output error (least squares on the simulation error, holds under speed-sensor "
                   "noise); iv: instrumental variables; ls: the SPEC 8 one-step least squares "
                   "(biased under output noise).")
def arx_cmd(data: Path, out: Path, pump: str, orders: str | None, max_na: int, max_nb: int,
            max_delay: int, val_fraction: float, estimator: str) -> None:
    """Motor speed ARX: orders, delay, coefficients, k-step fit percentages.

    Columns: time_s, setpoint_rpm, speed_rpm. params.json names the estimator that ran.
    """
    from pneumpc.ident.arx import fit_arx

    fixed = None
    if orders is not None:
        fixed = _ints(orders, "--orders")
        if len(fixed) != 3:
            raise PneumpcInputError(f"--orders takes three integers na,nb,delay; got {orders!r}")
    fit = fit_arx(data, orders=fixed, na_range=range(1, max_na + 1), nb_range=range(1, max_nb + 1),
                  delay_range=range(0, max_delay + 1), validation_fraction=val_fraction,
                  estimator=estimator.lower())
    p = fit.params
    click.echo(f"ARX ({fit.estimator}) na={fit.na}, nb={fit.nb}, delay={p.delay}: a={list(p.a)}, "
               f"b={list(p.b)}; FP " + ", ".join(f"{k}-step {v:.1f} %" for k, v in fit.fp.items())
               + f", simulation {fit.fp_sim:.1f} %")
    _write(out, fit.to_dict(), fit.to_params_dict(pump.upper()), fit, f"pump {pump.upper()} motor ARX")


@identify.command("pump")
@_data_arg
@_out_opt
@click.option("--pump", default="A", show_default=True, type=click.Choice(["A", "B"], case_sensitive=False),
              help="Which pump (TOML section).")
@click.option("--tank-volume", type=float, default=2.0e-3, show_default=True,
              help="Volume the pump fills, tank plus tubes [m^3].")
@click.option("--kappa", type=float, default=None,
              help="Polytropic index of the fixed-volume relation, 1 (isothermal) to 1.4 "
                   "(adiabatic) (default: gas.n_tank = 1).")
@click.option("--n-max", type=float, default=None, help="Speed normalisation bound [RPM] (default: data max).")
@click.option("--pressure-bounds", default=None, help="P_min,P_max [Pa] (default: the data's range).")
@click.option("--power-max", type=float, default=None, help="Power normalisation bound [W] (default: data max).")
@click.option("--validation", "validation", default=None, type=click.Path(dir_okay=False, path_type=Path),
              help="A second pump test record for the 10-step prediction errors "
                   "(default: the training record, in-sample).")
def pump_cmd(data: Path, out: Path, pump: str, tank_volume: float, kappa: float | None,
             n_max: float | None, pressure_bounds: str | None, power_max: float | None,
             validation: Path | None) -> None:
    """Pump flow and power surfaces with their normalisation bounds.

    Columns: time_s, speed_rpm, p_tank_Pa, power_W.
    """
    from pneumpc.ident.pump import fit_pump

    pb = None
    if pressure_bounds is not None:
        try:
            pb = tuple(float(v) for v in pressure_bounds.split(","))
        except ValueError:
            pb = ()
        if len(pb) != 2:
            raise PneumpcInputError(f"--pressure-bounds takes two numbers MIN,MAX in Pa; got {pressure_bounds!r}")
    fit = fit_pump(data, tank_volume=tank_volume, pump=pump.upper(), kappa=kappa, n_max=n_max,
                   pressure_bounds=pb, power_max=power_max, validation_data=validation)
    where = "in-sample" if fit.prediction_in_sample else "validation record"
    click.echo(f"pump {pump.upper()}: 10-step pressure prediction ({where}) MEANAE {fit.meanae_kPa:.3f} kPa, "
               f"MAXAE {fit.maxae_kPa:.3f} kPa; surface RMSE {fit.flow_rmse_kg_s:.3g} kg/s, "
               f"{fit.power_rmse_W:.3g} W")
    _write(out, fit.to_dict(), fit.to_params_dict(pump.upper()), fit, f"pump {pump.upper()} surfaces")


@identify.command("friction")
@_data_arg
@_out_opt
@click.option("--mass", type=float, default=None, help="Moving mass [kg] (default: geometry.M = 1 kg).")
@click.option("--force-estimate", default="triangular", show_default=True,
              type=click.Choice(["triangular", "lowpass", "spec"]),
              help="How F_f = F_p - M yddot is formed (docs/identification.md).")
@click.option("--shift", "shift", default=1, show_default=True, type=click.IntRange(0, 5),
              help="Shift the pressures this many samples earlier (sensor lag, SPEC 8).")
@click.option("--pressure-filter-hz", type=float, default=None,
              help="Invert a first-order RC filter of this corner in front of the pressure sensors "
                   "(5 for the rig of SPEC 3; then usually --shift 0).")
def friction_cmd(data: Path, out: Path, mass: float | None, force_estimate: str, shift: int,
                 pressure_filter_hz: float | None) -> None:
    """Static friction envelope and dynamic friction surfaces.

    Columns: time_s, y_m, pa_Pa, pb_Pa.
    """
    from pneumpc.ident.friction import fit_friction

    fit = fit_friction(data, mass=mass, force_estimate=force_estimate, shift_samples=shift,
                       pressure_filter_hz=pressure_filter_hz)
    click.echo(f"friction: static RMSE {fit.static_rmse_N:.2f} N, dynamic RMSE {fit.dynamic_pos_rmse_N:.2f} N "
               f"(v > 0), {fit.dynamic_neg_rmse_N:.2f} N (v < 0); motion from pressures "
               f"{fit.validation_rmse_mm:.2f} mm RMS")
    _write(out, fit.to_dict(), fit.to_params_dict(), fit, "friction")


def _pairs(items: tuple[str, ...], opt: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = str(item).partition("=")
        if not sep or not key.strip():
            raise PneumpcInputError(f"{opt} {item!r} is not KEY=VALUE")
        out[key.strip()] = value.strip()
    return out


@identify.command("twin")
@click.argument("log", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--circuit", required=True, type=click.Choice(["DPC", "VC"], case_sensitive=False),
              help="Which twin replays the log.")
@click.option("--fit", "fit_keys", required=True,
              help="Comma-separated keys to fit, params.* or plant.*, e.g. "
                   "params.geometry.M,plant.friction_scale,params.geometry.V_a0.")
@_out_opt
@click.option("--config", "config_file", type=click.Path(dir_okay=False, path_type=Path),
              help="The run's config.toml (variant and options of the twin); fitted keys still "
                   "start at the defaults.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="Fixed setting of the twin, e.g. plant.pump_command_path=stacked. Repeatable.")
@click.option("--bounds", "bounds", multiple=True, metavar="KEY=LO:HI",
              help="Bounds of a fitted key in SI (default: docs/identification.md). Repeatable.")
@click.option("--max-nfev", type=click.IntRange(1, 100000), default=None,
              help="Cap on optimiser evaluations (default 100 per key + 100).")
@click.option("--latency", "latency", default="estimate", show_default=True, metavar="estimate|config|N",
              help="Loop latency: estimate it from the log (params.timing.d_hw that fits best), keep "
                   "the configured one, or set d_hw = N samples.")
@click.option("--latency-jitter/--no-latency-jitter", "latency_jitter", default=None,
              help="Also find which commands acted one sample later than the latency (a rig that "
                   "samples its outputs at its own phase). Default: with --latency estimate.")
@click.option("--precharge-s", type=float, default=None,
              help="VC: the logged run's tank pre-charge duration [s] (default: init_time_s of the "
                   "metrics.json next to LOG, else until the replayed tank reads 200 kPa).")
@click.option("--position-residual", "position", default="increment", show_default=True,
              type=click.Choice(["increment", "absolute"]),
              help="Fit the position's increments per sample (v_m_s; a hold that stuck a little "
                   "apart is not paid for all its length) or the absolute position (y_m).")
def twin_cmd(log: Path, circuit: str, fit_keys: str, out: Path, config_file: Path | None,
             sets: tuple[str, ...], bounds: tuple[str, ...], max_nfev: int | None,
             latency: str, latency_jitter: bool | None, precharge_s: float | None,
             position: str) -> None:
    """Calibrate the twin to a closed-loop log (SPEC 15).

    LOG is the timeseries.parquet of `pneumpc run` / `pneumpc rig run` or a CSV with the
    same columns (t_s, y_m, pa_Pa, pb_Pa, mode; VC also pt_Pa, pump_on). The logged
    commands are replayed through the twin and the --fit keys fitted to the logged
    position and pressures. Writes params.json (fitted values with uncertainties,
    residuals per channel), params.toml (the params.* keys: `pneumpc run NAME --params`),
    config.toml (every fitted key: `pneumpc run NAME --config`) and fit.png.
    """
    import tomli_w

    from pneumpc.ident.twin import fit_twin

    bnd: dict[str, tuple[float, float]] = {}
    for key, text in _pairs(bounds, "--bounds").items():
        lo, sep, hi = text.partition(":")
        try:
            bnd[key] = (float(lo), float(hi))
        except ValueError:
            sep = ""
        if not sep:
            raise PneumpcInputError(f"--bounds {key}={text!r} must be LO:HI, two numbers, e.g. 0.5:5")
    fit = fit_twin(log, circuit.upper(), fit_keys, config=config_file, overrides=_pairs(sets, "--set"),
                   bounds=bnd, max_nfev=max_nfev, precharge_s=precharge_s,
                   latency=_latency(latency), latency_jitter=latency_jitter, position=position)
    for k in fit.keys:
        click.echo(f"{k} = {fit.fitted[k]:.6g} +- {fit.std[k]:.2g} (start {fit.start[k]:.6g})")
    click.echo("residual RMS: " + ", ".join(
        f"{ch} {r['rms_start']:.3g} -> {r['rms']:.3g} {r['unit']}" + ("" if r["fitted"] else " (not fitted)")
        for ch, r in fit.residuals.items())
        + f"; {fit.replays} replays, {fit.elapsed_s:.1f} s")
    noise = [f"{ch} {r['rms_over_noise']:.2g}x ({r['noise']:.3g} Pa)" for ch, r in fit.residuals.items()
             if r["fitted"] and math.isfinite(r.get("rms_over_noise", math.nan))]
    if noise:
        click.echo("fitted residual over the log's sensor noise: " + ", ".join(noise))
    if fit.circuit == "VC":
        click.echo(f"pre-charge: {fit.precharge['source']}")
    j = fit.to_dict()
    if j["clock_slip_rows"] or j["overrun_rows_read_as_M1"]:
        click.echo(f"rig log: {len(j['clock_slip_rows'])} clock slip(s) of rig_k ({j['rows_not_compared']} "
                   f"rows not compared), {len(j['overrun_rows_read_as_M1'])} overrun row(s) replayed "
                   f"as M1")
    lat = fit.latency
    if lat:
        click.echo(f"latency: command to effect {lat['delay_samples']} samples ({lat['delay_ms']:g} ms): "
                   f"{lat['key']} = {lat['value']} ({lat['method']}; configured {lat['start']})")
        if "late_commands" in lat:
            click.echo(f"late commands: {lat['late_commands']} of {lat['switches']} switches acted one "
                       f"sample later ({lat['delay_samples'] + 1} samples)")
    for w in fit.warnings:
        click.echo(f"warning: {w}", err=True)
    _write(out, fit.to_dict(), fit.to_params_dict(), fit, f"{fit.circuit} twin calibration")
    (out / "config.toml").write_text(
        f"# {fit.circuit} twin calibration: every fitted key; use with "
        f"pneumpc run NAME --config {out / 'config.toml'}\n" + tomli_w.dumps(_clean(fit.to_config_dict())))
    click.echo(f"wrote {out / 'config.toml'}")


def _latency(text: str) -> "str | int":
    t = str(text).strip().lower()
    if t in ("estimate", "config"):
        return t
    try:
        v = int(t)
    except ValueError:
        v = -1
    if v < 0:
        raise PneumpcInputError(f"--latency {text!r} must be 'estimate', 'config' or an integer "
                                f"d_hw >= 0 [samples]")
    return v


@identify.command("simulate")
@click.argument("kind", type=click.Choice(["valve", "pump", "arx", "friction"]))
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Output file, .csv or .parquet.")
@click.option("--which", default="A", show_default=True, type=click.Choice(["A", "B"], case_sensitive=False),
              help="valve: pair A (CV1/EV1) or B (CV2/EV2); pump/arx: pump A or B.")
@click.option("--seed", default=0, show_default=True, type=int)
@click.option("--speed-noise", default="equation", show_default=True,
              type=click.Choice(["equation", "output"]),
              help="pump/arx: 5 RPM white noise as ARX equation noise, or on the measured speed only "
                   "(a speed encoder, SPEC 15).")
@click.option("--source", default="dvmpc", show_default=True,
              type=click.Choice(["dvmpc", "plant", "simple"]),
              help="friction data: 'dvmpc' = SPEC 6.4 (eight DVMPC3V runs on VCPlant), 'plant' = "
                   "VCPlant with a simple on/off exciter, 'simple' = the built-in cylinder "
                   "simulation (no RC filters).")
def simulate_cmd(kind: str, out: Path, which: str, seed: int, speed_noise: str, source: str) -> None:
    """Write a simulated SPEC 6.4 experiment (published parameters) in the procedure's format."""
    from pneumpc.ident import experiments as ex
    from pneumpc.ident._data import write_table

    w = which.upper()
    hint = ""
    if kind == "valve":
        d = ex.simulate_valve_test(*ex.VALVE_PAIRS[w], seed=seed)
        cn, en = ex.VALVE_PAIRS[w]
        hint = f"; fit it with --charge-name {cn} --exhaust-name {en}"
    elif kind == "pump":
        d = ex.simulate_pump_prbs(w, seed=seed, speed_noise=speed_noise)
    elif kind == "arx":
        d = ex.simulate_pump_prbs(w, seed=seed, stop_pressure=float("inf"), speed_noise=speed_noise)
        d = ex.SimulatedData(d.frame[["time_s", "setpoint_rpm", "speed_rpm"]], d.truth, d.description)
    elif source == "dvmpc":
        d = ex.simulate_friction_runs_dvmpc(seed=seed)
        d = ex.SimulatedData(d.frame[["run", "time_s", "y_m", "pa_Pa", "pb_Pa"]], d.truth, d.description)
        hint = "; fit it with --pressure-filter-hz 5 --shift 0 (the plant's RC filters)"
    elif source == "plant":
        d = ex.simulate_friction_runs_plant(seed=seed)
        d = ex.SimulatedData(d.frame[["time_s", "y_m", "pa_Pa", "pb_Pa"]], d.truth, d.description)
        hint = "; fit it with --pressure-filter-hz 5 --shift 0 (the plant's RC filters)"
    else:
        d = ex.simulate_friction_runs(seed=seed)
        d = ex.SimulatedData(d.frame[["time_s", "y_m", "pa_Pa", "pb_Pa"]], d.truth, d.description)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_table(d.frame, out)
    click.echo(f"wrote {out} ({len(d.frame)} rows): {d.description}{hint}")
