"""Run one experiment into a folder: time series, metrics, figures (SPEC 6, 7, 10.2).

:func:`run_experiment` is what ``pneumpc run`` calls:

1. the output folder is checked (writable; not holding another run unless
   ``force``) **before** anything is simulated;
2. the closed loop runs with a :class:`~pneumpc.runs.records.RunRecorder`
   as its ``on_sample`` hook, so the time series reaches the disk every
   few seconds of simulated time;
3. for VC the tank pre-charge time and energy go into ``status.json``
   (``init_time_s``, ``init_energy_J``) as soon as the pre-charge ends;
4. if the run is interrupted (Ctrl-C, SIGTERM, an exception) what was
   recorded is kept as ``timeseries.parquet``, metrics are computed over it
   where possible (with the pre-charge, if it had ended), and
   ``status.json`` and ``metrics.json`` say ``"incomplete"`` (or
   ``"failed"``) with the reason;
5. otherwise ``metrics.json``, ``timeseries.parquet`` (``.csv``) and the
   test figure are written and the status becomes ``"complete"``.
"""

from __future__ import annotations

import inspect
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import pandas as pd

from pneumpc.diagnosis import replay_alarms
from pneumpc.errors import PneumpcConfigError
from pneumpc.experiments.config import ExperimentConfig, config_to_toml
from pneumpc.experiments.fingerprint import config_fingerprint
from pneumpc.experiments.metrics import compute_metrics
from pneumpc.runs.records import RunRecorder, jsonable, prepare_run_dir, write_json, write_run

__all__ = ["run_experiment", "RunOutcome", "simulate_experiment", "write_json", "jsonable",
           "run_metrics", "run_alarms"]

ProgressFn = Callable[[int, int], None]


@dataclass
class RunOutcome:
    """What :func:`run_experiment` produced.

    Attributes
    ----------
    config : ExperimentConfig
    dir : Path
        The run folder.
    status : str
        ``"complete"`` (the only status a returned outcome has; an
        interrupted run raises after recording).
    metrics : dict
        The metrics.json content.
    timeseries : pandas.DataFrame
        The recorded time series.
    wall_time_s : float
        Wall-clock time of the run [s].
    """

    config: ExperimentConfig
    dir: Path
    status: str
    metrics: dict[str, Any]
    timeseries: pd.DataFrame
    wall_time_s: float

    def to_pandas(self) -> pd.DataFrame:
        """The recorded time series (closed-loop columns, SI units)."""
        return self.timeseries

    def plot(self) -> Any:
        """The test figure (:func:`pneumpc.runs.figures.plot_test`); never shown."""
        from pneumpc.runs.figures import plot_test

        return plot_test(self.timeseries, self.metrics, title=self.config.name)


# --------------------------------------------------------------------------
# the simulation
# --------------------------------------------------------------------------


def simulate_experiment(cfg: ExperimentConfig, *, on_sample: Callable[[dict], None] | None = None,
                        on_precharge: Callable[[float, float], None] | None = None) -> Any:
    """Build plant, controller (and the VC supervisor) for ``cfg`` and run the closed loop.

    Returns the closed loop's ``ClosedLoopResult`` (``.to_pandas()``,
    ``init_time_s``, ``init_energy_J``). ``on_precharge(time_s, energy_J)``
    is called when the VC tank pre-charge ends.
    """
    from pneumpc.experiments.build import build_closed_loop

    return build_closed_loop(cfg, on_sample=on_sample, on_precharge=on_precharge)


def _accepts(fn: Callable[..., Any], name: str) -> bool:
    """True if ``fn`` takes the keyword ``name`` (or ``**kwargs``)."""
    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):
        return False
    return any(p.name == name or p.kind is inspect.Parameter.VAR_KEYWORD for p in params)


