"""Solve-time benchmark of the DVMPC solvers (SPEC 5.4; ``pneumpc bench``).

For each circuit and horizon, one closed-loop run of the standard 7.5 s
test on the simulated plant (with the fast solver) records the 750 horizon
problems the controller actually met; every solver is then timed on those
same problems, and the fast solver's optimum is checked against the
exhaustive one wherever the exhaustive one was run. Optionally the same
problems (Nm = 3) go through CasADi + Bonmin for comparison
(:mod:`pneumpc.bench.minlp`).

Solve time is the wall time of ``Solver.solve`` (for the compiled solver:
one compiled call plus its argument dispatch, ~2 us); the controller's
own per-step bookkeeping (building the state vector) is reported apart as
``step_overhead_ms``.

It lives with the experiments, above the controllers: it drives the closed
loop (:mod:`pneumpc.closedloop`) on the standard setpoint of
:mod:`pneumpc.experiments.trajectory` (layering, issue 13; it was
``pneumpc.control.bench``).
"""

from __future__ import annotations

import os
import platform
import time
from typing import Any, Callable

import numpy as np

from pneumpc.control.config import DVMPCConfig
from pneumpc.params import DEFAULT_PARAMS
from pneumpc.control.dvmpc import DVMPC3P, DVMPC3V
from pneumpc.control.solvers import SOLVERS, HorizonProblem, Solver, SolverResult

__all__ = ["HORIZONS", "QUICK_HORIZONS", "WEIGHTS", "record_problems", "run_benchmark"]

#: (Nm, Ndelta) of the benchmark (issue #4)
HORIZONS: tuple[tuple[int, int], ...] = ((1, 6), (2, 3), (3, 2), (3, 3), (4, 3), (5, 3), (6, 3))
QUICK_HORIZONS: tuple[tuple[int, int], ...] = ((3, 3), (5, 3))
#: weights per circuit: PTest5 (DVMPC3P) and VTest6 (DVMPC3V), SPEC 6.2
WEIGHTS: dict[str, dict[str, float]] = {
    "DPC": dict(w_bi=0.45, w_v=1.7e-4, w_p=9.0e-5),
    "VC": dict(w_i=1.0, w_v=0.0, w_cv=1.5e-3),
}
#: skip the exhaustive solver where one solve would exceed this [s]
EXHAUSTIVE_LIMIT_S = 1.0
#: time the exhaustive solver on at most this much wall time per horizon [s] (subsample beyond)
EXHAUSTIVE_BUDGET_S = 20.0


class _Recorder(Solver):
    """Wraps a solver and keeps every problem it was asked."""

    name = "recorder"
    max_nm = 99

    def __init__(self, inner: Solver) -> None:
        super().__init__(inner.mp, inner.params)
        self.inner = inner
        self.problems: list[HorizonProblem] = []

    def solve(self, prob: HorizonProblem) -> SolverResult:
        self.problems.append(prob)
        return self.inner.solve(prob)


