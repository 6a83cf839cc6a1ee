"""Compiled sub-step loop of the simulated plants (SPEC 3, 4).

One call of :func:`advance_period` integrates one whole control period
``Ts`` (``n_sub`` sub-steps of length ``h``) for either circuit. Python
only runs once per sample (delay line, measurement). Every physical formula
comes from :mod:`pneumpc.models` (the compiled ``*_kernel`` / ``*_nb``
functions); this module only composes them, adds the plant-only physics
(stick-slip event handling, hard stops, leakage, the thermal option) and
the integrator.

Integrator: classic 4th-order Runge-Kutta on the continuous state
``x[:N_INT]`` with a fixed sub-step and *located events*. Each sub-step is
first a trial with every discontinuous branch pinned to the one it starts
on (friction direction; with ``choke_blend = 0`` also each open valve's
choked/unchoked branch). If an event function changes sign over the trial,
the event is located by Illinois regula falsi on RK4 steps from the
sub-step start, the step is split just after it, the event is applied and
the rest is integrated with the branch pinned on the new side, so the
method keeps its order through the discontinuities (docs/plant.md §3):

* stick-slip (Karnopp, SPEC 2.7 [resolved]; decision D-P3): while stuck,
  ``y`` and ``v`` are frozen (``ydot = 0`` in the pressure equations). The
  carriage breaks away when ``|F_p|`` exceeds ``max(F_s(y), |F_d(y, 0+-)|)``
  in its direction; at a velocity reversal (or ``|v| < v_eps``) it sticks
  if ``|F_p|`` is below that threshold;
* hard stops: reaching ``y_min``/``y_max`` sets ``v = 0`` and the carriage
  is "stuck at the stop": it leaves only when ``F_p`` pulls away from the
  stop by more than the threshold (the stop absorbs any force into it);
* thermal option: the wall heat exchange is applied exactly (exponential
  relaxation of the gas temperature at constant mass and volume) after
  each sub-step (Lie splitting), so an infinite heat-transfer coefficient
  gives exactly isothermal gas.

State layout (indices below): the first ``N_INT`` entries are integrated by
RK4; the rest are updated per sub-step or per sample.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# packed-parameter slots: the single map of pneumpc.models.packed (numba freezes
# module-level int globals, imported or not, as compile-time constants)
from pneumpc.models.packed import (
    G_K,
    G_NTANK,
    G_PATM,
    G_R,
    G_RHO0,
    G_T,
    G_T0,
    G_T1,
    GEO_AA,
    GEO_AB,
    GEO_L,
    GEO_M,
    GEO_VA0,
    GEO_VB0,
    GEO_VT,
    GEO_VT0,
    GEO_YMAX,
    GEO_YMIN,
    PB_NMAX,
    PB_NMIN,
    PB_PMAX,
    PB_PMIN,
    PB_WMAX,
    PB_WMIN,
    VC_B,
    VC_CC,
    VC_CU,
    VC_POWER,
)
from pneumpc.models.inline import (
    acceleration_nb,
    arx_step,
    coil_power_step,
    dpa_dt_nb,
    dpb_dt_nb,
    dynamic_friction_kernel,
    friction_force_kernel,
    iso6358_flow,
    pneumatic_force_nb,
    pump_flow_kernel,
    pump_power_kernel,
    static_friction_kernel,
    tank_dpdt_plant_nb,
    volume_a_nb,
    volume_b_nb,
)

# ---------------------------------------------------------------- state
(X_Y, X_V, X_PA, X_PB, X_PT, X_MA, X_MB, X_MT, X_EPA, X_EPB,
 X_MPUMPA, X_MPUMPB, X_MEV1, X_MEV2, X_MLEAK, X_MPL, X_MCV1, X_MCV2, X_MTLEAK) = range(19)
N_INT = 19
X_FA, X_FB, X_FT, X_STUCK = range(19, 23)
N_STATE = 23

# ---------------------------------------------------------------- options
(O_DPC, O_RLAM, O_LEAK_C, O_LEAK_B, O_PL_C, O_PL_B, O_THERMAL, O_HA_A, O_HA_B,
 O_HA_T, O_TWALL, O_VEPS, O_INTERP, O_FILT_A, O_FILT_B, O_STALL_A, O_STALL_B,
 O_BLEND, O_TLEAK_C, O_TLEAK_B) = range(20)
N_OPTS = 20

# ---------------------------------------------------------------- status
OK, ERR_NONFINITE, ERR_PRESSURE = 0, 1, 2



@njit(inline="always")
def _laminar_flow(hi, r, cc, cu, b, rho0, T0, T1, r_lam):  # pragma: no cover - compiled
    """Laminar end-zone of ``orifice_flow`` [kg/s], for ``r = p_low/p_high > r_lam``:
    the ISO 6358 flow at ``r_lam`` (upstream ``hi`` [Pa]) scaled linearly to 0 at ``r = 1``."""
    return iso6358_flow(hi, r_lam * hi, cc, cu, b, rho0, T0, T1) * (1.0 - r) / (1.0 - r_lam)


@njit(cache=True)
def orifice_flow(p_up, p_down, cc, cu, b, rho0, T0, T1, r_lam, force, blend):  # pragma: no cover
    """ISO 6358 flow (SPEC 2.4) with a laminar end-zone for ``r > r_lam`` [kg/s].

    For pressure ratios ``r = p_low/p_high`` above ``r_lam`` the flow is the
    ISO value at ``r_lam`` scaled linearly to zero at ``r = 1`` (the
    laminar regime of ISO 6358-3). This removes the infinite slope of
    ``sqrt(1 - x^2)`` at ``r = 1``, which otherwise makes any explicit
    integrator chatter around pressure equalisation. ``r_lam >= 1``
    disables it (pure ISO 6358). Negative for reverse flow.

    SPEC 2.4's separate conductances make the flow jump at ``r = b``
    (C_choked != C_unchoked, up to 40 %). With ``blend > 0`` the jump is
    spread by a C1 smooth step over ``b < r < b + blend`` (a real valve has
    no jump; without it an exhaust against a compressing piston slides
    along ``r = b`` and any fixed-step integrator chatters there). With
    ``blend = 0`` the jump is kept and ``force`` pins the branch while the
    plant locates the switch as an event (0: by the pressure ratio;
    1: choked, 2: unchoked, each continued past ``r = b``).
    """
    hi = p_up if p_up >= p_down else p_down
    lo = p_down if p_up >= p_down else p_up
    if force == 1:  # choked branch, continued past r = b
        m = iso6358_flow(hi, 0.0, cc, cu, b, rho0, T0, T1)
        return m if p_up >= p_down else -m
    if force == 2:  # unchoked branch, continued below r = b (flat there: C1 extension)
        cc = cu
    if hi <= 0.0:
        return 0.0
    r = lo / hi
    if blend > 0.0 and cc != cu and b < r < b + blend:
        mc = iso6358_flow(hi, 0.0, cc, cu, b, rho0, T0, T1)  # choked value
        if r > r_lam:
            mu = _laminar_flow(hi, r, cc, cu, b, rho0, T0, T1, r_lam)
        else:
            mu = iso6358_flow(hi, lo, cc, cu, b, rho0, T0, T1)
        xi = (r - b) / blend
        m = mc + (mu - mc) * xi * xi * (3.0 - 2.0 * xi)
        return m if p_up >= p_down else -m
    if r_lam >= 1.0 or r <= r_lam:
        return iso6358_flow(p_up, p_down, cc, cu, b, rho0, T0, T1)
    m = _laminar_flow(hi, r, cc, cu, b, rho0, T0, T1, r_lam)
    return m if p_up >= p_down else -m


@njit(cache=True)
def _carried(flow, T_from, T_to):  # pragma: no cover - compiled
    """Enthalpy-carrying temperature of a signed flow ``from -> to`` times the flow [kg K/s]."""
    return flow * (T_from if flow >= 0.0 else T_to)


@njit(cache=True)
def derivatives(x, dx, stuck, vdir, lock, cv1, cv2, ev1, ev2, nA, nB, drvA, drvB, gas, geom, valves,
                pump_flow, pump_power, pump_bounds, fr_static, fr_pos, fr_neg,
                opts, flows):  # pragma: no cover - compiled
    """Time derivative of the integrated state ``x[:N_INT]`` into ``dx``.

    ``vdir`` (+1/-1, or 0 = by the sign of v) pins the dynamic-friction
    branch for a whole step: after a breakaway (at exactly ``v = 0`` the
    ``v -> 0`` limit of that direction replaces ``F_s``; the instant has
    measure zero, so the solution is unchanged) and on both sides of a
    located velocity reversal. ``lock`` (4 ints, CV1, CV2, EV1, EV2) pins
    the ISO 6358 branch of each valve the same way (see ``orifice_flow``).
    Pinning keeps every RK stage of a step on one branch, so the integrator
    keeps its order through these discontinuities.

    ``flows`` (length 8) receives the instantaneous mass flows [kg/s]:
    m3 (into A via CV1), m1 (into B via CV2), m4 (EV1 out), m2 (EV2 out),
    rod leak out of B, piston leak A->B, pump A flow, pump B flow.
    """
    K = gas[G_K]
    R = gas[G_R]
    T = gas[G_T]
    T0 = gas[G_T0]
    T1 = gas[G_T1]
    Patm = gas[G_PATM]
    rho0 = gas[G_RHO0]
    A_a = geom[GEO_AA]
    A_b = geom[GEO_AB]
    L = geom[GEO_L]
    V_a0 = geom[GEO_VA0]
    V_b0 = geom[GEO_VB0]
    V_tank = geom[GEO_VT] + geom[GEO_VT0]
    dpc = opts[O_DPC] > 0.5
    thermal = opts[O_THERMAL] > 0.5
    r_lam = opts[O_RLAM]
    blend = opts[O_BLEND]

    y = x[X_Y]
    v = x[X_V]
    Pa = x[X_PA]
    Pb = x[X_PB]
    Pt = x[X_PT]
    ydot = 0.0 if stuck else v

    # gas temperatures: fixed T (SPEC 2.2) or from P V = m R T (thermal option)
    Ta = T
    Tb = T
    Tt = T
    if thermal:
        Ta = Pa * volume_a_nb(y, A_a, V_a0) / (x[X_MA] * R)
        Tb = Pb * volume_b_nb(y, A_b, L, V_b0) / (x[X_MB] * R)
        if not dpc:
            Tt = Pt * V_tank / (x[X_MT] * R)
    Tsup = T  # pump outlet air temperature (assumed room temperature)

    # --- pumps (SPEC 2.6): outlet = chamber (DPC) or tank (VC)
    pbA = pump_bounds[0]
    pbB = pump_bounds[1]
    pA_out = Pa if dpc else Pt
    qA = pump_flow_kernel(nA, pA_out, pump_flow[0], pbA[PB_NMIN], pbA[PB_NMAX],
                          pbA[PB_PMIN], pbA[PB_PMAX])
    wA = pump_power_kernel(nA, pA_out, pump_power[0], pbA[PB_NMIN], pbA[PB_NMAX],
                           pbA[PB_PMIN], pbA[PB_PMAX], pbA[PB_WMIN], pbA[PB_WMAX])
    qB = 0.0
    wB = 0.0
    if dpc:
        qB = pump_flow_kernel(nB, Pb, pump_flow[1], pbB[PB_NMIN], pbB[PB_NMAX],
                              pbB[PB_PMIN], pbB[PB_PMAX])
        wB = pump_power_kernel(nB, Pb, pump_power[1], pbB[PB_NMIN], pbB[PB_NMAX],
                               pbB[PB_PMIN], pbB[PB_PMAX], pbB[PB_WMIN], pbB[PB_WMAX])
    # stall (SPEC 2.6 working limits): no flow at or above the stall pressure
    if pA_out >= opts[O_STALL_A]:
        qA = 0.0
    if dpc and Pb >= opts[O_STALL_B]:
        qB = 0.0
    # a motor driver does not regenerate: electrical power is never negative; and a
    # motor the driver does not energise (speed setpoint 0, coasting down) draws none
    # (decision D-P7)
    if wA < 0.0 or drvA == 0.0:
        wA = 0.0
    if wB < 0.0 or drvB == 0.0:
        wB = 0.0

    # --- valve flows (SPEC 2.4); hA, hB, ht: enthalpy flows / T  [kg/s]
    m3 = 0.0
    m1 = 0.0
    m4 = 0.0
    m2 = 0.0
    ha = 0.0
    hb = 0.0
    ht = 0.0
    if dpc:
        # pump output straight into the chamber through CV1/CV2 (SPEC 2.4):
        # the charge valve stops back-flow, the pump flow is never negative
        if cv1:
            m3 = qA
            ha += qA * Tsup
        if cv2:
            m1 = qB
            hb += qB * Tsup
    else:
        ht += qA * Tsup
        if cv1:
            c = valves[0]
            Tup = (Tt if Pt >= Pa else Ta) if thermal else T1
            m3 = orifice_flow(Pt, Pa, c[VC_CC], c[VC_CU], c[VC_B], rho0, T0, Tup,
                              r_lam, lock[0], blend)
            e = _carried(m3, Tt, Ta)
            ha += e
            ht -= e
        if cv2:
            c = valves[1]
            Tup = (Tt if Pt >= Pb else Tb) if thermal else T1
            m1 = orifice_flow(Pt, Pb, c[VC_CC], c[VC_CU], c[VC_B], rho0, T0, Tup,
                              r_lam, lock[1], blend)
            e = _carried(m1, Tt, Tb)
            hb += e
            ht -= e
    if ev1:
        c = valves[2]
        Tup = (Ta if Pa >= Patm else T) if thermal else T1
        m4 = orifice_flow(Pa, Patm, c[VC_CC], c[VC_CU], c[VC_B], rho0, T0, Tup, r_lam,
                          lock[2], blend)
        ha -= _carried(m4, Ta, T)
    if ev2:
        c = valves[3]
        Tup = (Tb if Pb >= Patm else T) if thermal else T1
        m2 = orifice_flow(Pb, Patm, c[VC_CC], c[VC_CU], c[VC_B], rho0, T0, Tup, r_lam,
                          lock[3], blend)
        hb -= _carried(m2, Tb, T)
    # rod-seal leak B -> atmosphere, piston-seal leak A -> B (SPEC 4)
    mleak = 0.0
    if opts[O_LEAK_C] > 0.0:
        Tup = (Tb if Pb >= Patm else T) if thermal else T1
        mleak = orifice_flow(Pb, Patm, opts[O_LEAK_C], opts[O_LEAK_C], opts[O_LEAK_B],
                             rho0, T0, Tup, r_lam, 0, 0.0)
        hb -= _carried(mleak, Tb, T)
    mpl = 0.0
    if opts[O_PL_C] > 0.0:
        Tup = (Ta if Pa >= Pb else Tb) if thermal else T1
        mpl = orifice_flow(Pa, Pb, opts[O_PL_C], opts[O_PL_C], opts[O_PL_B],
                           rho0, T0, Tup, r_lam, 0, 0.0)
        e = _carried(mpl, Ta, Tb)
        ha -= e
        hb += e

    # VC tank leak -> atmosphere (plant.tank_leak_conductance; 0 = none): an ISO 6358
    # orifice like the rod leak, carrying the tank gas's enthalpy out
    mtleak = 0.0
    if not dpc and opts[O_TLEAK_C] > 0.0:
        Tup = (Tt if Pt >= Patm else T) if thermal else T1
        mtleak = orifice_flow(Pt, Patm, opts[O_TLEAK_C], opts[O_TLEAK_C], opts[O_TLEAK_B],
                              rho0, T0, Tup, r_lam, 0, 0.0)
        ht -= _carried(mtleak, Tt, T)

    mdot_a = m3 - m4 - mpl
    mdot_b = m1 - m2 - mleak + mpl
    mdot_t = 0.0 if dpc else qA - m3 - m1 - mtleak

    # --- pressures: SPEC 2.2 (fixed T) or the energy balance (thermal):
    # V dP/dt = K R (sum T_in mdot_in - T_c mdot_out) - K P dV/dt, i.e. the
    # SPEC 2.2 kernel with the enthalpy flow / T as its "mass flow".
    if thermal:
        dx[X_PA] = dpa_dt_nb(Pa, y, ydot, ha / T, K, R, T, A_a, V_a0)
        dx[X_PB] = dpb_dt_nb(Pb, y, ydot, hb / T, K, R, T, A_b, L, V_b0)
        dx[X_PT] = 0.0 if dpc else tank_dpdt_plant_nb(ht / T, K, R, T, geom[GEO_VT], geom[GEO_VT0])
    else:
        dx[X_PA] = dpa_dt_nb(Pa, y, ydot, mdot_a, K, R, T, A_a, V_a0)
        dx[X_PB] = dpb_dt_nb(Pb, y, ydot, mdot_b, K, R, T, A_b, L, V_b0)
        dx[X_PT] = 0.0 if dpc else tank_dpdt_plant_nb(mdot_t, gas[G_NTANK], R, T,
                                                      geom[GEO_VT], geom[GEO_VT0])

    # --- motion (SPEC 2.2, 2.7)
    if stuck:
        dx[X_Y] = 0.0
        dx[X_V] = 0.0
    else:
        Fp = pneumatic_force_nb(Pa, Pb, A_a, A_b, Patm)
        if vdir != 0.0:  # branch pinned: breakaway, or locating a velocity reversal
            c = fr_pos if vdir > 0.0 else fr_neg
            Ff = dynamic_friction_kernel(y, v if v != 0.0 else vdir * 1e-300, c, c)
        else:
            Ff = friction_force_kernel(y, v, Fp, fr_static, fr_pos, fr_neg)
        dx[X_Y] = v
        dx[X_V] = acceleration_nb(Fp, Ff, geom[GEO_M])

    # --- masses and meters
    dx[X_MA] = mdot_a
    dx[X_MB] = mdot_b
    dx[X_MT] = mdot_t
    dx[X_EPA] = wA
    dx[X_EPB] = wB
    dx[X_MPUMPA] = m3 if dpc else qA
    dx[X_MPUMPB] = m1 if dpc else 0.0
    dx[X_MEV1] = m4
    dx[X_MEV2] = m2
    dx[X_MLEAK] = mleak
    dx[X_MPL] = mpl
    dx[X_MCV1] = m3
    dx[X_MCV2] = m1
    dx[X_MTLEAK] = mtleak
    flows[0] = m3
    flows[1] = m1
    flows[2] = m4
    flows[3] = m2
    flows[4] = mleak
    flows[5] = mpl
    flows[6] = qA
    flows[7] = qB


@njit(cache=True)
def _relax_temperature(P, m, V, R, K, hA, Tw, h):  # pragma: no cover - compiled
    """Exact wall heat exchange over ``h`` at constant m, V: new pressure [Pa]."""
    Tg = P * V / (m * R)
    cv = R / (K - 1.0)
    if hA == np.inf:
        a = 0.0
    else:
        a = math.exp(-hA * h / (m * cv))
    Tn = Tw + (Tg - Tw) * a
    return m * R * Tn / V


(EV_NONE, EV_CV1, EV_CV2, EV_EV1, EV_EV2, EV_REVERSAL, EV_STOP_LO, EV_STOP_HI,
 EV_BREAKAWAY) = range(9)
N_REFINE = 40  # max iterations locating an event inside a sub-step (to 1e-6 of it)
MAX_EVENTS = 20  # events located per sub-step; further ones are integrated through


@njit(cache=True)
def _rk4(x, xo, t0, dt, stuck, vdir, lock, cv1, cv2, ev1, ev2, spd, interp, Ts,
         gas, geom, valves, pump_flow, pump_power, pump_bounds, fr_static, fr_pos, fr_neg,
         opts, work, fl):  # pragma: no cover - compiled
    """Classic RK4 step of length ``dt`` from ``x`` (at period time ``t0``) into ``xo``.

    Motor speeds at the stage times: linear between n[k] (t = 0) and n[k+1]
    (t = Ts) when ``interp``, else held at n[k]; ``spd`` = (n_A[k],
    n_A[k+1], n_B[k], n_B[k+1], driven_A, driven_B), the last two 1.0 while the
    motor's speed setpoint is > 0 in this period (D-P7). ``work`` (5, N_STATE) is scratch: the four
    stage slopes and the stage state. Entries past ``N_INT`` are copied
    unchanged.
    """
    n0a = spd[0]
    n1a = spd[1]
    n0b = spd[2]
    n1b = spd[3]
    drvA = spd[4]
    drvB = spd[5]
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    xs = work[4]
    if interp:
        fa0 = t0 / Ts
        fam = (t0 + 0.5 * dt) / Ts
        fa1 = (t0 + dt) / Ts
    else:
        fa0 = 0.0
        fam = 0.0
        fa1 = 0.0
    nA0 = n0a + (n1a - n0a) * fa0
    nAm = n0a + (n1a - n0a) * fam
    nA1 = n0a + (n1a - n0a) * fa1
    nB0 = n0b + (n1b - n0b) * fa0
    nBm = n0b + (n1b - n0b) * fam
    nB1 = n0b + (n1b - n0b) * fa1
    derivatives(x, k1, stuck, vdir, lock, cv1, cv2, ev1, ev2, nA0, nB0, drvA, drvB, gas, geom, valves,
                pump_flow, pump_power, pump_bounds, fr_static, fr_pos, fr_neg, opts, fl)
    for i in range(N_INT):
        xs[i] = x[i] + 0.5 * dt * k1[i]
    derivatives(xs, k2, stuck, vdir, lock, cv1, cv2, ev1, ev2, nAm, nBm, drvA, drvB, gas, geom, valves,
                pump_flow, pump_power, pump_bounds, fr_static, fr_pos, fr_neg, opts, fl)
    for i in range(N_INT):
        xs[i] = x[i] + 0.5 * dt * k2[i]
    derivatives(xs, k3, stuck, vdir, lock, cv1, cv2, ev1, ev2, nAm, nBm, drvA, drvB, gas, geom, valves,
                pump_flow, pump_power, pump_bounds, fr_static, fr_pos, fr_neg, opts, fl)
    for i in range(N_INT):
        xs[i] = x[i] + dt * k3[i]
    derivatives(xs, k4, stuck, vdir, lock, cv1, cv2, ev1, ev2, nA1, nB1, drvA, drvB, gas, geom, valves,
                pump_flow, pump_power, pump_bounds, fr_static, fr_pos, fr_neg, opts, fl)
    for i in range(N_INT):
        xo[i] = x[i] + dt * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) / 6.0
    for i in range(N_INT, x.size):
        xo[i] = x[i]


@njit(cache=True)
def _ratio_gap(p1, p2, b):  # pragma: no cover - compiled
    """``r - b`` with ``r = p_low / p_high``: its sign is the ISO 6358 regime."""
    hi = p1 if p1 >= p2 else p2
    lo = p2 if p1 >= p2 else p1
    return lo / hi - b


@njit(cache=True)
def _crossing(g0, g1, theta, ev, code):  # pragma: no cover - compiled
    """Earliest sign change so far: linear estimate of where ``g`` crosses 0."""
    if (g0 < 0.0) != (g1 < 0.0) and g0 != g1:
        th = g0 / (g0 - g1)
        if 1e-9 < th < theta:
            return th, code
    return theta, ev


@njit(cache=True)
def _hold_threshold(y, Fp, fr_static, fr_pos, fr_neg):  # pragma: no cover - compiled
    """Pneumatic force [N] that must be exceeded, in the direction of ``Fp``, to move from rest.

    ``max(F_s(y), |F_d(y, 0+-)|)``: the Karnopp breakaway force, and (Filippov)
    the dynamic friction at zero speed in that direction -- where the fits
    make ``|F_d(y, 0)| > F_s(y)`` (e.g. F_dp for y > 0.076 m) a force
    between the two cannot keep the carriage moving, so it stays at rest
    instead of chattering.
    """
    Fs = static_friction_kernel(y, fr_static)
    Fd0 = abs(dynamic_friction_kernel(y, 1e-300 if Fp >= 0.0 else -1e-300, fr_pos, fr_neg))
    return Fs if Fs > Fd0 else Fd0


@njit(cache=True)
def _breakaway_gap(x, geom, gas, fr_static, fr_pos, fr_neg):  # pragma: no cover - compiled
    """How far the pneumatic force exceeds what holds the carriage [N] (> 0: it moves).

    Mid-travel: ``|F_p| - threshold``; at a stop only a force away from it counts.
    """
    y = x[X_Y]
    Fp = pneumatic_force_nb(x[X_PA], x[X_PB], geom[GEO_AA], geom[GEO_AB], gas[G_PATM])
    if y <= geom[GEO_YMIN]:
        return Fp - _hold_threshold(y, 1.0, fr_static, fr_pos, fr_neg)
    if y >= geom[GEO_YMAX]:
        return -Fp - _hold_threshold(y, -1.0, fr_static, fr_pos, fr_neg)
    return abs(Fp) - _hold_threshold(y, Fp, fr_static, fr_pos, fr_neg)


@njit(cache=True)
def _event_g(x, ev, gas, geom, valves, fr_static, fr_pos, fr_neg):  # pragma: no cover - compiled
    """Event function of kind ``ev`` at state ``x``; the event is its sign change."""
    Patm = gas[G_PATM]
    if ev == EV_CV1:
        return _ratio_gap(x[X_PT], x[X_PA], valves[0, VC_B])
    if ev == EV_CV2:
        return _ratio_gap(x[X_PT], x[X_PB], valves[1, VC_B])
    if ev == EV_EV1:
        return _ratio_gap(x[X_PA], Patm, valves[2, VC_B])
    if ev == EV_EV2:
        return _ratio_gap(x[X_PB], Patm, valves[3, VC_B])
    if ev == EV_REVERSAL:
        return x[X_V]
    if ev == EV_STOP_LO:
        return x[X_Y] - geom[GEO_YMIN]
    if ev == EV_STOP_HI:
        return x[X_Y] - geom[GEO_YMAX]
    return _breakaway_gap(x, geom, gas, fr_static, fr_pos, fr_neg)


@njit(cache=True)
def _first_event(x0, x1, stuck, cv1, cv2, ev1, ev2, gas, geom, valves, dpc,
                 fr_static, fr_pos, fr_neg, theta_max, valve_events):  # pragma: no cover - compiled
    """First event inside a trial sub-step ``x0 -> x1``: (linear estimate of its
    fraction ``theta`` of the step, kind), ``(1.0, EV_NONE)`` if none.

    Events: an open valve switching between the choked and unchoked branch
    of SPEC 2.4 (the flow jumps there, C_choked != C_unchoked), a velocity
    reversal, reaching a hard stop, the breakaway of a stuck carriage
    (``|F_p|`` reaching ``F_s``). Only crossings before ``theta_max`` count.
    """
    theta = theta_max
    ev = EV_NONE
    kinds = (EV_CV1, EV_CV2, EV_EV1, EV_EV2)
    opened = (cv1 == 1 and not dpc and valve_events, cv2 == 1 and not dpc and valve_events,
              ev1 == 1 and valve_events, ev2 == 1 and valve_events)
    for j in range(4):
        if opened[j]:
            g0 = _event_g(x0, kinds[j], gas, geom, valves, fr_static, fr_pos, fr_neg)
            g1 = _event_g(x1, kinds[j], gas, geom, valves, fr_static, fr_pos, fr_neg)
            theta, ev = _crossing(g0, g1, theta, ev, kinds[j])
    if stuck:
        theta, ev = _crossing(_breakaway_gap(x0, geom, gas, fr_static, fr_pos, fr_neg),
                              _breakaway_gap(x1, geom, gas, fr_static, fr_pos, fr_neg),
                              theta, ev, EV_BREAKAWAY)
    else:
        if x0[X_V] != 0.0:
            theta, ev = _crossing(x0[X_V], x1[X_V], theta, ev, EV_REVERSAL)
        if x1[X_Y] < geom[GEO_YMIN]:
            theta, ev = _crossing(x0[X_Y] - geom[GEO_YMIN], x1[X_Y] - geom[GEO_YMIN],
                                  theta, ev, EV_STOP_LO)
        if x1[X_Y] > geom[GEO_YMAX]:
            theta, ev = _crossing(x0[X_Y] - geom[GEO_YMAX], x1[X_Y] - geom[GEO_YMAX],
                                  theta, ev, EV_STOP_HI)
    return theta, ev


@njit(cache=True)
def _pin(ev, x, lock, gas, geom, valves, fr_static, fr_pos, fr_neg):  # pragma: no cover - compiled
    """Pin the ISO branch of the valve of event ``ev`` to the one it has at ``x``."""
    if EV_CV1 <= ev <= EV_EV2:
        g = _event_g(x, ev, gas, geom, valves, fr_static, fr_pos, fr_neg)
        lock[ev - EV_CV1] = 1 if g <= 0.0 else 2


@njit(cache=True)
def _locate(xa, xe, xm, t, span, ev, stuck, vdir, lock, cv1, cv2, ev1, ev2, spd, interp, Ts,
            gas, geom, valves, pump_flow, pump_power, pump_bounds, fr_static, fr_pos, fr_neg,
            opts, work, fl):  # pragma: no cover - compiled
    """Locate the sign change of event ``ev`` between ``xa`` (time ``t``) and ``xe``
    (``t + span``) by Illinois regula falsi on ``g(RK4(xa, theta*span))``.

    Returns the fraction ``hi`` of ``span`` just *after* the sign change (the
    bracket ends < 1e-6 wide) and leaves the state there in ``xm``: a step
    ending there straddles the event negligibly and the next one starts on
    the new side, so all its stages see the post-event branch.
    """
    lo = 0.0
    hi = 1.0
    glo = _event_g(xa, ev, gas, geom, valves, fr_static, fr_pos, fr_neg)
    ghi = _event_g(xe, ev, gas, geom, valves, fr_static, fr_pos, fr_neg)
    for i in range(xm.size):
        xm[i] = xe[i]
    side = 0
    have_hi = True  # xm holds the state at hi
    for it in range(N_REFINE):
        # Illinois steps (the branches are pinned, so g(theta) is smooth); bisection
        # as a fallback if it has not converged after a few steps
        if it >= 8 or glo == ghi:
            th = 0.5 * (lo + hi)
        else:
            th = lo + (hi - lo) * glo / (glo - ghi)
        if not (lo < th < hi):
            th = 0.5 * (lo + hi)
        _rk4(xa, xm, t, th * span, stuck, vdir, lock, cv1, cv2, ev1, ev2, spd, interp, Ts, gas,
             geom, valves, pump_flow, pump_power, pump_bounds, fr_static, fr_pos, fr_neg, opts,
             work, fl)
        g = _event_g(xm, ev, gas, geom, valves, fr_static, fr_pos, fr_neg)
        if (g < 0.0) == (glo < 0.0) and g != 0.0:
            lo = th
            glo = g
            have_hi = False
            if side == -1:
                ghi *= 0.5
            side = -1
        else:
            hi = th
            ghi = g
            have_hi = True
            if side == 1:
                glo *= 0.5
            side = 1
            if g == 0.0:
                break
        if hi - lo < 1e-6:
            break
    if not have_hi:
        _rk4(xa, xm, t, hi * span, stuck, vdir, lock, cv1, cv2, ev1, ev2, spd, interp, Ts, gas,
             geom, valves, pump_flow, pump_power, pump_bounds, fr_static, fr_pos, fr_neg, opts,
             work, fl)
    return hi


@njit(cache=True)
def advance_period(x, n_hist, u_hist, u_a, u_b, u_next_a, u_next_b, cv1, cv2, ev1, ev2,
                   coil, e_valve,
                   gas, geom, valves, coil_decay, pump_flow, pump_power, pump_bounds,
                   arx_a, arx_b, arx_delay, fr_static, fr_pos, fr_neg, Ts,
                   opts, n_sub, h, x_last):  # pragma: no cover - compiled
    """Advance the plant by one control period ``Ts``.

    Parameters
    ----------
    x : (N_STATE,) float array, updated in place.
    n_hist : (2, na) past speeds per pump, most recent first (n[k], n[k-1], ...) [RPM].
    u_hist : (2, nu) applied speed inputs, most recent first (u[k-1], ...) [RPM]; the
        new inputs ``u_a``, ``u_b`` (in force during this period) are pushed first.
    u_next_a, u_next_b : inputs that will be in force during the *next* period,
        u[k+1] [RPM] (the head of the actuation delay line), NaN when not known yet
        (no actuation delay). Only an ARX delay of 0 reads them: n[k+1] then
        depends on u[k+1] (the plant refuses ARX delay 0 without an actuation delay).
    cv1, cv2, ev1, ev2 : 0/1 valve states in force during the period (after the delay).
    coil : (4,) coil powers p_i[k-1] -> p_i[k] [W]; e_valve : (4,) valve energy [J].
    x_last : (N_STATE,) scratch: the state at the start of the current sub-step
        (the last good one if the sub-step fails).

    Returns
    -------
    status : int
        ``OK``, or ``ERR_NONFINITE`` / ``ERR_PRESSURE`` when a sub-step produced a
        non-finite value or a pressure (or thermal mass) <= 0; ``x`` is then
        invalid -- the caller keeps the state at the start of the period.
    """
    # 1. motor speeds at Ts (SPEC 2.6): push u[k], compute n[k+1] from u[k+1-delay-j];
    #    ucat = (u[k+1], u[k], u[k-1], ...) is the input history as arx_step indexes it
    #    for the output n[k+1] (ucat[delay + j] = u[k+1-delay-j]), exactly for any delay >= 0
    nu = u_hist.shape[1]
    for p in range(2):
        for j in range(nu - 1, 0, -1):
            u_hist[p, j] = u_hist[p, j - 1]
    u_hist[0, 0] = u_a
    u_hist[1, 0] = u_b
    ucat = np.empty((2, nu + 1))
    ucat[0, 0] = u_next_a
    ucat[1, 0] = u_next_b
    for p in range(2):
        for j in range(nu):
            ucat[p, j + 1] = u_hist[p, j]
    n0a = n_hist[0, 0]
    n0b = n_hist[1, 0]
    n1a = arx_step(n_hist[0], ucat[0], arx_a[0], arx_b[0], arx_delay[0])
    n1b = arx_step(n_hist[1], ucat[1], arx_a[1], arx_b[1], arx_delay[1])
    interp = opts[O_INTERP] > 0.5

    # 2. coil power filter per sample (SPEC 2.5), energy over the period
    cmd = (cv1, cv2, ev1, ev2)
    for i in range(4):
        coil[i] = coil_power_step(coil[i], float(cmd[i]), valves[i, VC_POWER], coil_decay)
        e_valve[i] += coil[i] * Ts

    # 3. sub-steps
    work = np.empty((5, N_STATE))
    spd = np.array([n0a, n1a, n0b, n1b, 1.0 if u_a > 0.0 else 0.0, 1.0 if u_b > 0.0 else 0.0])
    fl = np.empty(8)
    K = gas[G_K]
    R = gas[G_R]
    Patm = gas[G_PATM]
    A_a = geom[GEO_AA]
    A_b = geom[GEO_AB]
    L = geom[GEO_L]
    ymin = geom[GEO_YMIN]
    ymax = geom[GEO_YMAX]
    thermal = opts[O_THERMAL] > 0.5
    dpc = opts[O_DPC] > 0.5
    veps = opts[O_VEPS]
    valve_events = opts[O_BLEND] <= 0.0  # the ISO jump at r = b is kept: locate it
    fa = opts[O_FILT_A]
    fb = opts[O_FILT_B]
    xm = x.copy()
    xn = x.copy()
    xa = x.copy()
    xe = x.copy()
    lock = np.zeros(4, dtype=np.int64)
    for s in range(n_sub):
        for i in range(N_STATE):
            x_last[i] = x[i]
        t0 = s * h

        # breakaway check (Karnopp / hard stop release)
        stuck = x[X_STUCK] > 0.5
        vdir = 0.0
        for j in range(4):
            lock[j] = 0
        if stuck:
            Fp = pneumatic_force_nb(x[X_PA], x[X_PB], A_a, A_b, Patm)
            if _breakaway_gap(x, geom, gas, fr_static, fr_pos, fr_neg) > 0.0:
                stuck = False
                x[X_STUCK] = 0.0
                vdir = 1.0 if Fp > 0.0 else -1.0
        # pin every discontinuous branch to the one the sub-step starts on: the trial
        # step is then smooth, and a branch change shows up as a sign change of its event
        # function at the end of the trial, located exactly and applied by the loop below
        if not stuck and vdir == 0.0 and x[X_V] != 0.0:
            vdir = 1.0 if x[X_V] > 0.0 else -1.0
        if valve_events:
            opened = (cv1 == 1 and not dpc, cv2 == 1 and not dpc, ev1 == 1, ev2 == 1)
            for j in range(4):
                if opened[j]:
                    _pin(EV_CV1 + j, x, lock, gas, geom, valves, fr_static, fr_pos, fr_neg)

        # RK4 with event location: a trial step; if an event falls inside it, integrate
        # up to just after the event, apply it, and continue with the rest of the step
        for i in range(N_STATE):
            xa[i] = x[i]
        t = t0
        rem = h
        v_old = xa[X_V]
        done = False
        for _e in range(MAX_EVENTS):
            _rk4(xa, xn, t, rem, stuck, vdir, lock, cv1, cv2, ev1, ev2, spd, interp, Ts, gas,
                 geom, valves, pump_flow, pump_power, pump_bounds, fr_static, fr_pos, fr_neg,
                 opts, work, fl)
            theta, ev = _first_event(xa, xn, stuck, cv1, cv2, ev1, ev2, gas, geom, valves,
                                     dpc, fr_static, fr_pos, fr_neg, 1.0, valve_events)
            if ev == EV_NONE:
                done = True
                break
            # locate it; if another event turns out to come first, locate that one instead
            span = rem
            for i in range(N_STATE):
                xe[i] = xn[i]
            for _c in range(3):
                frac = _locate(xa, xe, xm, t, span, ev, stuck, vdir, lock, cv1, cv2, ev1, ev2,
                               spd, interp, Ts, gas, geom, valves, pump_flow,
                               pump_power, pump_bounds, fr_static, fr_pos, fr_neg, opts,
                               work, fl)
                _th, ev_first = _first_event(xa, xm, stuck, cv1, cv2, ev1, ev2, gas, geom,
                                             valves, dpc, fr_static, fr_pos, fr_neg, 1.0 - 1e-6,
                                             valve_events)
                if ev_first == EV_NONE or ev_first == ev:
                    break
                span = frac * span
                ev = ev_first
                for i in range(N_STATE):
                    xe[i] = xm[i]
            dt1 = frac * span
            # apply the event at xm; after it, pin the branch on the other side
            if ev <= EV_EV2:
                lock[ev - EV_CV1] = 3 - lock[ev - EV_CV1]
            if ev == EV_STOP_LO or ev == EV_STOP_HI:
                xm[X_Y] = ymin if ev == EV_STOP_LO else ymax
                xm[X_V] = 0.0
                stuck = True
            elif ev == EV_REVERSAL:
                xm[X_V] = 0.0
                Fp = pneumatic_force_nb(xm[X_PA], xm[X_PB], A_a, A_b, Patm)
                if abs(Fp) <= _hold_threshold(xm[X_Y], Fp, fr_static, fr_pos, fr_neg):
                    stuck = True
                    vdir = 0.0
                else:
                    vdir = 1.0 if Fp > 0.0 else -1.0
            elif ev == EV_BREAKAWAY:
                Fp = pneumatic_force_nb(xm[X_PA], xm[X_PB], A_a, A_b, Patm)
                stuck = False
                vdir = 1.0 if Fp > 0.0 else -1.0
            xm[X_STUCK] = 1.0 if stuck else 0.0
            for i in range(N_STATE):
                xa[i] = xm[i]
            v_old = xa[X_V]
            t += dt1
            rem -= dt1
            if rem <= 1e-12 * h:
                for i in range(N_STATE):
                    xn[i] = xa[i]
                done = True
                break
        if not done:  # too many events in one sub-step: finish without locating more
            _rk4(xa, xn, t, rem, stuck, vdir, lock, cv1, cv2, ev1, ev2, spd, interp, Ts, gas,
                 geom, valves, pump_flow, pump_power, pump_bounds, fr_static, fr_pos, fr_neg,
                 opts, work, fl)
        x[X_STUCK] = 1.0 if stuck else 0.0
        for i in range(N_INT):
            x[i] = xn[i]

        # end-of-step events (fallback): hard stops, then stick-slip
        if not stuck:
            y = x[X_Y]
            v = x[X_V]
            if y <= ymin and not (y == ymin and v > 0.0):
                x[X_Y] = ymin
                x[X_V] = 0.0
                x[X_STUCK] = 1.0
            elif y >= ymax and not (y == ymax and v < 0.0):
                x[X_Y] = ymax
                x[X_V] = 0.0
                x[X_STUCK] = 1.0
            else:
                crossed = (v_old > 0.0 and v <= 0.0) or (v_old < 0.0 and v >= 0.0) \
                    or abs(v) < veps
                if crossed:
                    Fp = pneumatic_force_nb(x[X_PA], x[X_PB], A_a, A_b, Patm)
                    if abs(Fp) <= _hold_threshold(y, Fp, fr_static, fr_pos, fr_neg):
                        x[X_V] = 0.0
                        x[X_STUCK] = 1.0

        # thermal option: exact wall heat exchange (splitting)
        if thermal:
            Tw = opts[O_TWALL]
            y = x[X_Y]
            x[X_PA] = _relax_temperature(x[X_PA], x[X_MA], volume_a_nb(y, A_a, geom[GEO_VA0]),
                                         R, K, opts[O_HA_A], Tw, h)
            x[X_PB] = _relax_temperature(x[X_PB], x[X_MB],
                                         volume_b_nb(y, A_b, L, geom[GEO_VB0]),
                                         R, K, opts[O_HA_B], Tw, h)
            if not dpc:
                x[X_PT] = _relax_temperature(x[X_PT], x[X_MT], geom[GEO_VT] + geom[GEO_VT0],
                                             R, K, opts[O_HA_T], Tw, h)

        # sensors: 5 Hz RC filters, exact for a linear pressure over the sub-step
        x[X_FA] = fa * x[X_FA] + (1.0 - fa) * x_last[X_PA] + fb * (x[X_PA] - x_last[X_PA])
        x[X_FB] = fa * x[X_FB] + (1.0 - fa) * x_last[X_PB] + fb * (x[X_PB] - x_last[X_PB])
        x[X_FT] = fa * x[X_FT] + (1.0 - fa) * x_last[X_PT] + fb * (x[X_PT] - x_last[X_PT])

        # blow-up guard
        for i in range(N_STATE):
            if not math.isfinite(x[i]):
                return ERR_NONFINITE
        if x[X_PA] <= 0.0 or x[X_PB] <= 0.0 or (not dpc and x[X_PT] <= 0.0):
            return ERR_PRESSURE
        if thermal and (x[X_MA] <= 0.0 or x[X_MB] <= 0.0 or (not dpc and x[X_MT] <= 0.0)):
            return ERR_PRESSURE

    # 4. speed history
    for p in range(2):
        for j in range(n_hist.shape[1] - 1, 0, -1):
            n_hist[p, j] = n_hist[p, j - 1]
    n_hist[0, 0] = n1a
    n_hist[1, 0] = n1b
    return OK