def run_experiment(
    cfg: ExperimentConfig,
    out_dir: str | Path,
    *,
    force: bool = False,
    csv: bool = False,
    figures: bool = True,
    progress: ProgressFn | None = None,
    on_sample: Callable[[dict], None] | None = None,
    simulate: Callable[..., Any] | None = None,
    chunk_rows: int = 500,
) -> RunOutcome:
    """Run ``cfg`` and write its run folder (see the module docstring).

    Parameters
    ----------
    cfg : ExperimentConfig
        The experiment.
    out_dir : path
        The run folder (created if missing).
    force : bool
        Overwrite a run already in ``out_dir``.
    csv : bool
        Also write ``timeseries.csv``.
    figures : bool
        Write the test figure ``<name>.png``.
    progress : callable, optional
        ``progress(samples_done, samples_total)``, called every 50 samples.
    on_sample : callable, optional
        Extra per-sample hook (after the recorder).
    simulate : callable, optional
        ``simulate(cfg, on_sample=...) -> ClosedLoopResult``; the default
        builds the real plant and controller (tests inject fakes).
    chunk_rows : int
        Samples per Parquet part.

    Raises
    ------
    PneumpcInputError
        If ``out_dir`` cannot be written or holds a run (without ``force``),
        before anything is simulated.
    KeyboardInterrupt, Exception
        Whatever stopped the simulation, after the record was saved and
        marked incomplete.
    """
    run_dir = prepare_run_dir(out_dir, force=force)
    fp = config_fingerprint(cfg)
    rec = RunRecorder(run_dir, experiment=cfg.name, fingerprint=fp, chunk_rows=chunk_rows)
    total = cfg.n_steps
    rec.start(config_to_toml(cfg), circuit=cfg.circuit, n_steps=total, overrides=list(cfg.overrides))
    sim = simulate or simulate_experiment

    def hook(row: dict) -> None:
        rec.on_sample(row)
        if on_sample is not None:
            on_sample(row)
        if progress is not None and rec.samples % 50 == 0:
            progress(rec.samples, total)

    precharge: dict[str, float] = {}

    def on_precharge(time_s: float, energy_J: float) -> None:
        precharge.update(init_time_s=float(time_s), init_energy_J=float(energy_J))
        rec.update(**precharge)  # on disk before tracking starts

    kwargs: dict[str, Any] = {"on_sample": hook}
    if _accepts(sim, "on_precharge"):
        kwargs["on_precharge"] = on_precharge
    t0 = time.perf_counter()
    try:
        result = sim(cfg, **kwargs)
    except BaseException as exc:
        kind = "incomplete" if isinstance(exc, (KeyboardInterrupt, SystemExit)) else "failed"
        reason = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"{type(exc).__name__}: {exc}"
        df = rec.close(kind, reason=reason, csv=csv, wall_time_s=time.perf_counter() - t0)
        _partial_metrics(cfg, df, run_dir, reason, kind, precharge)
        raise
    wall = time.perf_counter() - t0
    if progress is not None:
        progress(total, total)
    rec.close("incomplete", reason="simulation finished; writing metrics", csv=False, wall_time_s=wall)
    df = result.to_pandas()
    df.to_parquet(run_dir / "timeseries.parquet", index=False)  # the result is authoritative
    if csv:
        df.to_csv(run_dir / "timeseries.csv", index=False)
    metrics = write_run(run_dir, cfg, run_metrics(cfg, df, result), status="complete",
                        wall_time_s=wall)
    if figures:
        from pneumpc.runs.figures import plot_test, save_figure

        save_figure(plot_test(df, metrics, title=cfg.name), run_dir / f"{cfg.name}.png")
    rec.update(status="complete", reason="")
    return RunOutcome(cfg, run_dir, "complete", metrics, df, wall)


def run_metrics(cfg: ExperimentConfig, df: pd.DataFrame, result: Any = None,
                precharge: dict[str, float] | None = None,
                alarms: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """The SPEC 7 / 10.3 metrics of a recorded run of ``cfg`` (what metrics.json holds,
    before the status and configuration keys are added).

    ``result`` (a ``ClosedLoopResult``) or ``precharge`` supply the VC
    pre-charge time and energy. ``alarms`` (SPEC 20): the live fault
    detector's (the rig loop); None: the detector replayed over the recorded
    readings and commands (:func:`run_alarms`).
    """
    pre = precharge or {}
    init_t = float(getattr(result, "init_time_s", pre.get("init_time_s", 0.0)) or 0.0)
    init_e = float(getattr(result, "init_energy_J", pre.get("init_energy_J", 0.0)) or 0.0)
    m = compute_metrics(
        df,
        experiment=cfg.name,
        circuit=cfg.circuit,
        n_patterns=cfg.n_patterns,
        init_time_s=init_t,
        init_energy_J=init_e,
        init_in_totals=cfg.init_in_totals,
        rules=cfg.metrics,
        Ts=float(cfg.params.timing.Ts),
        idle_s=cfg.idle_s,
        profile=cfg.profile,  # SPEC 17.1: a user trajectory's dwells and cycles
    )
    m["long"] = cfg.long
    m["description"] = cfg.description
    m["overrides"] = list(cfg.overrides)
    if alarms is None:
        alarms, err = run_alarms(cfg, df)
        if err:
            m["alarms_error"] = err
    m["alarms"] = alarms
    return m


def run_alarms(cfg: ExperimentConfig, df: pd.DataFrame) -> tuple[list[dict[str, Any]] | None, str]:
    """``(alarms, error)``: the fault detector of SPEC 20 replayed over a run's readings and
    commands (equal to the live detector where it took no degrade or safe reaction, D-DG2);
    ``(None, why)`` if the packaged thresholds do not cover the circuit or the record cannot be
    replayed (a partial record); the metrics are written either way."""
    need = ("y_m", "pa_Pa", "pb_Pa", "mode")
    missing = [c for c in need if c not in df.columns]
    if missing:
        return None, f"the record lacks {', '.join(missing)}: no fault detection replayed"
    try:
        al = replay_alarms(cfg.circuit, {c: df[c].to_numpy() for c in df.columns},
                           params=cfg.params)
    except PneumpcConfigError as exc:
        return None, str(exc)
    except Exception as exc:  # noqa: BLE001 - the detector's verdict never costs a run its metrics
        return None, f"fault detection replay failed: {type(exc).__name__}: {exc}"
    return [a.to_dict() for a in al], ""


def _partial_metrics(cfg: ExperimentConfig, df: pd.DataFrame, run_dir: Path, reason: str,
                     status: str, precharge: dict[str, float]) -> None:
    """Metrics over what an interrupted run recorded (best effort; never raises).

    ``status`` is the one written to ``status.json`` (``"incomplete"`` or
    ``"failed"``); ``precharge`` holds the VC pre-charge time and energy if
    the pre-charge had ended.
    """
    try:
        if len(df) < 2:
            return
        write_run(run_dir, cfg, run_metrics(cfg, df, precharge=precharge), status=status,
                  reason=reason)
    except Exception:  # noqa: BLE001 - the record itself is what matters
        pass
