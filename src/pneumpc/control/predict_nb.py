"""Compiled DVMPC prediction (SPEC 5.2) and the exhaustive reference search (SPEC 5, 9).

Everything here is ``numba.njit(cache=True)`` and calls the component
kernels of :mod:`pneumpc.models` for every formula; this module only
orders them as SPEC 5.2 prescribes and adds the horizon bookkeeping.
:func:`rollout_nb` is the one compiled prediction of a candidate; the
exhaustive reference (:func:`exhaustive_solve_nb`) and the branch and bound
(:mod:`pneumpc.control.bnb_nb`) both build on it, and
:mod:`pneumpc.control.oracle` is the one independent (scalar) transcription
the tests hold them against (DESIGN 4).

Index convention: the predicted state ``x[j]`` is at ``t_k + j Ts``; the
mode "in force at j" acts on the interval ``[t_k + j Ts, t_k + (j+1) Ts]``.
Indices ``0..d-1`` are governed by the modes already committed, indices
``d..d+Np-1`` by the candidate; cost step ``i = 1..Np`` is the state at
index ``d + i`` (SPEC 5.1).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pneumpc.control.layout import (
    DPC, M_AA, M_AB, M_ARXA, M_ARXB, M_ARXD, M_DECAY, M_FRN, M_FRP, M_FRS, M_FRULE, M_K, M_L,
    M_MASS, M_NSUB, M_NTANK, M_PATM, M_VSTICK, M_PBND, M_PFLOW, M_PPOW, M_R, M_RHO0, M_SP_OFF, M_SP_ON,
    M_T, M_T0, M_T1, M_TS, M_VA0, M_VALVE, M_VB0, M_VT, M_VT0, M_YMAX, M_YMIN, NA_MAX,
    NB_MAX, T_CV1, T_CV2, T_EV1, T_EV2, T_PUMPA, T_PUMPB, UH_MAX, X_ACC, X_ACCP, X_ECV,
    X_EP, X_EV, X_NA, X_NB, X_PA, X_PB, X_PC, X_PT, X_SIZE, X_SP, X_UA, X_UB, X_V, X_Y,
)
# the component kernels of pneumpc.models, compiled for inlining (same source; D-C6)
from pneumpc.models.inline import (
    acceleration_nb,
    arx_step,
    dpa_dt_nb,
    dpb_dt_nb,
    friction_force_kernel,
    iso6358_flow,
    pneumatic_force_nb,
    pump_flow_kernel,
    pump_power_kernel,
    tank_dpdt_prediction_nb,
    tank_mass_flow_nb,
)

__all__ = ["valve_flow_nb", "pump_flow_nb", "pump_power_nb", "acceleration_at_nb",
           "acceleration_at", "advance_nb", "stage_cost_nb", "delay_steps_nb", "rollout_nb",
           "exhaustive_solve_nb"]

INF = math.inf


@njit(inline="always")
def valve_flow_nb(p_up, p_down, v, mp):  # pragma: no cover - compiled
    """ISO 6358 flow [kg/s] through valve ``v`` (0..3 = CV1, CV2, EV1, EV2) (SPEC 2.4)."""
    o = M_VALVE + 4 * v
    return iso6358_flow(p_up, p_down, mp[o], mp[o + 1], mp[o + 2], mp[M_RHO0], mp[M_T0], mp[M_T1])


@njit(inline="always")
def pump_flow_nb(n, p_out, pump, mp):  # pragma: no cover - compiled
    """Pump ``pump`` (0 = A, 1 = B) mass flow [kg/s] (SPEC 2.6)."""
    o = M_PBND + 7 * pump
    c = mp[M_PFLOW + 9 * pump:M_PFLOW + 9 * pump + 9]
    return pump_flow_kernel(n, p_out, c, mp[o], mp[o + 1], mp[o + 2], mp[o + 3])


@njit(inline="always")
def pump_power_nb(n, p_out, pump, mp):  # pragma: no cover - compiled
    """Pump electrical power [W] (SPEC 2.6), never below 0 (decision D-C4)."""
    o = M_PBND + 7 * pump
    c = mp[M_PPOW + 9 * pump:M_PPOW + 9 * pump + 9]
    w = pump_power_kernel(n, p_out, c, mp[o], mp[o + 1], mp[o + 2], mp[o + 3], mp[o + 4], mp[o + 5])
    return w if w > 0.0 else 0.0


@njit(inline="always")
def acceleration_at_nb(pa, pb, y, v, mp):  # pragma: no cover - compiled
    """Acceleration [m/s^2] at a state: force, friction, Newton, and the hard stops
    absorbing force into them (SPEC 2.2, 2.7, step 8 of 5.2).

    Friction rule (``mp[M_FRULE]``): 0, literal, the static branch only at
    ``v == 0``; 1, breakaway, also at ``|v| < mp[M_VSTICK]`` (the plant's rule)."""
    fp = pneumatic_force_nb(pa, pb, mp[M_AA], mp[M_AB], mp[M_PATM])
    vf = v
    if mp[M_FRULE] != 0.0 and abs(v) < mp[M_VSTICK]:
        vf = 0.0
    ff = friction_force_kernel(y, vf, fp, mp[M_FRS:M_FRS + 3], mp[M_FRP:M_FRP + 6],
                               mp[M_FRN:M_FRN + 6])
    acc = acceleration_nb(fp, ff, mp[M_MASS])
    if y <= mp[M_YMIN] and v <= 0.0 and acc < 0.0:
        acc = 0.0
    if y >= mp[M_YMAX] and v >= 0.0 and acc > 0.0:
        acc = 0.0
    return acc


@njit(cache=True)
def acceleration_at(pa, pb, y, v, mp):  # pragma: no cover - compiled
    """Cached front door of :func:`acceleration_at_nb` for Python callers [m/s^2]."""
    return acceleration_at_nb(pa, pb, y, v, mp)


@njit(inline="always")
def _pressure_step(pa, pb, pt, y, v, sp, na, nb, m, circuit, mp, tab, h,
                   out):  # pragma: no cover - compiled
    """One explicit-Euler step of length ``h`` of the pressures (steps 5, 7, 1 of
    SPEC 5.2): mass flows and ``dP/dt`` at (pa, pb, pt, y, v), written to ``out``."""
    K, R, T, patm = mp[M_K], mp[M_R], mp[M_T], mp[M_PATM]
    dpt = 0.0
    if circuit == DPC:
        # pump terms only when the mode runs that pump (D-C1)
        mpa = pump_flow_nb(na, pa, 0, mp) if tab[m, T_PUMPA] != 0.0 else 0.0
        m4 = valve_flow_nb(pa, patm, 2, mp) if tab[m, T_EV1] != 0.0 else 0.0
        mpb = pump_flow_nb(nb, pb, 1, mp) if tab[m, T_PUMPB] != 0.0 else 0.0
        m2 = valve_flow_nb(pb, patm, 3, mp) if tab[m, T_EV2] != 0.0 else 0.0
        mdot_a = mpa - m4                      # SPEC 2.4 (DPC): mdot_pA(n_a, Pa) - m4(Pa)
        mdot_b = mpb - m2                      # mdot_pB(n_b, Pb) - m2(Pb)
    else:
        cv1 = tab[m, T_CV1] != 0.0
        cv2 = tab[m, T_CV2] != 0.0
        m3 = valve_flow_nb(pt, pa, 0, mp) if cv1 else 0.0
        m1 = valve_flow_nb(pt, pb, 1, mp) if cv2 else 0.0
        m4 = valve_flow_nb(pa, patm, 2, mp) if tab[m, T_EV1] != 0.0 else 0.0
        m2 = valve_flow_nb(pb, patm, 3, mp) if tab[m, T_EV2] != 0.0 else 0.0
        mdot_a = m3 - m4                       # SPEC 1: mdot_a = m3 - m4
        mdot_b = m1 - m2                       #         mdot_b = m1 - m2
        mpump = pump_flow_nb(na, pt, 0, mp) if sp != 0.0 else 0.0
        mdot_t = tank_mass_flow_nb(sp, mpump, m1, m3)          # SPEC 2.3
        dpt = tank_dpdt_prediction_nb(mdot_t, cv1, cv2, sp != 0.0, pa, pb, y, v,
                                      mp[M_NTANK], R, T, mp[M_AA], mp[M_AB], mp[M_L],
                                      mp[M_VA0], mp[M_VB0], mp[M_VT], mp[M_VT0])
    # 7. pressure derivatives (SPEC 2.2); 1. explicit Euler
    out[X_PA] = pa + h * dpa_dt_nb(pa, y, v, mdot_a, K, R, T, mp[M_AA], mp[M_VA0])
    out[X_PB] = pb + h * dpb_dt_nb(pb, y, v, mdot_b, K, R, T, mp[M_AB], mp[M_L], mp[M_VB0])
    out[X_PT] = pt + h * dpt


@njit(inline="always")
def _advance(x, out, m, circuit, mp, tab):  # pragma: no cover - compiled
    """Advance the predicted state from index j-1 (``x``) to j (``out``), SPEC 5.2.

    ``m`` is the mode index (0..4 = M1..M5) in force on ``[j-1, j]``;
    ``circuit`` is ``DPC`` (0) or ``VC`` (1); ``tab`` is ``MODE_TABLE``.
    """
    Ts = mp[M_TS]
    pa, pb, pt, y, v = x[X_PA], x[X_PB], x[X_PT], x[X_Y], x[X_V]
    a1, a2 = x[X_ACC], x[X_ACCP]
    sp = x[X_SP]
    na, nb = x[X_NA], x[X_NB]
    # 2., 3. position and velocity with the stored previous acceleration (they do not
    # depend on this step's pressures)
    yn = y + Ts * v + 0.5 * Ts * Ts * a1
    vn = v + 0.5 * Ts * (a1 + a2)
    if yn <= mp[M_YMIN]:                       # hard stops (SPEC 2.2, D-C3)
        yn = mp[M_YMIN]
        if vn < 0.0:
            vn = 0.0
    elif yn >= mp[M_YMAX]:
        yn = mp[M_YMAX]
        if vn > 0.0:
            vn = 0.0
    # 5., 7., 1. flows, pressure derivatives and explicit Euler: one step at Ts (literal),
    # or M_NSUB sub-steps with the flows recomputed and y, v interpolated linearly
    nsub = int(mp[M_NSUB])
    if nsub <= 1:
        _pressure_step(pa, pb, pt, y, v, sp, na, nb, m, circuit, mp, tab, Ts, out)
    else:
        h = Ts / nsub
        for s in range(nsub):
            f = s / nsub
            _pressure_step(pa, pb, pt, y + f * (yn - y), v + f * (vn - v), sp, na, nb, m,
                           circuit, mp, tab, h, out)
            pa, pb, pt = out[X_PA], out[X_PB], out[X_PT]
    ua_new = mp[M_PBND + 6] * (tab[m, T_PUMPA] if circuit == DPC else sp)
    ub_new = mp[M_PBND + 7 + 6] * tab[m, T_PUMPB] if circuit == DPC else 0.0
    out[X_Y] = yn
    out[X_V] = vn
    # 4. motor speeds: ARX fed with the input history, then the candidate's inputs
    for i in range(UH_MAX - 1, 0, -1):
        out[X_UA + i] = x[X_UA + i - 1]
        out[X_UB + i] = x[X_UB + i - 1]
    out[X_UA] = ua_new
    out[X_UB] = ub_new
    # u history holds u[j-1], u[j-2], ...: n[j] needs u[j - delay] -> offset delay - 1
    na_new = arx_step(x[X_NA:X_NA + NA_MAX], out[X_UA:X_UA + UH_MAX],
                      mp[M_ARXA:M_ARXA + NA_MAX], mp[M_ARXB:M_ARXB + NB_MAX],
                      int(mp[M_ARXD]) - 1)
    nb_new = arx_step(x[X_NB:X_NB + NA_MAX], out[X_UB:X_UB + UH_MAX],
                      mp[M_ARXA + NA_MAX:M_ARXA + 2 * NA_MAX],
                      mp[M_ARXB + NB_MAX:M_ARXB + 2 * NB_MAX], int(mp[M_ARXD + 1]) - 1)
    for i in range(NA_MAX - 1, 0, -1):
        out[X_NA + i] = x[X_NA + i - 1]
        out[X_NB + i] = x[X_NB + i - 1]
    out[X_NA] = na_new
    out[X_NB] = nb_new
    # 6. valve coil powers (SPEC 2.5, filter state carried) and pump powers (2.6)
    dec = mp[M_DECAY]
    for i in range(4):
        out[X_PC + i] = dec * x[X_PC + i] + (1.0 - dec) * mp[M_VALVE + 4 * i + 3] * tab[m, i]
    out[X_EV] = (out[X_PC] + out[X_PC + 1] + out[X_PC + 2] + out[X_PC + 3]) * Ts
    out[X_ECV] = (out[X_PC] + out[X_PC + 1]) * Ts
    pout_a = out[X_PA] if circuit == DPC else out[X_PT]
    # electrical power only while the driver energises the motor (u > 0, D-P7)
    wa = pump_power_nb(na_new, pout_a, 0, mp) if ua_new > 0.0 else 0.0
    wb = pump_power_nb(nb_new, out[X_PB], 1, mp) if ub_new > 0.0 else 0.0
    out[X_EP] = (wa + wb) * Ts
    # VC: S_p hysteresis inside the prediction (SPEC 5.2)
    spn = sp
    if circuit != DPC:
        if out[X_PT] < mp[M_SP_ON]:
            spn = 1.0
        elif out[X_PT] >= mp[M_SP_OFF]:
            spn = 0.0
    out[X_SP] = spn
    # 8. force, friction, acceleration
    out[X_ACCP] = a1
    out[X_ACC] = acceleration_at_nb(out[X_PA], out[X_PB], yn, vn, mp)


@njit(cache=True)
def advance_nb(x, out, m, circuit, mp, tab):  # pragma: no cover - compiled
    """Advance the predicted state from index j-1 (``x``) to j (``out``), SPEC 5.2.

    ``m`` is the mode index (0..4 = M1..M5) in force on ``[j-1, j]``;
    ``circuit`` is ``DPC`` (0) or ``VC`` (1); ``tab`` is ``MODE_TABLE``.
    (Compiled front door of the inlined step used inside the solvers.)
    """
    _advance(x, out, m, circuit, mp, tab)


@njit(inline="always")
def stage_cost_nb(x, yd, wabs, w_v, w_p, w_cv):  # pragma: no cover - compiled
    """Stage cost of SPEC 5.3 at a predicted state [m^2 + J-weighted].

    ``e^2 + wabs |e| + w_v E_v + w_p E_p + w_cv E_cv``; ``wabs`` is
    ``w_bi (Np - i + 1) Ts`` (DVMPC3P) or ``w_i i Ts`` (DVMPC3V).
    Non-finite values count as +inf.
    """
    e = x[X_Y] - yd
    c = e * e + wabs * abs(e) + w_v * x[X_EV] + w_p * x[X_EP] + w_cv * x[X_ECV]
    if c != c:
        return INF
    return c


@njit(cache=True)
def delay_steps_nb(x, committed, committed_sp, circuit, mp, tab, traj):  # pragma: no cover
    """Predict the ``d`` delay steps with the committed modes into ``traj[0..d]``.

    ``committed_sp`` (``d + 1`` values) is the VC pump switch in force at
    indices 0..d (commanded at t_{k-d}..t_k; the plant delays it like the
    modes); it overrides the prediction's own hysteresis there.
    """
    traj[0, :] = x
    for q in range(committed.size):
        advance_nb(traj[q], traj[q + 1], committed[q], circuit, mp, tab)
        if circuit != DPC:
            traj[q + 1, X_SP] = committed_sp[q + 1]


@njit(cache=True)
def rollout_nb(x0, committed, committed_sp, seq, ndelta, yd, wabs, wE, circuit, mp, tab,
               traj):  # pragma: no cover - compiled
    """Predict one candidate: delay steps, then ``seq`` (mode indices per move).

    ``x0[X_SP]`` must be ``committed_sp[0]``. Fills ``traj``
    (``d + Np + 1`` x ``X_SIZE``) and returns the total cost.
    """
    d = committed.size
    delay_steps_nb(x0, committed, committed_sp, circuit, mp, tab, traj)
    j = d
    cost = 0.0
    i = 0
    for mv in range(seq.size):
        for s in range(ndelta):
            advance_nb(traj[j], traj[j + 1], seq[mv], circuit, mp, tab)
            j += 1
            cost += stage_cost_nb(traj[j], yd[i], wabs[i], wE[0], wE[1], wE[2])
            i += 1
    return cost


@njit(cache=True)
def exhaustive_solve_nb(x0, committed, committed_sp, nm, ndelta, yd, wabs, wE, circuit, mp, tab,
                        best_seq):  # pragma: no cover - compiled
    """Exact DVMPC solve by enumerating all ``5**nm`` sequences with :func:`rollout_nb`.

    Sequences are visited in lexicographic order (first move slowest, M1
    first) and one replaces the best only if strictly cheaper, so the result
    is the minimum of (cost, sequence lexicographically) (D-C7); a NaN cost
    never wins. Returns ``(cost, nodes)`` (``inf`` and M1... if no sequence has
    a finite cost; ``nodes = 5**nm * nm`` moves predicted); ``best_seq``
    (``nm`` ints) receives the optimum. The reference, not the fast path:
    every candidate repeats the delay steps and its shared prefixes.
    """
    d = committed.size
    traj = np.empty((d + nm * ndelta + 1, X_SIZE))
    seq = np.zeros(nm, dtype=np.int64)
    best = INF
    for q in range(nm):
        best_seq[q] = 0
    n = 5 ** nm
    for r in range(n):
        rem = r
        for q in range(nm - 1, -1, -1):     # r in base 5, the first move most significant
            seq[q] = rem % 5
            rem //= 5
        c = rollout_nb(x0, committed, committed_sp, seq, ndelta, yd, wabs, wE, circuit, mp, tab,
                       traj)
        if c < best:
            best = c
            best_seq[:] = seq
    return best, n * nm