def _reading(variant: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """Controller and plant keys of a reading of the source (experiments.variants)."""
    from pneumpc.experiments.config import variant_values

    vals = variant_values(variant)
    ctrl = {k.split(".", 1)[1]: v for k, v in vals.items() if k.startswith("controller.")}
    plant = {k.split(".", 1)[1]: v for k, v in vals.items() if k.startswith("plant.")}
    return ctrl, plant


def record_problems(circuit: str, nm: int, ndelta: int, n_steps: int = 750,
                    variant: str = "rig") -> tuple[list[HorizonProblem], float, Any]:
    """The horizon problems of one closed-loop run on the plant (fast solver), with the
    prediction forms and plant options of reading ``variant`` (the default: the registry's).

    Returns ``(problems, median step overhead [ms], controller)``.
    """
    from pneumpc.closedloop import simulate_closed_loop
    from pneumpc.experiments.trajectory import standard_setpoint
    from pneumpc.plant import DPCPlant, PlantOptions, VCPlant

    ckeys, pkeys = _reading(variant)
    cfg = DVMPCConfig(Nm=nm, Ndelta=ndelta, solver="bnb", **WEIGHTS[circuit], **ckeys)
    # the printed parameters, as the recorded benchmark figures were made (the reading's
    # params.* keys are not applied here)
    ctrl = DVMPC3P(cfg, DEFAULT_PARAMS) if circuit == "DPC" else DVMPC3V(cfg, DEFAULT_PARAMS)
    opts = PlantOptions().replace(**pkeys)
    plant = DPCPlant(DEFAULT_PARAMS, opts) if circuit == "DPC" else VCPlant(DEFAULT_PARAMS, opts)
    ctrl.warmup()
    rec = _Recorder(ctrl.solver)
    ctrl.solver = rec
    overhead: list[float] = []

    def note(_row: dict) -> None:
        info = ctrl.last_solve
        overhead.append(info.step_ms - info.solve_ms)

    simulate_closed_loop(plant, ctrl, standard_setpoint, n_steps=n_steps, on_sample=note,
                         warmup=False)
    ctrl.solver = rec.inner
    return rec.problems, float(np.median(overhead)) if overhead else float("nan"), ctrl


def _time(solver: Solver, problems: list[HorizonProblem], repeats: int = 3
          ) -> tuple[np.ndarray, list[SolverResult]]:
    """Solve times [ms], shape (len(problems), repeats): pass r solves every problem once."""
    solver.solve(problems[0])        # compile / load / warm caches
    times = np.empty((len(problems), repeats))
    results: list[SolverResult] = []
    for rep in range(repeats):
        for i, p in enumerate(problems):
            t0 = time.perf_counter()
            r = solver.solve(p)
            times[i, rep] = time.perf_counter() - t0
            if rep == 0:
                results.append(r)
    return times * 1e3, results


def _row(circuit: str, nm: int, nd: int, solver: str, ms: np.ndarray, res: list[SolverResult],
         exact: bool | None, checked: int, overhead_ms: float) -> dict[str, Any]:
    first = ms[:, 0]                 # each problem's first solve: what a controller would see
    best = ms.min(axis=1)            # best of the repeats: the compute-bound time, without
    nodes = [r.nodes for r in res]   # pre-emption by other jobs on a shared machine
    return {
        "circuit": circuit, "Nm": nm, "Ndelta": nd, "Np": nm * nd, "solver": solver,
        "median_ms": float(np.median(first)), "p99_ms": float(np.percentile(first, 99)),
        "max_ms": float(np.max(first)), "solves": int(first.size), "exact": exact,
        "checked": int(checked), "mean_nodes": float(np.mean(nodes)), "max_nodes": int(max(nodes)),
        "best_of_repeats_max_ms": float(np.max(best)),
        "best_of_repeats_p99_ms": float(np.percentile(best, 99)),
        "repeats": int(ms.shape[1]), "step_overhead_ms": overhead_ms,
    }


def _no_nan(obj: Any) -> Any:
    """NaN / inf -> None, so the JSON is strict."""
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _no_nan(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_no_nan(v) for v in obj]
    return obj


def machine_info() -> dict[str, Any]:
    """Where the figures were measured (load average included: the machine may be shared)."""
    import numba

    info: dict[str, Any] = {
        "platform": platform.platform(), "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(), "python": platform.python_version(),
        "numpy": np.__version__, "numba": numba.__version__,
    }
    try:
        info["loadavg_1_5_15"] = [round(v, 2) for v in os.getloadavg()]
    except OSError:  # pragma: no cover - not on every OS
        pass
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
    except OSError:  # pragma: no cover
        pass
    return info


def run_benchmark(*, quick: bool = False, circuits: tuple[str, ...] = ("DPC", "VC"),
                  horizons: tuple[tuple[int, int], ...] | None = None, bonmin: bool = True,
                  n_steps: int | None = None, mpc: bool = True,
                  log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run the benchmark; returns ``{"results": [...], "mpc": [...], "bonmin": {...}, "machine_before": {...},
    "machine": {...}}`` (the machine, with its load average, at the start and at the end).

    ``quick`` uses 150 samples and the horizons (3,3), (5,3), and at most 10
    Bonmin solves. ``mpc`` adds the conventional MPC's QP solve times at the
    horizons 10/20/40 (quick: 10/20) (SPEC 19, :mod:`pneumpc.bench.mpc`).
    """
    say = log or (lambda s: None)
    before = machine_info()   # the load when the benchmark started (``machine`` has it at the end)
    horizons = horizons or (QUICK_HORIZONS if quick else HORIZONS)
    n_steps = n_steps or (150 if quick else 750)
    results: list[dict[str, Any]] = []
    kept: dict[tuple[str, int, int], list[HorizonProblem]] = {}
    for circuit in circuits:
        for nm, nd in horizons:
            say(f"{circuit} Nm={nm} Ndelta={nd}: closed loop on the plant ...")
            problems, overhead, ctrl = record_problems(circuit, nm, nd, n_steps)
            kept[(circuit, nm, nd)] = problems
            # the controller's own prediction model (the default reading's forms)
            mp, params = ctrl.mp, ctrl.params
            fast = SOLVERS["bnb"](mp, params)
            ms_b, res_b = _time(fast, problems)
            exact: bool | None = None
            checked = 0
            ex_row = None
            if nm <= SOLVERS["exhaustive"].max_nm:
                exh = SOLVERS["exhaustive"](mp, params)
                exh.solve(problems[0])                 # warm-up
                t0 = time.perf_counter()
                exh.solve(problems[len(problems) // 2])
                one = time.perf_counter() - t0
                if one <= EXHAUSTIVE_LIMIT_S:
                    n_max = max(20, int(EXHAUSTIVE_BUDGET_S / max(one, 1e-6)))
                    idx = np.unique(np.linspace(0, len(problems) - 1,
                                                min(len(problems), n_max)).astype(int))
                    sub = [problems[i] for i in idx]
                    ms_e, res_e = _time(exh, sub, repeats=1)
                    exact = all(list(res_e[j].seq) == list(res_b[i].seq) and
                                res_e[j].cost == res_b[i].cost for j, i in enumerate(idx))
                    checked = len(idx)
                    ex_row = _row(circuit, nm, nd, "exhaustive", ms_e, res_e, True, checked, overhead)
                else:
                    say(f"  exhaustive skipped: one solve took {one:.2f} s > {EXHAUSTIVE_LIMIT_S} s")
            results.append(_row(circuit, nm, nd, "bnb", ms_b, res_b, exact, checked, overhead))
            if ex_row is not None:
                results.append(ex_row)
            for r in results[-2:] if ex_row is not None else results[-1:]:
                say(f"  {r['solver']:>10}: median {r['median_ms']:.4f} ms, p99 {r['p99_ms']:.4f} ms, "
                    f"max {r['max_ms']:.4f} ms, nodes {r['mean_nodes']:.0f}, exact {r['exact']}")
    out: dict[str, Any] = {"results": results}
    if mpc:  # the conventional MPC baseline's QP (SPEC 19, issue 20)
        from pneumpc.bench.mpc import MPC_HORIZONS, MPC_QUICK_HORIZONS, mpc_benchmark

        out["mpc"] = mpc_benchmark(circuits=circuits, horizons=MPC_QUICK_HORIZONS if quick else MPC_HORIZONS,
                                   n_steps=n_steps, log=say)
    if bonmin:
        from pneumpc.bench.minlp import bonmin_benchmark

        say("CasADi + Bonmin, Nm=3, Ndelta=3 ...")
        out["bonmin"] = bonmin_benchmark(kept, n_max=10 if quick else 30, log=say)
    out["machine_before"] = before
    out["machine"] = machine_info()
    out = _no_nan(out)
    out["note"] = ("wall-clock solve times on a machine possibly shared with other jobs; see "
                   "machine_before.loadavg_1_5_15 and machine.loadavg_1_5_15 (start and end; the "
                   "MPC rows also carry loadavg_before / loadavg_after)")
    return out
