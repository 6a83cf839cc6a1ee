"""The DVMPC horizon problem as a mixed-integer NLP for CasADi + Bonmin (benchmark only).

A third transcription of the prediction, kept beside the benchmarks and
behind a guard test (tests/control/test_minlp_guard.py): its cost of a
one-hot sequence equals :func:`pneumpc.control.predict_nb.rollout_nb`'s on
the default reading (DESIGN 4).

A general-purpose MINLP solver is the obvious alternative to enumeration
(SPEC 9). This module states the *same* problem -- prediction of SPEC 5.2
with the decision as one-hot binaries ``b[move, mode]`` -- symbolically in
CasADi (single shooting, branches as ``if_else``), solves it with Bonmin,
and evaluates the sequence Bonmin returns with the exact compiled
prediction, so the optimality gap is measured on the true cost.

With integral ``b`` the relaxed mixing ``u = sum_m b_m MODE_TABLE[m]`` is
exactly the discrete model. CasADi is an optional dependency
(``pip install pneumpc[minlp]``); without it the benchmark reports a note.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from typing import Any, Callable, Iterator

import numpy as np

from pneumpc.control import layout as L

__all__ = ["available", "build_bonmin", "bonmin_benchmark", "cost_function", "onehot"]


def available() -> tuple[bool, str]:
    """Whether CasADi with Bonmin can be used, and why not."""
    try:
        import casadi as ca
    except ImportError:
        return False, "casadi is not installed (pip install 'pneumpc[minlp]')"
    if not ca.has_nlpsol("bonmin"):
        return False, f"casadi {ca.__version__} has no Bonmin plugin"
    return True, ""


@contextlib.contextmanager
def _stdout_to_stderr() -> Iterator[None]:
    """Send what the C libraries (Ipopt's banner, Bonmin's log) print on file
    descriptor 1 to stderr, so ``pneumpc bench --json`` keeps stdout pure JSON."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError):  # pragma: no cover - no real stdout
        yield
        return
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def _model(ca, mp):
    """Symbolic component models (SPEC 2) over the model array ``mp``."""
    ife = ca.if_else

    def iso(p_up, p_down, v):
        o = L.M_VALVE + 4 * v
        cc, cu, b = mp[o], mp[o + 1], mp[o + 2]
        k0 = mp[L.M_RHO0] * math.sqrt(mp[L.M_T0] / mp[L.M_T1])

        def fwd(p1, p2):
            r = p2 / p1
            x = (r - b) / (1.0 - b)
            # 1e-30 under the root keeps the derivative finite at r = 1 (value change ~1e-15)
            return ife(r <= b, cc * p1 * k0, cu * p1 * k0 * ca.sqrt(ca.fmax(1e-30, 1.0 - x * x)))

        return ife(p_down > p_up, -fwd(p_down, p_up), fwd(p_up, p_down))

    def poly(c, n, P):
        return (c[0] + c[1] * n + c[2] * n * n + c[3] * P + c[4] * P * P + c[5] * n * P
                + c[6] * n * n * P + c[7] * n * P * P + c[8] * n * n * P * P)

    def pflow(n, p, pump):
        o = L.M_PBND + 7 * pump
        c = mp[L.M_PFLOW + 9 * pump:L.M_PFLOW + 9 * pump + 9]
        ns = (n - mp[o]) / (mp[o + 1] - mp[o])
        Ps = (p - mp[o + 2]) / (mp[o + 3] - mp[o + 2])
        m = poly(c, ns, Ps) * (mp[o + 3] - mp[o + 2]) / 100.0
        return ife(n <= mp[o], 0.0, ca.fmax(0.0, m))

    def ppower(n, p, pump):
        o = L.M_PBND + 7 * pump
        c = mp[L.M_PPOW + 9 * pump:L.M_PPOW + 9 * pump + 9]
        ns = (n - mp[o]) / (mp[o + 1] - mp[o])
        Ps = (p - mp[o + 2]) / (mp[o + 3] - mp[o + 2])
        w = ife(n <= mp[o], mp[o + 4], poly(c, ns, Ps) * (mp[o + 5] - mp[o + 4]) + mp[o + 4])
        return ca.fmax(0.0, w)

    def accel(pa, pb, y, v):
        fp = pa * mp[L.M_AA] - pb * mp[L.M_AB] - mp[L.M_PATM] * (mp[L.M_AA] - mp[L.M_AB])
        s, cp, cn = mp[L.M_FRS:L.M_FRS + 3], mp[L.M_FRP:L.M_FRP + 6], mp[L.M_FRN:L.M_FRN + 6]
        fs = s[0] * y * y + s[1] * y + s[2]
        stat = ife(fp >= fs, fs, ife(fp <= -fs, -fs, fp))

        def dyn(c):
            return c[0] * y + c[1] * vf + c[2] * y * y + c[3] * y * vf + c[4] * vf * vf + c[5]

        # the prediction's friction rule (D-V2): breakaway treats |v| < v_stick as stuck
        vf = ife(ca.fabs(v) < mp[L.M_VSTICK], 0.0, v) if mp[L.M_FRULE] != 0.0 else v
        ff = ife(vf == 0, stat, ife(vf > 0, dyn(cp), dyn(cn)))
        acc = (fp - ff) / mp[L.M_MASS]
        acc = ife(ca.logic_and(ca.logic_and(y <= mp[L.M_YMIN], v <= 0), acc < 0), 0.0, acc)
        acc = ife(ca.logic_and(ca.logic_and(y >= mp[L.M_YMAX], v >= 0), acc > 0), 0.0, acc)
        return acc

    return iso, pflow, ppower, accel


