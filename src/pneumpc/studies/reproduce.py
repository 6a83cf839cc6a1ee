"""Run every experiment in parallel and write the reproduction report (SPEC 10.2).

:func:`reproduce` is what ``pneumpc reproduce`` calls. The experiments run
in worker processes (:class:`concurrent.futures.ProcessPoolExecutor`, one
per core by default), longest first; each writes its own run folder
``DIR/NAME/`` exactly as ``pneumpc run NAME --out DIR/NAME`` would. A
progress bar counts simulated samples across all workers.

Before anything is simulated, every run folder is checked: it must be
writable, and it must not hold another run unless ``force`` is given. A
folder that already holds a *complete* run of the *same* configuration is
reused (so re-running an interrupted ``reproduce`` only runs what is
missing); a folder with an unfinished (incomplete or failed) run of the same
configuration is run again; a failed one is first moved aside to
``DIR/NAME.failed-<UTC time>`` (diagnostic evidence). Any other existing run
stops ``reproduce`` before anything runs, unless ``force``; a run still being
written by a live process on this host stops it even with ``force``. The
configuration fingerprint includes the pneumpc version, so a run made by
other code is never reused. A failing experiment does not stop the
others; the report lists it.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue as _queue
import signal
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from pneumpc._version import __version__
from pneumpc.errors import PneumpcInputError
from pneumpc.experiments.config import ExperimentConfig, apply_overrides
from pneumpc.experiments.fingerprint import config_fingerprint
from pneumpc.runs.records import check_writable, finished_run, live_writer, move_aside, read_status
from pneumpc.experiments.registry import FULL_SET, QUICK_OVERRIDES, QUICK_SET, get_experiment
from pneumpc.runs.warmup import BAR_FORMAT, RunsBar, prepare_kernels

__all__ = ["reproduce", "reproduce_configs", "ReproduceSummary"]


@dataclass
class ReproduceSummary:
    """Outcome of :func:`reproduce`.

    Attributes
    ----------
    out_dir : Path
    ran, reused : list of str
        Experiments simulated now / taken from an earlier complete run.
    failed : dict
        Experiment -> error message.
    wall_time_s : float
        Wall-clock time of the whole reproduction [s].
    report : dict
        Paths written by :func:`pneumpc.report.build.build_report`.
    """

    out_dir: Path
    ran: list[str]
    reused: list[str]
    failed: dict[str, str]
    wall_time_s: float
    report: dict[str, Path]


def reproduce_configs(quick: bool = False, names: Sequence[str] | None = None,
                      variant: str | None = None,
                      params_file: str | Path | Sequence[str | Path] | None = None
                      ) -> list[ExperimentConfig]:
    """The configurations ``reproduce`` runs (``--quick``: the reduced set, long tests shortened;
    the full set adds the payload-robustness runs of the controller comparison, SPEC 14).

    ``variant`` (default: the registry's, ``"rig"``) is applied to every run;
    the rig parameters in ``params_file`` (``--params FILE``, TOML) replace
    those of every run (keys the file leaves out keep the run's value). Unless the variant is
    ``"literal"``, the published tests among the chosen ones also run under
    the literal reading, named ``NAME@literal`` (the report's "Literal
    reading" section).
    """
    import dataclasses

    from pneumpc.experiments.fidelity import PUBLISHED, SHORT_TESTS
    from pneumpc.report.fidelity import (
        EXTRA_SEEDS, OTHER_READINGS, literal_name, reading_name, seed_name,
    )

    chosen = list(names) if names else list(QUICK_SET if quick else FULL_SET)

    def with_params(cfg: ExperimentConfig) -> ExperimentConfig:
        from pneumpc.experiments.config import apply_params_files

        return apply_params_files(cfg, params_file)  # several files: merged left to right

    def make(n: str, var: str | None) -> ExperimentConfig:
        cfg = get_experiment(n)
        if var is not None:
            cfg = apply_overrides(cfg, {"variant": var})
        cfg = with_params(cfg)
        if quick and cfg.name in QUICK_OVERRIDES:
            cfg = apply_overrides(cfg, QUICK_OVERRIDES[cfg.name])
        return cfg

    out = [make(n, variant) for n in chosen]
    if not names and out:
        main = out[0].variant
        for cfg in list(out):
            if cfg.name in SHORT_TESTS:  # SPEC 16.4: each short test on three seeds
                for s in EXTRA_SEEDS:
                    out.append(dataclasses.replace(apply_overrides(cfg, {"seed": cfg.seed + s}),
                                                   name=seed_name(cfg.name, s)))
        # the other readings of the published tests beside the default one (not beside a
        # reading chosen with --variant, as before 0.3)
        for reading in (OTHER_READINGS if main == "rig" else ()):
            for cfg in list(out):
                if cfg.name in PUBLISHED:
                    name = (literal_name(cfg.name) if reading == "literal"
                            else reading_name(cfg.name, reading))
                    out.append(dataclasses.replace(make(cfg.name, reading), name=name))
    if not quick and not names:
        # the report's payload-robustness runs (SPEC 14, report/comparison.py)
        from pneumpc.report.comparison import payload_configs

        pl = payload_configs()
        if variant is not None:
            pl = [dataclasses.replace(apply_overrides(c, {"variant": variant}), name=c.name) for c in pl]
        pl = [with_params(c) for c in pl]
        out += pl
    return out


def _cost(cfg: ExperimentConfig) -> float:
    """Rough relative run time, to start the longest runs first."""
    c = cfg.controller  # the SPEC 14 baselines have no horizon: cheapest
    return cfg.n_steps * (1.0 + 0.2 * getattr(c, "Np", 0)) * (1.0 + 0.3 * max(0, getattr(c, "Nm", 3) - 3))


_PROGRESS_Q: Any = None  # set in each worker process by _init_worker


def _init_worker(q: Any) -> None:
    global _PROGRESS_Q
    _PROGRESS_Q = q


def _worker(cfg: ExperimentConfig, run_dir: str, force: bool, csv: bool,
            simulate: Callable[..., Any] | None) -> tuple[str, str, str]:
    """Run one experiment in a worker; returns (name, status, message)."""
    from pneumpc.runs.runner import run_experiment

    last = [0]

    def progress(done: int, total: int) -> None:
        if _PROGRESS_Q is not None:
            try:
                _PROGRESS_Q.put_nowait((cfg.name, done - last[0]))
            except Exception:  # noqa: BLE001 - progress display only
                pass
        last[0] = done

    try:
        out = run_experiment(cfg, run_dir, force=force, csv=csv, progress=progress, simulate=simulate)
        return cfg.name, "complete", f"{out.wall_time_s:.1f} s"
    except KeyboardInterrupt:
        # the record is saved and marked incomplete; this worker must not pick up more work
        os._exit(130)
    except Exception as exc:  # noqa: BLE001 - reported, the others go on
        return cfg.name, "failed", f"{type(exc).__name__}: {exc}"


def reproduce(
    out_dir: str | Path,
    *,
    quick: bool = False,
    jobs: int | None = None,
    force: bool = False,
    names: Sequence[str] | None = None,
    csv: bool = False,
    progress: bool = True,
    simulate: Callable[..., Any] | None = None,
    variant: str | None = None,
    params_file: str | Path | Sequence[str | Path] | None = None,
) -> ReproduceSummary:
    """Run the experiments and write ``DIR/report.md``, ``DIR/report.html``, tables and figures.

    Parameters
    ----------
    out_dir : path
        Output folder; one run folder per experiment is made inside.
    quick : bool
        Run the reduced set (PTest5, VTest6, shortened long tests).
    jobs : int, optional
        Worker processes (default: the number of cores). 1 runs in this process.
    force : bool
        Overwrite run folders that hold other runs.
    names : sequence of str, optional
        Run only these experiments.
    csv : bool
        Also write each run's ``timeseries.csv``.
    progress : bool
        Show a progress bar (tqdm, on stderr).
    simulate : callable, optional
        Replacement closed loop (tests); must be picklable when ``jobs > 1``.
    variant : {"rig", "literal"}, optional
        Reading of the source for every run (default: the registry's, "rig").
    params_file : path or sequence of paths, optional
        Rig parameters as TOML (several: merged left to right) (``pneumpc params --export``, the params.toml of
        ``pneumpc identify``): every run uses them; the report names the file
        and lists the values that differ from the defaults.
    """
    from pneumpc.report.build import build_report

    t0 = time.perf_counter()
    out = check_writable(out_dir)
    if variant is not None:
        from pneumpc.experiments.config import variant_values

        variant_values(variant)  # an unknown variant is an error before anything runs
    configs = reproduce_configs(quick, names, variant, params_file)
    jobs = max(1, int(jobs or os.cpu_count() or 1))

    # every folder checked before anything runs
    todo: list[ExperimentConfig] = []
    reused: list[str] = []
    conflicts: list[str] = []
    redo: set[str] = set()
    for cfg in configs:
        d = out / cfg.name
        check_writable(d)
        st = read_status(d)
        pid = live_writer(st)
        if st is None:
            todo.append(cfg)
        elif pid is not None:  # never touched, not even with force
            conflicts.append(f"{cfg.name} (running: process {pid} is still writing it)")
        elif not force and finished_run(d, config_fingerprint(cfg)) is not None:
            reused.append(cfg.name)
        elif force:
            todo.append(cfg)
        elif st.get("status") != "complete" and st.get("fingerprint") == config_fingerprint(cfg):
            todo.append(cfg)  # an unfinished run of the same configuration: run it again
            redo.add(cfg.name)
        else:
            same = st.get("fingerprint") == config_fingerprint(cfg)
            made_by = st.get("pneumpc_version")
            what = ("same configuration" if same else
                    f"made by pneumpc {made_by}" if made_by not in (None, __version__) else "other configuration")
            conflicts.append(f"{cfg.name} ({st.get('status')}, {what})")
    if conflicts:
        raise PneumpcInputError(
            f"{str(out)!r} already holds runs that reproduce would overwrite: {', '.join(conflicts)}; "
            "pass --force to overwrite them (never a run still being written), or choose another --out"
        )
    # a failed record is diagnostic evidence: moved aside (DIR/NAME.failed-<UTC time>), not deleted
    for cfg in todo:
        st = read_status(out / cfg.name)
        if st is not None and st.get("status") == "failed":
            move_aside(out / cfg.name, "failed")
            check_writable(out / cfg.name)

    todo.sort(key=_cost, reverse=True)
    total = sum(c.n_steps for c in todo)
    if todo and (simulate is None or (jobs > 1 and len(todo) > 1)):
        # compile once here, announced (D-P12); forked workers inherit the compiled code, and the
        # bar below starts after it, so its ETA is not drawn from samples simulated while compiling
        prepare_kernels(todo, echo=(lambda msg: print(msg, file=sys.stderr, flush=True)) if progress else None)
    bar = RunsBar(total=total, unit="sample", desc="reproduce", disable=not progress, dynamic_ncols=True,
                  bar_format=BAR_FORMAT)
    results: dict[str, tuple[str, str]] = {}
    try:
        if jobs == 1 or len(todo) <= 1:
            for cfg in todo:
                bar.set_postfix_str(cfg.name)
                name, status, msg = _run_inline(cfg, out, force or cfg.name in redo, csv, bar, simulate)
                results[name] = (status, msg)
                bar.runs_done += 1
                if status == "incomplete":
                    raise KeyboardInterrupt
        else:
            q = mp.Queue()
            pool = ProcessPoolExecutor(max_workers=min(jobs, len(todo)), initializer=_init_worker,
                                       initargs=(q,))
            try:
                futs: dict[Future, str] = {
                    pool.submit(_worker, cfg, str(out / cfg.name), force or cfg.name in redo, csv,
                                simulate): cfg.name
                    for cfg in todo
                }
                pending = set(futs)
                while pending:
                    done, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
                    _drain(q, bar)
                    for f in done:
                        name, status, msg = f.result()
                        results[name] = (status, msg)
                        bar.runs_done += 1
                    running = [futs[f] for f in pending if f.running()]
                    bar.set_postfix_str(",".join(running)[:60])
                _drain(q, bar)
            except BaseException:
                # interrupted: let running workers save their records (SIGINT -> incomplete),
                # drop the experiments not started yet
                procs = list((getattr(pool, "_processes", None) or {}).values())
                pool.shutdown(wait=False, cancel_futures=True)
                for p in procs:
                    try:
                        os.kill(p.pid, signal.SIGINT)
                    except OSError:
                        pass
                pool.shutdown(wait=True)
                raise
            pool.shutdown(wait=True)
            q.close()
    finally:
        bar.close()
        wall = time.perf_counter() - t0
        info = {
            "set": "quick (--quick)" if quick else "full",
            "jobs": jobs,
            "wall time": f"{wall:.0f} s",
        }
        if reused:
            info["reused from an earlier run"] = ", ".join(reused)
        interrupted = sys.exc_info()[0] is not None
        if interrupted:
            info["interrupted"] = "yes: the report shows what had finished"
        try:
            from pneumpc.report.comparison import is_payload

            # payload runs are read by the comparison section, not listed as experiments
            from pneumpc.report.fidelity import LITERAL_SUFFIX

            if params_file is not None:
                files = ([str(params_file)] if isinstance(params_file, (str, Path))
                         else [str(f) for f in params_file])
                listed = " + ".join(files)  # each file, in the order merged (SPEC 17.3)
                info["rig parameters"] = (f"{listed} ({_param_changes(configs[0].params)})"
                                          if configs else listed)
            lit = [c.name for c in configs if c.name.endswith(LITERAL_SUFFIX)]
            extra = [c.name for c in configs if "@" in c.name and c.name not in lit]
            main = [c.name for c in configs if not is_payload(c.name) and "@" not in c.name]
            report = build_report(out, main, info=info, literal=lit, extra=extra,
                                  variant=configs[0].variant if configs else "rig")
        except Exception:
            if not interrupted:
                raise
            report = {}  # do not mask the interruption with a report error
    failed = {n: m for n, (s, m) in results.items() if s != "complete"}
    ran = [n for n, (s, _) in results.items() if s == "complete"]
    return ReproduceSummary(out, ran, reused, failed, wall, report)


def _run_inline(cfg: ExperimentConfig, out: Path, force: bool, csv: bool, bar: Any,
                simulate: Callable[..., Any] | None) -> tuple[str, str, str]:
    from pneumpc.runs.runner import run_experiment

    last = [0]

    def progress(done: int, total: int) -> None:
        bar.update(done - last[0])
        last[0] = done

    try:
        o = run_experiment(cfg, out / cfg.name, force=force, csv=csv, progress=progress, simulate=simulate)
        return cfg.name, "complete", f"{o.wall_time_s:.1f} s"
    except KeyboardInterrupt:
        return cfg.name, "incomplete", "interrupted"
    except PneumpcInputError:
        raise
    except Exception as exc:  # noqa: BLE001
        return cfg.name, "failed", f"{type(exc).__name__}: {exc}"


def _drain(q: Any, bar: Any) -> None:
    n = 0
    while True:
        try:
            _, d = q.get_nowait()
        except (_queue.Empty, EOFError, OSError):
            break
        n += d
    if n:
        bar.update(n)


def _param_changes(params: Any) -> str:
    """The parameters that differ from the defaults, as ``key = value`` text."""
    from pneumpc.params import DEFAULT_PARAMS, field_info

    new = {r["key"]: r["value"] for r in field_info(params)}
    old = {r["key"]: r["value"] for r in field_info(DEFAULT_PARAMS)}
    diff = [f"{k} = {v}" for k, v in new.items() if old.get(k) != v]
    return "changes from the defaults: " + ", ".join(diff) if diff else "identical to the defaults"
