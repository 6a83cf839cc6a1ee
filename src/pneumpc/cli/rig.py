"""``pneumpc rig {serve,run,faults,registers,calibrate-detector}`` (SPEC 13, 20).

Bad values (URL, port in use, unreachable rig, fault spec, fault target)
raise :class:`~pneumpc.errors.PneumpcInputError`: exit status 2 with a
message that names the value and the fix (``pneumpc.cli.main``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

__all__ = ["rig"]

_LOCAL = ("127.0.0.1", "localhost", "::1")


def _circuit_cfg(circuit: str):
    from pneumpc.experiments.registry import get_experiment
    from pneumpc.rig.campaign import REFERENCE

    return get_experiment(REFERENCE[circuit])


def _load_map(path: Path | None):
    """The register map of ``--map FILE`` (SPEC 17.2), or None for the default."""
    if path is None:
        return None
    from pneumpc.rig.registers import load_map

    return load_map(path)


def _status_line(st: dict) -> str:
    """The once-a-second status line of ``rig run`` (SPEC 17.2)."""
    if st["phase"] == "precharge":
        return f"  pre-charge: pt = {st['pt_Pa'] * 1e-3:7.1f} kPa  overruns {st['overruns']}"
    head = "  moving to start:" if st["phase"] == "move" else " "
    return (f"{head} t = {st['t_s']:6.2f} s  yd = {st['setpoint_m'] * 1e3:7.2f} mm  y = "
            f"{st['position_m'] * 1e3:7.2f} mm  e = {st['error_m'] * 1e3:+7.2f} mm  M{st['mode']}  "
            f"overruns {st['overruns']}")


_MAP_OPTION = click.option(
    "--map", "map_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
    help="Register map (TOML; SPEC 17.2): device id, sensor registers with type, address, words, "
         "order, scale, offset; output coils; optional e-stop input. Default: the virtual rig's "
         "(`pneumpc rig registers --export FILE` writes it).")


@click.group("rig")
def rig() -> None:
    """Run a rig: virtual rig over Modbus TCP, real-time loop, faults (SPEC 13)."""


@rig.command("serve")
@click.option("--circuit", type=click.Choice(["DPC", "VC"], case_sensitive=False), required=True)
@click.option("--host", default="127.0.0.1", show_default=True,
              help="Address to bind. Modbus TCP has no authentication: anything but 127.0.0.1 lets "
                   "anyone who reaches it drive the valves.")
@click.option("--port", type=int, default=5020, show_default=True, help="TCP port.")
@click.option("--fault", "faults", multiple=True, metavar="KIND:TARGET:START_S[:DURATION_S[:VALUE]]",
              help="Fault to inject (times from the controller's first write). Repeatable.")
@click.option("--watchdog-ms", type=float, default=100.0, show_default=True,
              help="Every output off when no coil write arrives for this long [ms].")
@click.option("--delay-samples", type=click.IntRange(min=0), default=None,
              help="Output delay of the twin [samples] (default: timing.d_hw).")
@_MAP_OPTION
def serve(circuit: str, host: str, port: int, faults: tuple[str, ...], watchdog_ms: float,
          delay_samples: int | None, map_file: Path | None) -> None:
    """Serve the CIRCUIT's digital twin in real time as a Modbus TCP rig (device id 1)."""
    from pneumpc.errors import PneumpcInputError
    from pneumpc.rig.faults import parse_faults
    from pneumpc.rig.server import RigServer, serve_forever

    circuit = circuit.upper()
    if not 1 <= port <= 65535:
        raise PneumpcInputError(f"--port {port} must be 1..65535")
    fl = parse_faults(faults, circuit)
    cfg = _circuit_cfg(circuit)
    regmap = _load_map(map_file)
    if host not in _LOCAL:
        click.echo(f"warning: binding {host}: Modbus TCP has no authentication; anyone who can "
                   f"reach {host}:{port} can switch the valves and pumps", err=True)
    srv = RigServer(circuit, cfg.params, cfg.plant, host=host, port=port, faults=fl,
                    watchdog_s=watchdog_ms * 1e-3, delay_samples=delay_samples, seed=cfg.seed,
                    regmap=regmap)
    click.echo(f"virtual {circuit} rig on modbus://{host}:{port} (device id {srv.regmap.device_id}"
               f"{', map ' + str(map_file) if map_file else ''}), watchdog "
               f"{watchdog_ms:g} ms" + (f", faults: {', '.join(f.spec for f in fl)}" if fl else "")
               + "; Ctrl-C stops it", err=True)
    from pneumpc.cli.run import _sigterm_as_interrupt

    try:
        with _sigterm_as_interrupt():
            serve_forever(srv, echo=lambda s: click.echo(s, err=True))
    except KeyboardInterrupt:
        click.echo("stopped: every output off", err=True)