def _cost_expression(circuit: int, nm: int, ndelta: int, d: int, mp: np.ndarray):
    """The symbolic horizon cost of one problem shape: ``(b, p, J, g, pack_params)``.

    ``b`` are the ``nm * 5`` one-hot move binaries, ``p`` the problem parameters,
    ``J`` the SPEC 5.3 cost of the SPEC 5.2 prediction (with the prediction forms
    of ``mp``: friction rule, sub-steps; pump power only while a pump is commanded,
    D-P7), ``g`` the one-mode-per-move constraints, ``pack_params(prob)`` the
    parameter vector of a :class:`~pneumpc.control.solvers.HorizonProblem`.
    """
    import casadi as ca

    ife = ca.if_else
    iso, pflow, ppower, accel = _model(ca, mp)
    Np = nm * ndelta
    b = ca.SX.sym("b", nm * 5)
    x0 = ca.SX.sym("x0", L.X_SIZE)
    cm = ca.SX.sym("committed_onehot", d * 6) if d else ca.SX.zeros(0)
    csp = ca.SX.sym("committed_sp", d + 1)
    yd = ca.SX.sym("yd", Np)
    wabs = ca.SX.sym("wabs", Np)
    wE = ca.SX.sym("wE", 3)
    tab = L.MODE_TABLE
    Ts, dec, patm = mp[L.M_TS], mp[L.M_DECAY], mp[L.M_PATM]
    K, R, T = mp[L.M_K], mp[L.M_R], mp[L.M_T]
    na_, nb_ = L.NA_MAX, L.NB_MAX

    # unpack state
    pa, pb, pt, y, v = x0[L.X_PA], x0[L.X_PB], x0[L.X_PT], x0[L.X_Y], x0[L.X_V]
    a1, a2, sp = x0[L.X_ACC], x0[L.X_ACCP], x0[L.X_SP]
    pc = [x0[L.X_PC + i] for i in range(4)]
    NA = [x0[L.X_NA + i] for i in range(na_)]
    NB = [x0[L.X_NB + i] for i in range(na_)]
    UA = [x0[L.X_UA + i] for i in range(L.UH_MAX)]
    UB = [x0[L.X_UB + i] for i in range(L.UH_MAX)]
    J = 0
    steps = [("c", q) for q in range(d)] + [("m", mv) for mv in range(nm) for _ in range(ndelta)]
    i_cost = 0
    for j, (kind, q) in enumerate(steps, start=1):
        if kind == "c":
            u = [cm[6 * q + c] for c in range(6)]
        else:
            u = [sum(b[5 * q + mo] * tab[mo, c] for mo in range(5)) for c in range(6)]
        def pressure_step(pa, pb, pt, y, v, h):
            """One explicit-Euler step of length h of the pressures (SPEC 5.2 steps 5, 7, 1)."""
            if circuit == L.DPC:
                mdot_a = u[L.T_PUMPA] * pflow(NA[0], pa, 0) - u[L.T_EV1] * iso(pa, patm, 2)
                mdot_b = u[L.T_PUMPB] * pflow(NB[0], pb, 1) - u[L.T_EV2] * iso(pb, patm, 3)
                dpt = 0
            else:
                m3 = u[L.T_CV1] * iso(pt, pa, 0)
                m1 = u[L.T_CV2] * iso(pt, pb, 1)
                m4 = u[L.T_EV1] * iso(pa, patm, 2)
                m2 = u[L.T_EV2] * iso(pb, patm, 3)
                mdot_a, mdot_b = m3 - m4, m1 - m2
                mdot_t = sp * pflow(NA[0], pt, 0) - (m3 + m1)
                nt = mp[L.M_NTANK]
                Vtk = mp[L.M_VT] + mp[L.M_VT0]
                w1 = (nt * R * T * mdot_t - nt * mp[L.M_AA] * v * pa) / (mp[L.M_AA] * y + mp[L.M_VA0] + Vtk)
                w2 = (nt * R * T * mdot_t + nt * mp[L.M_AB] * v * pb) / (
                    mp[L.M_AB] * (mp[L.M_L] - y) + mp[L.M_VB0] + Vtk)
                w3 = nt * R * T * mdot_t / Vtk
                dpt = ife(u[L.T_CV1] > 0.5, w1, ife(u[L.T_CV2] > 0.5, w2, ife(sp > 0.5, w3, 0)))
            dpa = (K * R * T * mdot_a - K * mp[L.M_AA] * v * pa) / (mp[L.M_AA] * y + mp[L.M_VA0])
            dpb = (K * R * T * mdot_b + K * mp[L.M_AB] * v * pb) / (
                mp[L.M_AB] * (mp[L.M_L] - y) + mp[L.M_VB0])
            return pa + h * dpa, pb + h * dpb, pt + h * dpt

        if circuit == L.DPC:
            ua_new, ub_new = mp[L.M_PBND + 6] * u[L.T_PUMPA], mp[L.M_PBND + 13] * u[L.T_PUMPB]
            # a coasting motor draws no power (D-P7): power only while the pump is commanded
            on_a, on_b = (u[L.T_PUMPA] if mp[L.M_PBND + 6] > 0 else 0), \
                (u[L.T_PUMPB] if mp[L.M_PBND + 13] > 0 else 0)
        else:
            ua_new, ub_new = mp[L.M_PBND + 6] * sp, 0
            on_a, on_b = (sp if mp[L.M_PBND + 6] > 0 else 0), 0
        yn = y + Ts * v + 0.5 * Ts * Ts * a1
        vn = v + 0.5 * Ts * (a1 + a2)
        lo, hi = yn <= mp[L.M_YMIN], yn >= mp[L.M_YMAX]
        vn = ife(lo, ca.fmax(vn, 0), ife(hi, ca.fmin(vn, 0), vn))
        yn = ife(lo, mp[L.M_YMIN], ife(hi, mp[L.M_YMAX], yn))
        nsub = int(mp[L.M_NSUB])
        if nsub <= 1:
            pa, pb, pt = pressure_step(pa, pb, pt, y, v, Ts)
        else:   # sub-steps with y, v interpolated linearly (D-V7's option, as predict_nb)
            for s_ in range(nsub):
                f = s_ / nsub
                pa, pb, pt = pressure_step(pa, pb, pt, y + f * (yn - y), v + f * (vn - v), Ts / nsub)
        y, v = yn, vn
        UA = [ua_new] + UA[:-1]
        UB = [ub_new] + UB[:-1]
        ca_, cb_ = mp[L.M_ARXA:L.M_ARXA + na_], mp[L.M_ARXA + na_:L.M_ARXA + 2 * na_]
        ba_, bb_ = mp[L.M_ARXB:L.M_ARXB + nb_], mp[L.M_ARXB + nb_:L.M_ARXB + 2 * nb_]
        da, db = int(mp[L.M_ARXD]) - 1, int(mp[L.M_ARXD + 1]) - 1
        na_new = sum(ca_[i] * NA[i] for i in range(na_)) + sum(ba_[i] * UA[da + i] for i in range(nb_))
        nb_new = sum(cb_[i] * NB[i] for i in range(na_)) + sum(bb_[i] * UB[db + i] for i in range(nb_))
        NA = [na_new] + NA[:-1]
        NB = [nb_new] + NB[:-1]
        pc = [dec * pc[i] + (1.0 - dec) * mp[L.M_VALVE + 4 * i + 3] * u[i] for i in range(4)]
        Ev = (pc[0] + pc[1] + pc[2] + pc[3]) * Ts
        Ecv = (pc[0] + pc[1]) * Ts
        Ep = (on_a * ppower(na_new, pa if circuit == L.DPC else pt, 0)
              + on_b * ppower(nb_new, pb, 1)) * Ts
        if circuit != L.DPC:
            sp = csp[j] if j <= d else ife(pt < mp[L.M_SP_ON], 1, ife(pt >= mp[L.M_SP_OFF], 0, sp))
        a2 = a1
        a1 = accel(pa, pb, y, v)
        if kind == "m":
            e = y - yd[i_cost]
            J = J + e * e + wabs[i_cost] * ca.fabs(e) + wE[0] * Ev + wE[1] * Ep + wE[2] * Ecv
            i_cost += 1
    g = ca.vertcat(*[sum(b[5 * q + mo] for mo in range(5)) for q in range(nm)])
    p = ca.vertcat(x0, cm, csp, yd, wabs, wE)

    def pack_params(prob) -> np.ndarray:
        onehot = np.concatenate([tab[int(m)] for m in prob.committed]) if d else np.zeros(0)
        return np.concatenate([prob.x0, onehot, prob.committed_sp, prob.yd, prob.wabs, prob.wE])

    return b, p, J, g, pack_params


