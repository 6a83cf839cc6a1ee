"""The "compiling kernels (first run only)" stage and an honest progress bar (issue 18, D-P12).

On a cold clone numba compiles the plant's and the controllers' kernels on their first call
(a minute or two on 2 cores, see the README). Before that stage was explicit, the progress bar
of ``pneumpc reproduce`` and ``pneumpc run`` sat at 0 % while a worker compiled, and tqdm's rate
estimate turned the few samples simulated meanwhile into an ETA of tens of hours.

* :func:`prepare_kernels` builds each distinct (circuit, controller kind) of the runs and runs
  three samples of each closed loop, so every kernel is compiled (and cached) before the progress
  bar starts; forked workers inherit the compiled code. When
  :func:`pneumpc._numba_cache.cold_kernels` finds kernels with nothing valid in numba's cache and
  the loops are not ready within :data:`ANNOUNCE_AFTER_S`, the stage is announced and timed.
* :class:`RunsBar` is the progress bar: its ETA comes from the samples completed since the bar
  started (after the compile stage), and it shows none until the first run has finished and 5 %
  of the samples are done.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from typing import Any, Callable, Sequence

from tqdm import tqdm

from pneumpc._numba_cache import cold_kernels
from pneumpc.closedloop import simulate_closed_loop
from pneumpc.experiments.build import make_parts
from pneumpc.experiments.config import ExperimentConfig, controller_kind

__all__ = ["prepare_kernels", "RunsBar", "BAR_FORMAT", "ANNOUNCE_AFTER_S"]

#: the stage is announced when some kernel is cold and the closed loops are not ready after this [s]
ANNOUNCE_AFTER_S = 2.0

#: progress bar layout: the ETA field is :class:`RunsBar`'s own
BAR_FORMAT = "{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} samples [{elapsed}, {eta_text}{postfix}]"


def prepare_kernels(configs: Sequence[ExperimentConfig],
                    echo: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Compile (or load from numba's cache) the kernels the runs of ``configs`` need.

    Parameters
    ----------
    configs : sequence of ExperimentConfig
        The runs about to start; one closed loop of three samples runs per distinct
        (circuit, controller kind).
    echo : callable, optional
        Receives the stage's messages (``"compiling kernels (first run only): ..."`` and the
        time it took) when some kernel is cold and the closed loops are not ready after
        :data:`ANNOUNCE_AFTER_S`; nothing is said when they load from the cache.

    Returns
    -------
    dict
        ``compiled`` (kernels compiled now, ``module.function``), ``seconds`` (time of the stage
        [s]), ``announced`` (the messages were given) and ``failed`` (error text of a closed loop
        that could not be built or run, else ""; best effort: the real runs report it).
    """
    t0 = time.perf_counter()
    parts, errors = [], []
    seen: set[tuple[str, str]] = set()
    for cfg in configs:
        key = (cfg.circuit, controller_kind(cfg.controller))
        if key in seen:
            continue
        seen.add(key)
        try:
            parts.append(make_parts(dataclasses.replace(cfg, n_patterns=0)))
        except Exception as exc:  # noqa: BLE001 - the run itself reports it
            errors.append(f"{type(exc).__name__}: {exc}")
    # kernels with nothing valid on disk; some of them are only ever inlined into others (the model
    # kernels of pneumpc.models.inline) and so never cached, which is why the stage is announced
    # only when the closed loops below also take longer than ANNOUNCE_AFTER_S
    cold = set(cold_kernels())

    def _warm() -> None:
        for plant, ctrl, sup, sp in parts:
            try:
                simulate_closed_loop(plant, ctrl, sp, n_steps=3, supervisor=sup)
            except Exception as exc:  # noqa: BLE001
                errors.append(f"{type(exc).__name__}: {exc}")

    worker = threading.Thread(target=_warm, name="pneumpc-kernels", daemon=True)
    worker.start()
    worker.join(ANNOUNCE_AFTER_S if cold else None)
    announced = worker.is_alive() and echo is not None
    if announced:
        echo("compiling kernels (first run only): numba compiles the plant's and the controllers' "
             "kernels and caches them; this takes a minute or two, later runs load them in seconds")
    worker.join()
    compiled = sorted(cold - set(cold_kernels()))
    dt = time.perf_counter() - t0
    if announced:
        echo(f"kernels compiled in {dt:.0f} s ({len(compiled)} compiled and cached)")
    return {"compiled": compiled, "seconds": dt, "announced": announced, "failed": "; ".join(errors)}


class RunsBar(tqdm):
    """A tqdm bar over simulated samples whose ETA is honest (D-P12).

    The ETA is ``(total - n) x elapsed / n`` (the mean rate since the bar started, not tqdm's
    smoothed instantaneous rate) and is shown only once ``runs_done >= 1`` and 5 % of the samples
    are done; before that the field says why there is none. Runs differ in cost per sample, so
    the ETA is an estimate that improves as runs finish. Use with ``bar_format=BAR_FORMAT``.
    """

    #: finished runs (the caller counts them)
    runs_done: int = 0
    #: share of the samples needed before an ETA is given
    MIN_SHARE = 0.05

    @property
    def format_dict(self) -> dict[str, Any]:  # tqdm's documented hook for extra bar_format fields
        d = super().format_dict
        n, total, elapsed = d.get("n", 0), d.get("total") or 0, d.get("elapsed", 0.0)
        if total and n >= total:
            d["eta_text"] = "done"
        elif self.runs_done >= 1 and total and n >= self.MIN_SHARE * total and elapsed > 0:
            d["eta_text"] = "ETA ~" + tqdm.format_interval((total - n) * elapsed / n)
        else:
            d["eta_text"] = "ETA after the first run"
        return d