@rig.command("run")
@click.argument("name")
@click.option("--io", "io_spec", required=True, metavar="sim|modbus://HOST:PORT",
              help="The rig: the twin in-process (sim) or a Modbus TCP rig.")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Run folder (metrics.json with `loop`, timeseries.parquet, figure).")
@click.option("--duration", type=float, default=None, help="Tracking duration [s] (default: the experiment's).")
@click.option("--fault", "faults", multiple=True, metavar="KIND:TARGET:START_S[:DURATION_S[:VALUE]]",
              help="Fault to inject (sim: any kind; modbus: sensor and link faults -- inject actuator "
                   "faults with `rig serve --fault`). Repeatable.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="As `pneumpc run --set`. Repeatable.")
@click.option("--trajectory", "trajectory", metavar="FILE",
              help="Setpoint profile (CSV t_s,y_m or TOML [trajectory], SPEC 17.1), as `pneumpc run "
                   "--trajectory`; --duration may shorten it.")
@click.option("--force", is_flag=True, help="Overwrite a run already in --out.")
@click.option("--csv", is_flag=True, help="Also write timeseries.csv.")
@click.option("--reaction", "reactions", multiple=True, metavar="KIND[:TARGET]=ACTION",
              help="Fault detector reaction (alarm, degrade, safe), e.g. stuck-open:EV1=safe "
                   "(defaults: docs/diagnosis.md). Repeatable.")
@click.option("--no-diagnosis", is_flag=True, help="Run without the fault detector (SPEC 20).")
@click.option("--live", is_flag=True,
              help="Serve the dashboard's live page while the run goes (SPEC 18; needs the dashboard "
                   "extra). The loop never waits for it: samples it cannot take are dropped.")
@click.option("--live-host", default="127.0.0.1", show_default=True,
              help="Address of the live dashboard. Anything but loopback lets whoever reaches it watch "
                   "the run and read the results beside --out.")
@click.option("--live-port", type=int, default=8050, show_default=True,
              help="HTTP port of the live dashboard (0: any free port).")
@click.option("--allow-stop", is_flag=True,
              help="With --live: a stop button (outputs off, the run ends, its record kept), guarded by "
                   "a token printed at start.")
@_MAP_OPTION
@click.option("--move-to-start", is_flag=True,
              help="If the carriage is not at the setpoint's start (rig.start_tolerance_m), move it "
                   "there first: the controller on a slow ramp (rig.move_speed_m_s), timeout "
                   "rig.move_timeout_s, outputs off on failure. Without it the run refuses (exit 2).")
@click.option("--quiet", is_flag=True, help="No status line every second.")
def run(name: str, io_spec: str, out: Path, duration: float | None, faults: tuple[str, ...],
        sets: tuple[str, ...], force: bool, csv: bool, reactions: tuple[str, ...],
        no_diagnosis: bool, live: bool, live_host: str, live_port: int, allow_stop: bool,
        map_file: Path | None, move_to_start: bool, quiet: bool,
        trajectory: str | None = None) -> None:
    """Run experiment NAME's controller on a rig at Ts = 10 ms against absolute deadlines."""
    from pneumpc.cli.run import _resolve, _sigterm_as_interrupt, _summary
    from pneumpc.diagnosis import parse_reactions
    from pneumpc.errors import PneumpcInputError
    from pneumpc.runs.records import prepare_run_dir
    from pneumpc.rig.faults import parse_faults
    from pneumpc.rig.io import open_io
    from pneumpc.rig.runner import run_on_rig

    cfg = _resolve(name, None, sets, trajectory=trajectory)
    fl = parse_faults(faults, cfg.circuit)
    if duration is not None and not duration > 0:
        raise PneumpcInputError(f"--duration {duration!r} must be > 0 s")
    if allow_stop and not live:
        raise PneumpcInputError("--allow-stop needs --live (the stop button is on the live page)")
    react = parse_reactions(reactions)
    io = open_io(io_spec, cfg.circuit, cfg.params, cfg.plant, faults=fl, seed=cfg.seed,
                 regmap=_load_map(map_file))
    prepare_run_dir(out, force=force)
    child = publisher = None
    if live:
        child, publisher = _start_live(cfg, io_spec, out, live_host, live_port, allow_stop)

    def on_alarm(a) -> None:  # the status line of a fault (SPEC 20)
        click.echo(f"  ALARM t = {a.t_s:.2f} s: {a.kind}:{a.target} ({a.residual} residual, "
                   f"{a.test} test) -> {a.action}", err=True)

    try:
        with _sigterm_as_interrupt():
            r = run_on_rig(cfg, io, out, duration_s=duration, force=True, csv=csv, faults=fl,
                           diagnosis=not no_diagnosis, reactions=react, on_alarm=on_alarm,
                           live=publisher, move_to_start=move_to_start,
                           on_status=None if quiet else
                           (lambda st: click.echo(_status_line(st), err=True)))
        if publisher is not None:
            publisher.last_end = {"status": r.status, "reason": r.reason}
    except KeyboardInterrupt:
        click.echo(f"interrupted: outputs off; the samples so far are in {out}/timeseries.parquet",
                   err=True)
        if publisher is not None:
            publisher.last_end = {"status": "incomplete", "reason": "interrupted"}
        raise
    finally:
        if child is not None:
            _stop_live(child, publisher)
    m = r.metrics
    if "rmse_mm" in m:
        for line in _summary(m):
            click.echo(line)
    lp = m["loop"]
    click.echo(f"  loop: period median {lp['period_ms']['median']:.3f} ms, p99 "
               f"{lp['period_ms']['p99']:.3f} ms; I/O p99 {lp['io_ms']['p99']:.3f} ms; overruns "
               f"{lp['overruns']} ({100 * lp['overrun_fraction']:.2f} %); I/O errors {lp['io_errors']}; "
               f"{lp['scheduling']}")
    al = m.get("alarms")
    if al is not None:
        click.echo("  alarms: " + ("none" if not al else "; ".join(
            f"{a['kind']}:{a['target']} at {a['t_s']:.2f} s -> {a['action']}" for a in al)))
    if m.get("stopped"):
        sp = m["stopped"]
        click.echo(f"  STOPPED at t = {sp['time_s']:.2f} s ({sp['phase']}): {sp['reason']}; every "
                   f"output off, the samples up to there kept", err=True)
    if publisher is not None:
        lv = m.get("live", {})
        click.echo(f"  live: {lv.get('sent', 0)} datagrams sent, {lv.get('dropped', 0)} dropped")
    click.echo(f"wrote {out} ({r.status}{': ' + r.reason if r.reason else ''})")
    if r.status != "complete":
        sys.exit(1)


def _start_live(cfg, io_spec: str, out: Path, host: str, port: int, allow_stop: bool):
    """The live dashboard in its own process (D-W2) and the loop's publisher to it."""
    import secrets

    from pneumpc.errors import PneumpcInputError

    try:
        import starlette  # noqa: F401
        import uvicorn  # noqa: F401
    except ImportError as exc:
        raise PneumpcInputError(f"--live needs the 'dashboard' extra ({exc.name} is missing): "
                                "pip install 'pneumpc[dashboard]'") from None
    from pneumpc.dashboard.server import is_loopback, start_child
    from pneumpc.rig.live import LivePublisher

    if not is_loopback(host):
        click.echo(f"warning: binding {host}: anyone who can reach {host} can watch this run and read "
                   f"the runs beside {out}", err=True)
    token = secrets.token_urlsafe(16) if allow_stop else None
    child = start_child([Path(out).resolve().parent], host=host, port=port, token=token)
    pub = LivePublisher(child.live_port, token=token)
    pub.info(experiment=cfg.name, circuit=cfg.circuit, io=io_spec, out=str(out),
             Ts=float(cfg.params.timing.Ts), allow_stop=allow_stop)
    if token:
        click.echo(f"stop token: {token}")
    click.echo(f"live dashboard: {child.url}#/live")
    return child, pub


def _stop_live(child, pub) -> None:
    """Tell the page how the run ended, give it a moment to show it, end the server."""
    import time

    if pub is not None:
        time.sleep(0.3)                 # the last samples first
        pub.end(**(pub.last_end or {"status": "ended", "reason": ""}))
        time.sleep(1.0)
        pub.close()
    child.stop()


@rig.command("faults")
@click.option("--circuit", type=click.Choice(["DPC", "VC"], case_sensitive=False), required=True)
@click.option("--out", "out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Folder for faults.json, faults.md, faults.html and one run folder per fault.")
@click.option("--duration", type=float, default=4.0, show_default=True, help="Tracking time per run [s].")
@click.option("--watchdog-ms", type=float, default=100.0, show_default=True)
def faults(circuit: str, out: Path, duration: float, watchdog_ms: float) -> None:
    """Fault campaign: every kind on the virtual rig over Modbus TCP; faults.json + summary."""
    from pneumpc.errors import PneumpcInputError
    from pneumpc.rig.campaign import run_campaign

    if not 2.5 <= duration <= 60:
        raise PneumpcInputError(f"--duration {duration:g} s must be within 2.5..60 s (faults start "
                                f"1 s into tracking and last 1.5 s)")
    doc = run_campaign(circuit.upper(), out, duration_s=duration, watchdog_s=watchdog_ms * 1e-3,
                       echo=lambda s: click.echo(s))
    ok = all(e["survived"] and e["data_complete"] for e in doc["faults"])
    click.echo(f"wrote {out}/faults.json, faults.md, faults.html ({len(doc['faults'])} faults, "
               f"{len(doc['kinds'])} kinds; {'all survived' if ok else 'SOME FAILED'})")
    if not ok:
        sys.exit(1)


@rig.command("registers")
@click.option("--export", "export", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the map as a TOML file for --map (edit addresses, types and scales to fit "
                   "your I/O module).")
@_MAP_OPTION
def registers(export: Path | None, map_file: Path | None) -> None:
    """Print the Modbus map (the virtual rig's, or --map FILE's): coils, input registers,
    scaling, units; or --export it as TOML."""
    from pneumpc.errors import PneumpcInputError
    from pneumpc.rig.registers import DEFAULT_MAP, OUTPUT_KEYS, map_to_toml

    m = _load_map(map_file) or DEFAULT_MAP
    if export is not None:
        try:
            export.write_text(map_to_toml(m))
        except OSError as exc:
            raise PneumpcInputError(f"--export {str(export)!r}: cannot write it ({exc.strerror or exc})"
                                    ) from None
        click.echo(f"wrote {export} (edit it, then `pneumpc rig run ... --map {export}`)")
        return
    click.echo(f"device id {m.device_id}; coils read/write (FC 1, 5, 15); input registers (FC 4); "
               f"SI = raw * scale + offset")
    click.echo("coils: " + ", ".join(f"{a} {k}" for k, a in zip(OUTPUT_KEYS, m.outputs) if a >= 0)
               + " (VC: pump_A is the tank pump, pump_B unused)")
    click.echo("no reading: int16 -32768, uint16 65535, int32 -2147483648, uint32 0xFFFFFFFF, "
               "float32 NaN")
    click.echo(f"{'addr':>5}  {'words':>5}  {'type':<7}  {'order':<6}  {'scale':>8}  {'offset':>7}  "
               f"name: meaning")
    for s in m.sensors:
        click.echo(f"{s.address:>5}  {s.words:>5}  {s.type:<7}  {s.order:<6}  {s.scale:>8g}  "
                   f"{s.offset:>7g}  {s.name}: {s.doc}")
    if m.estop is not None:
        e = m.estop
        click.echo(f"e-stop: {e.source} {e.address}" + (f" bit {e.bit}" if e.source ==
                   "input_register" else "") + f", active {'high' if e.active else 'low'}")
    else:
        click.echo("e-stop: none (add an [estop] table to the map)")


@rig.command("calibrate-detector")
@click.option("--circuit", type=click.Choice(["DPC", "VC", "both"], case_sensitive=False),
              default="both", show_default=True)
@click.option("--seeds", default="0,1,2", show_default=True,
              help="Measurement-noise seeds of the published tests (comma-separated).")
@click.option("--no-long", is_flag=True, help="Leave out the long tests (quicker; fewer samples).")
@click.option("--no-payload", is_flag=True, help="Leave out the payload runs (0.5-2 kg).")
@click.option("--out", "out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Thresholds file to write (default: the packaged pneumpc/diagnosis/thresholds.json).")
def calibrate_detector_cmd(circuit: str, seeds: str, no_long: bool, no_payload: bool,
                           out: Path | None) -> None:
    """Set the fault detector's thresholds from fault-free simulated runs (SPEC 20).

    Re-run it after the twin's default reading changes; it prints the
    false-alarm bound the thresholds were designed for.
    """
    from pneumpc.errors import PneumpcInputError
    from pneumpc.studies.diagnosis import PACKAGED_THRESHOLDS, calibrate_detector, write_thresholds

    try:
        sd = tuple(int(s) for s in seeds.split(",") if s.strip())
    except ValueError:
        raise PneumpcInputError(f"--seeds {seeds!r} must be integers separated by commas, "
                                f"e.g. 0,1,2") from None
    if not sd:
        raise PneumpcInputError("--seeds needs at least one seed, e.g. 0,1,2")
    path = out if out is not None else PACKAGED_THRESHOLDS
    for c in (("DPC", "VC") if circuit.lower() == "both" else (circuit.upper(),)):
        th, cfgs, _ = calibrate_detector(c, seeds=sd, long=not no_long, payload=not no_payload,
                                         echo=lambda s: click.echo(s, err=True))
        write_thresholds(th, path)
        click.echo(f"{c}: {th.runs} fault-free runs, {th.samples} samples "
                   f"({th.samples * 0.01 / 3600:.3f} h); runs with an alarm after calibration: "
                   f"{', '.join(th.extra.get('runs_with_alarms', [])) or 'none'}; designed false-alarm "
                   f"rate <= {th.false_alarm_bound_per_hour:.3g} per hour (rule of three, 95 %)")
    click.echo(f"wrote {path}")
