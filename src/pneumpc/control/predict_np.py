"""Vectorised DVMPC prediction (SPEC 5.2) over many candidate sequences at once.

The same step as :func:`pneumpc.control.predict_nb.advance_nb`, written
with NumPy arrays of shape ``(S, X_SIZE)`` (one row per candidate). The
branch-free formulas of :mod:`pneumpc.models.cylinder` and
:mod:`pneumpc.models.tank` are applied to arrays directly; the branching
ones (ISO 6358, pump polynomials, ARX, friction, prediction-form tank) are
the scalar compiled kernels mapped over the rows by the small loops below.
Every arithmetic expression is written in the same order as in
``advance_nb``, so both give bit-identical results.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pneumpc.control.layout import (
    DPC, M_AA, M_AB, M_ARXA, M_ARXB, M_ARXD, M_DECAY, M_K, M_L, M_NSUB, M_NTANK, M_PATM, M_PBND,
    M_R, M_SP_OFF, M_SP_ON, M_T, M_TS, M_VA0, M_VALVE, M_VB0, M_VT, M_VT0, M_YMAX, M_YMIN,
    MODE_TABLE,
    NA_MAX, NB_MAX, T_CV1, T_CV2, T_EV1, T_EV2, T_PUMPA, T_PUMPB, UH_MAX, X_ACC, X_ACCP,
    X_ECV, X_EP, X_EV, X_NA, X_NB, X_PA, X_PB, X_PC, X_PT, X_SP, X_UA, X_UB, X_V, X_Y,
)
from pneumpc.control.predict_nb import (
    acceleration_at_nb, pump_flow_nb, pump_power_nb, valve_flow_nb,
)
from pneumpc.models.cylinder import dpa_dt, dpb_dt
from pneumpc.models.pump import arx_step
from pneumpc.models.tank import tank_dpdt_prediction_nb, tank_mass_flow

__all__ = ["advance_np", "stage_cost_np", "rollout_np"]


@njit(cache=True)
def _valve_arr(p_up, p_down, v, mask, mp, out):  # pragma: no cover - compiled
    for i in range(out.size):
        out[i] = valve_flow_nb(p_up[i], p_down[i], v, mp) if mask[i] != 0.0 else 0.0


@njit(cache=True)
def _pump_flow_arr(n, p, pump, mask, mp, out):  # pragma: no cover - compiled
    for i in range(out.size):
        out[i] = pump_flow_nb(n[i], p[i], pump, mp) if mask[i] != 0.0 else 0.0


@njit(cache=True)
def _pump_power_arr(n, p, pump, mp, out):  # pragma: no cover - compiled
    for i in range(out.size):
        out[i] = pump_power_nb(n[i], p[i], pump, mp)


@njit(cache=True)
def _arx_arr(nh, uh, a, b, dly, out):  # pragma: no cover - compiled
    for i in range(out.size):
        out[i] = arx_step(nh[i], uh[i], a, b, dly)


@njit(cache=True)
def _tank_arr(mdot_t, cv1, cv2, sp, pa, pb, y, v, mp, out):  # pragma: no cover - compiled
    for i in range(out.size):
        out[i] = tank_dpdt_prediction_nb(
            mdot_t[i], cv1[i] != 0.0, cv2[i] != 0.0, sp[i] != 0.0, pa[i], pb[i], y[i], v[i],
            mp[M_NTANK], mp[M_R], mp[M_T], mp[M_AA], mp[M_AB], mp[M_L], mp[M_VA0], mp[M_VB0],
            mp[M_VT], mp[M_VT0])


@njit(cache=True)
def _acc_arr(pa, pb, y, v, mp, out):  # pragma: no cover - compiled
    for i in range(out.size):
        out[i] = acceleration_at_nb(pa[i], pb[i], y[i], v[i], mp)


def _pressure_step_np(pa, pb, pt, y, v, sp, na, nb, tab, circuit, mp, atm, h):
    """One explicit-Euler step of length ``h`` of the pressures (SPEC 5.2 steps 5, 7, 1)."""
    S = pa.shape[0]
    K, R, T = mp[M_K], mp[M_R], mp[M_T]
    pa = np.ascontiguousarray(pa)
    pb = np.ascontiguousarray(pb)
    pt = np.ascontiguousarray(pt)
    y = np.ascontiguousarray(y)
    v = np.ascontiguousarray(v)
    m4, m2 = np.empty(S), np.empty(S)
    _valve_arr(pa, atm, 2, np.ascontiguousarray(tab[:, T_EV1]), mp, m4)
    _valve_arr(pb, atm, 3, np.ascontiguousarray(tab[:, T_EV2]), mp, m2)
    if circuit == DPC:
        mpa, mpb = np.empty(S), np.empty(S)
        _pump_flow_arr(na, pa, 0, np.ascontiguousarray(tab[:, T_PUMPA]), mp, mpa)
        _pump_flow_arr(nb, pb, 1, np.ascontiguousarray(tab[:, T_PUMPB]), mp, mpb)
        mdot_a = mpa - m4
        mdot_b = mpb - m2
        dpt = np.zeros(S)
    else:
        cv1 = np.ascontiguousarray(tab[:, T_CV1])
        cv2 = np.ascontiguousarray(tab[:, T_CV2])
        m3, m1 = np.empty(S), np.empty(S)
        _valve_arr(pt, pa, 0, cv1, mp, m3)
        _valve_arr(pt, pb, 1, cv2, mp, m1)
        mdot_a = m3 - m4
        mdot_b = m1 - m2
        mpump = np.empty(S)
        _pump_flow_arr(na, pt, 0, sp, mp, mpump)
        mdot_t = np.ascontiguousarray(tank_mass_flow(sp, mpump, m1, m3))     # SPEC 2.3
        dpt = np.empty(S)
        _tank_arr(mdot_t, cv1, cv2, sp, pa, pb, y, v, mp, dpt)
    dpa = dpa_dt(pa, y, v, mdot_a, K, R, T, mp[M_AA], mp[M_VA0])
    dpb = dpb_dt(pb, y, v, mdot_b, K, R, T, mp[M_AB], mp[M_L], mp[M_VB0])
    return pa + h * dpa, pb + h * dpb, pt + h * dpt


def advance_np(X: np.ndarray, m: np.ndarray, circuit: int, mp: np.ndarray) -> np.ndarray:
    """Advance every row of ``X`` one step with mode indices ``m`` (SPEC 5.2).

    Parameters
    ----------
    X : ndarray, shape (S, X_SIZE)
        States at index j-1 (layout of :mod:`pneumpc.control.layout`).
    m : ndarray of int, shape (S,)
        Mode index (0..4) in force on ``[j-1, j]`` per row.
    circuit : int
        ``DPC`` (0) or ``VC`` (1).
    mp : ndarray
        Model array (:func:`pneumpc.control.layout.model_array`).

    Returns
    -------
    ndarray, shape (S, X_SIZE)
        States at index j.
    """
    S = X.shape[0]
    tab = MODE_TABLE[m]
    Ts = mp[M_TS]
    K, R, T, patm = mp[M_K], mp[M_R], mp[M_T], mp[M_PATM]
    pa = np.ascontiguousarray(X[:, X_PA])
    pb = np.ascontiguousarray(X[:, X_PB])
    pt = np.ascontiguousarray(X[:, X_PT])
    y = np.ascontiguousarray(X[:, X_Y])
    v = np.ascontiguousarray(X[:, X_V])
    a1 = X[:, X_ACC]
    a2 = X[:, X_ACCP]
    sp = np.ascontiguousarray(X[:, X_SP])
    na = np.ascontiguousarray(X[:, X_NA])
    nb = np.ascontiguousarray(X[:, X_NB])
    atm = np.full(S, patm)
    out = np.empty_like(X)
    # 2., 3. position, velocity; hard stops (D-C3) -- independent of this step's pressures
    yn = y + Ts * v + 0.5 * Ts * Ts * a1
    vn = v + 0.5 * Ts * (a1 + a2)
    lo = yn <= mp[M_YMIN]
    hi = (~lo) & (yn >= mp[M_YMAX])
    yn = np.where(lo, mp[M_YMIN], np.where(hi, mp[M_YMAX], yn))
    vn = np.where(lo & (vn < 0.0), 0.0, np.where(hi & (vn > 0.0), 0.0, vn))
    # 5., 7., 1. flows, pressure derivatives, explicit Euler (M_NSUB sub-steps, y and v
    # interpolated linearly inside the step; 1 = the literal single step)
    nsub = max(1, int(mp[M_NSUB]))
    h = Ts / nsub
    for s_ in range(nsub):
        if s_ == 0:
            ys, vs = y, v
        else:
            f = s_ / nsub
            ys, vs = y + f * (yn - y), v + f * (vn - v)
        pa, pb, pt = _pressure_step_np(pa, pb, pt, ys, vs, sp, na, nb, tab, circuit, mp, atm,
                                       Ts if nsub == 1 else h)
    out[:, X_PA] = pa
    out[:, X_PB] = pb
    out[:, X_PT] = pt
    if circuit == DPC:
        ua_new = mp[M_PBND + 6] * tab[:, T_PUMPA]
        ub_new = mp[M_PBND + 7 + 6] * tab[:, T_PUMPB]
    else:
        ua_new = mp[M_PBND + 6] * sp
        ub_new = np.zeros(S)
    out[:, X_Y] = yn
    out[:, X_V] = vn
    # 4. ARX motor speeds
    out[:, X_UA + 1:X_UA + UH_MAX] = X[:, X_UA:X_UA + UH_MAX - 1]
    out[:, X_UB + 1:X_UB + UH_MAX] = X[:, X_UB:X_UB + UH_MAX - 1]
    out[:, X_UA] = ua_new
    out[:, X_UB] = ub_new
    na_new, nb_new = np.empty(S), np.empty(S)
    _arx_arr(np.ascontiguousarray(X[:, X_NA:X_NA + NA_MAX]),
             np.ascontiguousarray(out[:, X_UA:X_UA + UH_MAX]),
             mp[M_ARXA:M_ARXA + NA_MAX], mp[M_ARXB:M_ARXB + NB_MAX], int(mp[M_ARXD]) - 1, na_new)
    _arx_arr(np.ascontiguousarray(X[:, X_NB:X_NB + NA_MAX]),
             np.ascontiguousarray(out[:, X_UB:X_UB + UH_MAX]),
             mp[M_ARXA + NA_MAX:M_ARXA + 2 * NA_MAX], mp[M_ARXB + NB_MAX:M_ARXB + 2 * NB_MAX],
             int(mp[M_ARXD + 1]) - 1, nb_new)
    out[:, X_NA + 1:X_NA + NA_MAX] = X[:, X_NA:X_NA + NA_MAX - 1]
    out[:, X_NB + 1:X_NB + NA_MAX] = X[:, X_NB:X_NB + NA_MAX - 1]
    out[:, X_NA] = na_new
    out[:, X_NB] = nb_new
    # 6. coil powers, energies
    dec = mp[M_DECAY]
    for i in range(4):
        out[:, X_PC + i] = dec * X[:, X_PC + i] + (1.0 - dec) * mp[M_VALVE + 4 * i + 3] * tab[:, i]
    out[:, X_EV] = (out[:, X_PC] + out[:, X_PC + 1] + out[:, X_PC + 2] + out[:, X_PC + 3]) * Ts
    out[:, X_ECV] = (out[:, X_PC] + out[:, X_PC + 1]) * Ts
    pout_a = np.ascontiguousarray(out[:, X_PA] if circuit == DPC else out[:, X_PT])
    pwa, pwb = np.empty(S), np.empty(S)
    _pump_power_arr(na_new, pout_a, 0, mp, pwa)
    _pump_power_arr(nb_new, np.ascontiguousarray(out[:, X_PB]), 1, mp, pwb)
    # electrical power only while the driver energises the motor (u > 0, D-P7)
    out[:, X_EP] = (np.where(ua_new > 0.0, pwa, 0.0) + np.where(ub_new > 0.0, pwb, 0.0)) * Ts
    # VC: S_p hysteresis
    if circuit == DPC:
        out[:, X_SP] = sp
    else:
        ptn = out[:, X_PT]
        out[:, X_SP] = np.where(ptn < mp[M_SP_ON], 1.0, np.where(ptn >= mp[M_SP_OFF], 0.0, sp))
    # 8. force, friction, acceleration
    out[:, X_ACCP] = a1
    acc = np.empty(S)
    _acc_arr(np.ascontiguousarray(out[:, X_PA]), np.ascontiguousarray(out[:, X_PB]),
             np.ascontiguousarray(yn), np.ascontiguousarray(vn), mp, acc)
    out[:, X_ACC] = acc
    return out


def stage_cost_np(X: np.ndarray, yd: float, wabs: float, wE: np.ndarray) -> np.ndarray:
    """Stage cost of SPEC 5.3 per row, as :func:`~pneumpc.control.predict_nb.stage_cost_nb`."""
    e = X[:, X_Y] - yd
    c = e * e + wabs * np.abs(e) + wE[0] * X[:, X_EV] + wE[1] * X[:, X_EP] + wE[2] * X[:, X_ECV]
    return np.where(np.isnan(c), np.inf, c)


def rollout_np(x0: np.ndarray, committed: np.ndarray, committed_sp: np.ndarray,
               seqs: np.ndarray, ndelta: int,
               yd: np.ndarray, wabs: np.ndarray, wE: np.ndarray, circuit: int,
               mp: np.ndarray, keep: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """Predict every row of ``seqs`` (S x Nm mode indices) and return its total cost.

    Returns ``(cost (S,), traj (d+Np+1, S, X_SIZE) or None)``; the trajectory
    is kept only with ``keep=True`` (tests).
    """
    S = seqs.shape[0]
    X = np.repeat(np.asarray(x0, dtype=np.float64)[None, :], S, axis=0)
    traj = [X] if keep else None
    for q, mq in enumerate(committed):
        X = advance_np(X, np.full(S, int(mq), dtype=np.int64), circuit, mp)
        if circuit != DPC:
            X[:, X_SP] = committed_sp[q + 1]     # switch in force is known (delay_steps_nb)
        if keep:
            traj.append(X)
    cost = np.zeros(S)
    i = 0
    for mv in range(seqs.shape[1]):
        m = np.ascontiguousarray(seqs[:, mv])
        for _ in range(ndelta):
            X = advance_np(X, m, circuit, mp)
            cost = cost + stage_cost_np(X, yd[i], wabs[i], wE)
            i += 1
            if keep:
                traj.append(X)
    return cost, (np.stack(traj) if keep else None)
