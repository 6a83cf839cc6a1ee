"""Run many experiments on Dask distributed, resumably (SPEC 12).

The engine ships :class:`~pneumpc.experiments.config.ExperimentConfig`
objects (a few KB, pickled) to the workers and builds plant and controller
inside the task (DESIGN 5). Every run has a folder ``DIR/runs/<fingerprint>/``
whose ``metrics.json`` the *worker* writes atomically the moment the run
ends, so a study killed at any point keeps every completed run, and a rerun
of the same study finds them by fingerprint and simulates nothing again.
The fingerprint (:func:`~pneumpc.experiments.fingerprint.config_fingerprint`)
covers the whole configuration and a hash of the source code that shapes
results, so a run made by other code is never reused.

A run that raises is recorded with its error (``status = "failed"``) and
does not stop the others; it is retried when the study is run again.

Execution: :func:`dask_client` gives a local cluster of single-threaded
worker processes (one per core by default) or connects to an existing
scheduler (``tcp://host:port``, failing within 10 s if it cannot be
reached). The numba caches are warmed in this process before any worker
starts (:func:`warm_numba`), so the workers load compiled kernels instead of
compiling them concurrently.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import pandas as pd

from pneumpc.errors import PneumpcInputError
from pneumpc.runs.records import write_run

__all__ = ["RunTask", "run_task", "dask_client", "warm_numba", "warm_workers", "execute",
           "metric_row", "prepare_study_dir", "write_table", "ExecutionStats"]

#: file names inside a study folder
STUDY_JSON = "study.json"
RUNS = "runs"


@dataclass(frozen=True)
class RunTask:
    """One run to make: its configuration, folder and whether to keep the time series."""

    cfg: Any
    run_dir: str
    timeseries: bool = False


def _dwells_unsettled(m: dict[str, Any]) -> int:
    return sum(1 for f in m.get("sse_flags", []) if f == "#")


def metric_row(m: dict[str, Any]) -> dict[str, Any]:
    """The results-table metric columns (:data:`pneumpc.studies.spec.METRIC_COLUMNS`) of a
    metrics.json dict (a failed run: NaN metrics, its status and error)."""
    e = m.get("energy_J") or {}
    solve = m.get("solve_time_ms") or {}

    def num(v: Any) -> float:
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan

    return {
        "rmse_mm": num(m.get("rmse_mm")),
        "mae_mm": num(m.get("mae_mm")),
        "msse_mm": num(m.get("msse_mm")),
        "mos_mm": num(m.get("mos_mm")),
        "energy_system_J": num(e.get("system")),
        "stalled": bool(m.get("stalled", False)),
        "status": str(m.get("status", "failed")),
        "energy_pump_J": num(e.get("pump")),
        "energy_valve_J": num(e.get("valve")),
        "start_time_s": num(m.get("start_time_s")),
        "settling_time_s": num(m.get("settling_time_s")),
        "mode_switches": num(m.get("mode_switches")),
        "switches_per_s": num(m.get("switches_per_s")),
        "unsettled_dwells": float(_dwells_unsettled(m)) if "sse_flags" in m else math.nan,
        "solve_p99_ms": num(solve.get("p99")),
        "init_energy_J": num(m.get("init_energy_J", 0.0)),
        "error": str(m.get("reason", "")) if m.get("status") == "failed" else "",
        "sim_time_s": num(m.get("sim_time_s")),
        "task_time_s": num(m.get("task_time_s")),
    }


def run_task(task: RunTask) -> dict[str, Any]:
    """Simulate one run and write its ``metrics.json`` (executed on a worker).

    Never raises for a failing simulation: the error is written to the run's
    ``metrics.json`` (``status = "failed"``) and returned in the row.
    """
    from pneumpc.runs.runner import run_metrics, simulate_experiment

    t0 = time.perf_counter()
    cfg = task.cfg
    run_dir = Path(task.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    try:
        ts = time.perf_counter()
        result = simulate_experiment(cfg)
        sim = time.perf_counter() - ts
        df = result.to_pandas()
        m, status, reason = run_metrics(cfg, df, result), "complete", None
        if task.timeseries:
            df.to_parquet(run_dir / "timeseries.parquet", index=False)
        extra = {"sim_time_s": sim}
    except Exception as exc:  # noqa: BLE001 - recorded, the study goes on
        m, status, reason, extra = {}, "failed", f"{type(exc).__name__}: {exc}", {}
    m = write_run(run_dir, cfg, m, status=status, reason=reason, **extra,
                  task_time_s=time.perf_counter() - t0)
    return metric_row(m)


# --------------------------------------------------------------------------- Dask


def warm_numba(cfgs: Sequence[Any]) -> float:
    """Compile (or load from cache) every kernel ``cfgs`` need, in this process [s].

    One very short closed loop per (circuit, solver) pair: the plant kernel,
    the prediction and the solver are compiled and their caches written once,
    before any worker starts (parallel cache writes are a known numba crash
    source).
    """
    from pneumpc.experiments.config import apply_overrides
    from pneumpc.runs.runner import simulate_experiment

    t0 = time.perf_counter()
    seen: set[tuple[str, str]] = set()
    for cfg in cfgs:
        key = (cfg.circuit, getattr(cfg.controller, "solver", type(cfg.controller).__name__))
        if key in seen:
            continue
        seen.add(key)
        try:
            # the 1.5 s standard step compiles what any setpoint needs (a trajectory file would
            # run its whole length here, SPEC 17.1)
            simulate_experiment(apply_overrides(cfg, {"n_patterns": 0, "trajectory.file": ""}))
        except Exception:  # noqa: BLE001 - the real run will record the error
            pass
    return time.perf_counter() - t0


def _warm_set(cfgs: Sequence[Any]) -> list[Any]:
    """One configuration per (circuit, solver) pair: what :func:`warm_numba` compiles."""
    seen: dict[tuple[str, str], Any] = {}
    for cfg in cfgs:
        key = (cfg.circuit, getattr(cfg.controller, "solver", type(cfg.controller).__name__))
        seen.setdefault(key, cfg)
    return list(seen.values())


def _warm_worker(cfgs: Sequence[Any]) -> float:
    """Import the run code and load the compiled kernels in this worker process [s]."""
    t0 = time.perf_counter()
    import pneumpc.runs.runner  # noqa: F401 - the imports run_task needs
    from pneumpc.experiments.fingerprint import source_fingerprint

    source_fingerprint()  # hashes the package source once per process (cached)
    warm_numba(cfgs)
    return time.perf_counter() - t0


def warm_workers(client: Any, cfgs: Sequence[Any]) -> float:
    """Prepare every worker before the runs start: imports, source hash, numba kernels [s].

    Without it the first task on each worker pays these (about a second), which
    shows up as idle workers at the start of the study. One worker per host is
    warmed at a time (on a remote machine with a cold cache the first one
    compiles and writes the cache, so no two processes write it at once), then
    the others of each host together.
    """
    t0 = time.perf_counter()
    warm = _warm_set(cfgs)
    by_host: dict[str, list[str]] = {}
    for addr, info in client.scheduler_info().get("workers", {}).items():
        by_host.setdefault(str(info.get("host", addr)), []).append(addr)
    for addrs in by_host.values():
        client.run(_warm_worker, warm, workers=addrs[:1])
    rest = [a for addrs in by_host.values() for a in addrs[1:]]
    if rest:
        client.run(_warm_worker, warm, workers=rest)
    return time.perf_counter() - t0


@contextlib.contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None,
                connect_timeout_s: float = 10.0,
                prepare: Callable[[], Any] | None = None) -> Iterator[Any]:
    """A ``distributed.Client``: a local cluster, or the scheduler at ``scheduler``.

    Parameters
    ----------
    workers : int, optional
        Local worker processes (one thread each); default: one per core.
    scheduler : str, optional
        Address of an existing scheduler, e.g. ``tcp://127.0.0.1:8786``.
    connect_timeout_s : float
        How long to try to reach ``scheduler`` [s].
    prepare : callable, optional
        Called once before the work starts: after connecting to ``scheduler``
        (so an unreachable one fails fast), before a local cluster's workers
        start (so they find warm numba caches).

    Raises
    ------
    PneumpcInputError
        Bad ``workers``, a malformed address, or a scheduler that cannot be reached.
    """
    try:
        from distributed import Client, LocalCluster
    except ImportError:  # pragma: no cover - the [studies] extra is missing
        raise PneumpcInputError(
            "studies need Dask distributed: pip install 'pneumpc[studies]' (or '.[all]')") from None
    if scheduler is not None and workers is not None:
        raise PneumpcInputError("give either --workers N (a local cluster) or --scheduler "
                                "ADDRESS (an existing one), not both")
    if scheduler is not None:
        if not isinstance(scheduler, str) or "://" not in scheduler:
            raise PneumpcInputError(
                f"--scheduler {scheduler!r} is not an address; give e.g. tcp://127.0.0.1:8786 "
                "(the address `dask scheduler` prints)")
        try:
            client = Client(scheduler, timeout=f"{connect_timeout_s}s")
        except (OSError, TimeoutError) as exc:
            raise PneumpcInputError(
                f"cannot reach the Dask scheduler at {scheduler} within {connect_timeout_s:g} s "
                f"({type(exc).__name__}); start one with `dask scheduler` and workers with "
                f"`dask worker {scheduler}`, or leave out --scheduler for a local cluster") from None
        try:
            if prepare is not None:
                prepare()
            yield client
        finally:
            client.close()
        return
    n = (os.cpu_count() or 1) if workers is None else workers
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise PneumpcInputError(f"--workers {workers!r} must be an integer >= 1")
    if prepare is not None:
        prepare()
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=":0", silence_logs=logging.ERROR)  # no fixed port
    client = Client(cluster)
    try:
        yield client
    finally:
        with contextlib.suppress(Exception):
            client.close()
        with contextlib.suppress(Exception):
            cluster.close()


@dataclass
class ExecutionStats:
    """Timing of one :func:`execute` call."""

    submitted: int = 0
    completed: int = 0
    failed: int = 0
    compute_wall_s: float = 0.0      # first submission to last result [s]
    interrupted: bool = False


def execute(client: Any, tasks: Sequence[RunTask],
            on_result: Callable[[int, dict[str, Any]], None],
            progress: Callable[[int, int], None] | None = None) -> ExecutionStats:
    """Run ``tasks`` on ``client``'s workers; ``on_result(index, row)`` as each finishes.

    A task whose worker died is recorded as failed (its folder's
    ``metrics.json`` written here). Ctrl-C cancels what has not finished,
    marks the stats ``interrupted`` and re-raises after the finished results
    have been handed to ``on_result``.
    """
    from distributed import as_completed

    stats = ExecutionStats(submitted=len(tasks))
    if not tasks:
        return stats
    t0 = time.perf_counter()
    futures = client.map(run_task, list(tasks), pure=False)
    index = {f.key: i for i, f in enumerate(futures)}
    done = 0
    try:
        for fut in as_completed(futures):
            i = index[fut.key]
            try:
                row = fut.result()
            except Exception as exc:  # noqa: BLE001 - the worker died or the task was lost
                row = _record_lost(tasks[i], exc)
            stats.completed += 1
            stats.failed += row["status"] != "complete"
            on_result(i, row)
            done += 1
            if progress is not None:
                progress(done, len(tasks))
    except KeyboardInterrupt:
        stats.interrupted = True
        with contextlib.suppress(Exception):
            client.cancel([f for f in futures if not f.done()])
        raise
    finally:
        stats.compute_wall_s = time.perf_counter() - t0
    return stats


def _record_lost(task: RunTask, exc: BaseException) -> dict[str, Any]:
    reason = f"task lost ({type(exc).__name__}: {exc})"
    try:
        Path(task.run_dir).mkdir(parents=True, exist_ok=True)
        m = write_run(task.run_dir, task.cfg, {}, status="failed", reason=reason)
    except OSError:
        m = {"experiment": task.cfg.name, "circuit": task.cfg.circuit, "complete": False,
             "status": "failed", "reason": reason}
    return metric_row(m)


# --------------------------------------------------------------------------- folders


def prepare_study_dir(out: str | Path, identity: dict[str, Any]) -> Path:
    """Create or reopen a study folder; refuse one that holds a different study.

    Raises
    ------
    PneumpcInputError
        ``out`` is a file, cannot be written, holds another study (other
        experiments, keys or kind), or holds files that are not a study's.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise PneumpcInputError(f"--out {str(out)!r} is a file; give a folder")
    sj = out / STUDY_JSON
    if sj.exists():
        try:
            old = json.loads(sj.read_text()).get("identity")
        except ValueError:
            old = None
        if old != identity:
            raise PneumpcInputError(
                f"--out {str(out)!r} holds a different study ({json.dumps(old)}), not this one "
                f"({json.dumps(identity)}); choose another folder or delete that one")
    elif out.exists() and any(p.name not in (RUNS,) for p in out.iterdir()):
        raise PneumpcInputError(f"--out {str(out)!r} is not empty and holds no study; choose an "
                                "empty or new folder")
    try:
        (out / RUNS).mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise PneumpcInputError(f"--out {str(out)!r} cannot be written: {exc}") from None
    return out


def write_table(df: pd.DataFrame, path: Path) -> None:
    """Write ``df`` as Parquet atomically (a reader never sees half a table)."""
    tmp = path.with_name(path.name + ".tmp")
    df.to_parquet(tmp, index=False)
    tmp.replace(path)