def cost_function(circuit: int, nm: int, ndelta: int, d: int, mp: np.ndarray):
    """``(J, pack_params)``: ``J(onehot, params)`` is the CasADi cost of a one-hot
    sequence (the guard test holds it equal to ``rollout_nb``'s)."""
    import casadi as ca

    b, p, J, _, pack_params = _cost_expression(circuit, nm, ndelta, d, mp)
    return ca.Function("dvmpc_cost", [b, p], [J]), pack_params


def onehot(seq: np.ndarray) -> np.ndarray:
    """The move binaries ``b[move, mode]`` of a sequence of mode indices (flattened)."""
    out = np.zeros((len(seq), 5))
    out[np.arange(len(seq)), np.asarray(seq, dtype=np.int64)] = 1.0
    return out.reshape(-1)


def build_bonmin(circuit: int, nm: int, ndelta: int, d: int, mp: np.ndarray,
                 options: dict | None = None):
    """A CasADi Bonmin solver for one problem shape.

    Returns ``(solver, pack_params)`` where ``pack_params(prob)`` gives the
    parameter vector of a :class:`~pneumpc.control.solvers.HorizonProblem`.
    """
    import casadi as ca

    b, p, J, g, pack_params = _cost_expression(circuit, nm, ndelta, d, mp)
    opts = {"discrete": [True] * (nm * 5), "print_time": False,
            "bonmin": {"print_level": 0, "bb_log_level": 0, "nlp_log_level": 0,
                       "time_limit": 20.0, "algorithm": "B-BB",
                       "nlp_failure_behavior": "fathom", "num_resolve_at_root": 3,
                       "num_retry_unsolved_random_point": 3, "max_iter": 300}}
    if options:
        opts.update(options)
    solver = ca.nlpsol("dvmpc_bonmin", "bonmin", {"x": b, "f": J, "g": g, "p": p}, opts)
    return solver, pack_params


