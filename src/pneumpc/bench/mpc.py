"""QP solve times of the conventional MPC baseline (SPEC 19; part of ``pneumpc bench``).

For each circuit and horizon N, one closed-loop run of the standard 7.5 s
test on the simulated plant with the registry's ``DPC-MPC`` / ``VC-MPC``
settings (``controller.horizon = N``) records, for every sample, the wall
time of the OSQP solve (``last_solve.qp_ms``: the warm-started solve the
controller really made, data update excluded), the ADMM iterations, and
the whole control law (``solve_ms``: linearisation, discretisation, data
update and solve). Timings are wall clock on a possibly shared machine
(the benchmark records the load average beside them); to separate the
solver from pre-emption by other jobs, the recorded QPs (data and warm
start of every sample) are then replayed in order ``repeats`` times on a
fresh OSQP workspace and the best time per QP is reported as
``best_of_repeats_*`` (as the DVMPC rows do). The ADMM iterations are the
deterministic part of the cost (``median_iter``, ``p99_iter``, ``max_iter``);
``capped`` counts the solves that stopped at ``qp_max_iter`` (each one a
fallback to M1, D-B11), and every row carries the 1-minute load average
before and after its run (``loadavg_before`` / ``loadavg_after``).
"""

from __future__ import annotations

import os
import time
from typing import Any, Callable

import numpy as np

__all__ = ["MPC_HORIZONS", "MPC_QUICK_HORIZONS", "mpc_benchmark"]

#: prediction horizons of the benchmark [samples] (issue 20)
MPC_HORIZONS: tuple[int, ...] = (10, 20, 40)
MPC_QUICK_HORIZONS: tuple[int, ...] = (10, 20)


def _stats(x: np.ndarray) -> dict[str, float]:
    if x.size == 0:
        return {"median_ms": float("nan"), "p99_ms": float("nan"), "max_ms": float("nan")}
    return {"median_ms": float(np.median(x)), "p99_ms": float(np.percentile(x, 99)),
            "max_ms": float(np.max(x))}


def mpc_benchmark(*, circuits: tuple[str, ...] = ("DPC", "VC"),
                  horizons: tuple[int, ...] = MPC_HORIZONS, n_steps: int = 750, repeats: int = 3,
                  log: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """One row per (circuit, horizon): QP and law solve-time statistics [ms] and iterations.

    Returns rows with ``circuit, horizon, solver ("osqp"), median_ms, p99_ms,
    max_ms`` (the QP), ``law_median_ms, law_p99_ms, law_max_ms`` (the whole
    law), ``best_of_repeats_{median,p99,max}_ms`` (the replay), ``solves,
    failures, capped, median_iter, p99_iter, max_iter, rmse_mm`` (the run's own
    tracking, for context), ``loadavg_before, loadavg_after`` (1-minute load
    average [-]).
    """
    from pneumpc.closedloop import simulate_closed_loop
    from pneumpc.experiments.build import make_parts
    from pneumpc.experiments.config import apply_overrides
    from pneumpc.experiments.registry import get_experiment

    say = log or (lambda s: None)
    rows: list[dict[str, Any]] = []
    for circuit in circuits:
        for h in horizons:
            cfg = apply_overrides(get_experiment(f"{circuit}-MPC"), {"controller.horizon": int(h)})
            plant, ctrl, sup, setpoint = make_parts(cfg)
            qp: list[float] = []
            law: list[float] = []
            it: list[int] = []
            recorded: list[tuple] = []
            fails = 0
            capped = 0

            def note(_row: dict) -> None:
                nonlocal fails, capped
                info = ctrl.last_solve
                if info.qp_status:
                    qp.append(info.qp_ms)
                    law.append(info.solve_ms)
                    it.append(info.qp_iter)
                    w = ctrl.qp
                    recorded.append((w.Ax.copy(), w.q.copy(), w.l.copy(), w.u.copy(),
                                     None if w.warm_x is None else w.warm_x.copy(),
                                     None if w.warm_y is None else w.warm_y.copy()))
                    if "maximum iterations" in info.qp_status:
                        capped += 1
                if info.fallback.startswith("QP not solved"):
                    fails += 1

            say(f"{circuit}-MPC horizon {h}: closed loop on the plant ...")
            load_before = _load1()
            res = simulate_closed_loop(plant, ctrl, setpoint, n_steps=n_steps, supervisor=sup,
                                       on_sample=note)
            e = (res.data["yd_m"] - res.data["y_m"]) * 1e3
            q, lw = np.asarray(qp), np.asarray(law)
            best, replay_it = _replay(recorded, ctrl.config, repeats)
            load_after = _load1()
            row: dict[str, Any] = {"circuit": circuit, "horizon": int(h), "solver": "osqp",
                                   **_stats(q)}
            row.update({f"law_{k}": v for k, v in _stats(lw).items()})
            row.update({f"best_of_repeats_{k}": v for k, v in _stats(best).items()})
            row.update({"solves": int(q.size), "failures": int(fails), "capped": int(capped),
                        "median_iter": float(np.median(it)) if it else float("nan"),
                        "p99_iter": float(np.percentile(it, 99)) if it else float("nan"),
                        "max_iter": int(max(it)) if it else 0,
                        "replay_same_iter": float(np.mean(replay_it == np.asarray(it)))
                        if it and replay_it.size == len(it) else float("nan"),
                        "rmse_mm": float(np.sqrt(np.mean(e ** 2))),
                        "loadavg_before": load_before, "loadavg_after": load_after})
            rows.append(row)
            say(f"  osqp: median {row['median_ms']:.3f} ms, p99 {row['p99_ms']:.3f} ms, "
                f"max {row['max_ms']:.3f} ms, iterations median {row['median_iter']:.0f} "
                f"p99 {row['p99_iter']:.0f} max {row['max_iter']} ({capped} capped); whole law p99 {row['law_p99_ms']:.3f} ms; "
                f"best of {repeats} p99 {row['best_of_repeats_p99_ms']:.3f} ms; "
                f"load {load_before:.2f} -> {load_after:.2f}")
    return rows


def _load1() -> float:
    """1-minute load average [-] (NaN where the platform has none)."""
    try:
        return round(float(os.getloadavg()[0]), 2)
    except (AttributeError, OSError):  # pragma: no cover - Windows
        return float("nan")


def _replay(recorded: list[tuple], config: Any, repeats: int) -> np.ndarray:
    """Best solve time [ms] per recorded QP over ``repeats`` in-order replays, and the ADMM
    iterations of each QP in the first replay (equal to the closed loop's when the replay
    reproduces the loop's solves)."""
    from pneumpc.control.mpc import QPProblem

    if not recorded or repeats < 1:
        return np.zeros(0), np.zeros(0, dtype=int)
    times = np.empty((len(recorded), repeats))
    iters = np.empty((len(recorded), repeats), dtype=int)
    for r in range(repeats):
        qp = QPProblem(config.horizon, config)
        for i, (Ax, q, l, u, wx, wy) in enumerate(recorded):
            qp.load(Ax, q, l, u, wx, wy)
            t0 = time.perf_counter()
            res = qp.solver.solve(raise_error=False)
            times[i, r] = (time.perf_counter() - t0) * 1e3
            iters[i, r] = res.info.iter
    return times.min(axis=1), iters[:, 0]