def bonmin_benchmark(problems: dict, n_max: int = 30, nm: int = 3, ndelta: int = 3,
                     log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Solve up to ``n_max`` recorded problems (Nm = 3) per circuit with Bonmin.

    ``problems`` maps ``(circuit, Nm, Ndelta)`` to recorded problems (as in
    :func:`pneumpc.bench.solve_time.run_benchmark`). Returns per circuit the
    median / max solve time [ms], the fast solver's median on the same
    problems, the speed-up, and the optimality gap of Bonmin's sequence
    ``(J_bonmin - J_opt) / J_opt`` evaluated with the exact prediction.
    """
    ok, why = available()
    if not ok:
        return {"skipped": why}
    from pneumpc.control.solvers import BnBSolver
    from pneumpc.params import DEFAULT_PARAMS

    say = log or (lambda s: None)
    mp = L.model_array(DEFAULT_PARAMS)
    fast = BnBSolver(mp, DEFAULT_PARAMS)
    out: dict[str, Any] = {}
    from pneumpc.control.predict_nb import rollout_nb

    with _stdout_to_stderr():
        for key, probs in problems.items():
            _bonmin_one(key, probs, out, fast, mp, nm, ndelta, n_max, say, rollout_nb)
    return out


def _bonmin_one(key, probs, out, fast, mp, nm, ndelta, n_max, say, rollout_nb) -> None:
    """Bonmin on the problems of one (circuit, Nm, Ndelta) key; fills ``out[circuit]``."""
    circuit, m, nd = key
    if (m, nd) != (nm, ndelta):
        return
    code = L.DPC if circuit == "DPC" else L.VC
    idx = np.unique(np.linspace(0, len(probs) - 1, min(n_max, len(probs))).astype(int))
    sub = [probs[i] for i in idx]
    d = sub[0].committed.size
    t0 = time.perf_counter()
    solver, pack_params = build_bonmin(code, nm, ndelta, d, mp)
    build_s = time.perf_counter() - t0
    times, gaps, fast_ms, failed = [], [], [], 0
    statuses: list[str] = []
    times_ok: list[float] = []
    traj = np.empty((d + nm * ndelta + 1, L.X_SIZE))
    for prob in sub:
        t1 = time.perf_counter()
        r = fast.solve(prob)
        fast_ms.append((time.perf_counter() - t1) * 1e3)
        x_init = np.zeros(nm * 5)
        for q, s in enumerate(prob.incumbents[0]):
            x_init[5 * q + int(s)] = 1.0
        t1 = time.perf_counter()
        try:
            sol = solver(x0=x_init, p=pack_params(prob), lbx=0, ubx=1, lbg=1, ubg=1)
            st = solver.stats()
            ok_sol = bool(st.get("success", False))
            if not ok_sol:
                statuses.append(str(st.get("return_status", "?")))
        except RuntimeError as exc:   # Bonmin aborts when a node NLP cannot be solved
            sol, ok_sol = None, False
            statuses.append("exception: " + str(exc).strip().splitlines()[-1][-60:])
        times.append((time.perf_counter() - t1) * 1e3)
        if sol is None or not ok_sol:
            failed += 1
            continue
        times_ok.append(times[-1])
        bx = np.asarray(sol["x"]).reshape(nm, 5)
        seq = np.argmax(bx, axis=1).astype(np.int64)
        c = rollout_nb(prob.x0, prob.committed, prob.committed_sp, seq, ndelta, prob.yd,
                       prob.wabs, prob.wE, code, mp, L.MODE_TABLE, traj)
        gaps.append((c - r.cost) / r.cost if r.cost > 0 else (0.0 if c == r.cost else math.inf))
    med_b = float(np.median(times))
    med_f = float(np.median(fast_ms))
    out[circuit] = {
        "Nm": nm, "Ndelta": ndelta, "solves": len(sub), "failed": failed,
        "build_s": build_s, "median_ms": med_b, "max_ms": float(np.max(times)),
        "completed_median_ms": float(np.median(times_ok)) if times_ok else math.nan,
        "bnb_median_ms": med_f, "speedup_median": med_b / med_f if med_f > 0 else math.inf,
        "gap_median": float(np.median(gaps)) if gaps else math.nan,
        "gap_max": float(np.max(gaps)) if gaps else math.nan,
        "optimal_fraction": float(np.mean(np.asarray(gaps) <= 1e-12)) if gaps else math.nan,
        "failures": sorted(set(statuses)),
        "note": "times include failed attempts; gap over the solves Bonmin completed",
    }
    say(f"  Bonmin {circuit}: median {med_b:.1f} ms vs bnb {med_f:.4f} ms "
        f"({out[circuit]['speedup_median']:.0f}x), gap median {out[circuit]['gap_median']:.3g}, "
        f"max {out[circuit]['gap_max']:.3g}, failed {failed}")
