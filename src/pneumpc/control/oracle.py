"""Test oracle: SPEC 5.2 and 5.3 transcribed line by line as a plain Python loop.

Not a production path (it is ~1000x slower than the compiled solver). It
reads its parameters straight from :class:`~pneumpc.params.SystemParams`
-- not from the packed model array -- and keeps every quantity in a named
local variable, so the vectorised and compiled predictions can be checked
against an independent reading of the spec. Formulas are the component
kernels of :mod:`pneumpc.models`, called one scalar at a time.

The state vector ``x0`` uses the layout of :mod:`pneumpc.control.layout`
only as a carrier of the initial values; ``X_ACC`` is recomputed here.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from pneumpc.control import layout as L
from pneumpc.models.cylinder import acceleration, dpa_dt, dpb_dt, pneumatic_force
from pneumpc.models.friction import friction_force_kernel
from pneumpc.models.pump import arx_step, pump_flow_kernel, pump_power_kernel
from pneumpc.models.tank import tank_dpdt_prediction_nb, tank_mass_flow
from pneumpc.models.valve import iso6358_flow
from pneumpc.modes import MODE_PUMP_A, MODE_PUMP_B, MODE_VALVES
from pneumpc.params import SystemParams

__all__ = ["oracle_rollout", "oracle_solve", "oracle_acceleration"]

# trajectory columns compared by the tests
COMPARED = (L.X_PA, L.X_PB, L.X_PT, L.X_Y, L.X_V, L.X_ACC, L.X_ACCP, L.X_SP,
            L.X_PC, L.X_PC + 1, L.X_PC + 2, L.X_PC + 3, L.X_EV, L.X_ECV, L.X_EP, L.X_NA, L.X_NB)


def _flow(p_up, p_down, valve, gas):
    return iso6358_flow(p_up, p_down, valve.c_choked, valve.c_unchoked, valve.b,
                        gas.rho0, gas.T0, gas.T1)


def _pflow(n, p, pump):
    return pump_flow_kernel(n, p, np.asarray(pump.flow_coeffs), pump.n_min, pump.n_max,
                            pump.P_min, pump.P_max)


def _ppower(n, p, pump):
    w = pump_power_kernel(n, p, np.asarray(pump.power_coeffs), pump.n_min, pump.n_max,
                          pump.P_min, pump.P_max, pump.p_min, pump.p_max)
    return w if w > 0.0 else 0.0          # D-C4: electrical power is never negative


def oracle_acceleration(pa: float, pb: float, y: float, v: float, p: SystemParams,
                        stick_velocity: float | None = None) -> float:
    """Step 8 of SPEC 5.2: pneumatic force, friction, Newton, stops.

    Friction: the static branch at ``v == 0`` exactly (literal), or, with
    ``stick_velocity`` [m/s] given (the breakaway rule), at ``|v| < stick_velocity``.
    """
    geo, fr = p.geometry, p.friction
    Fp = pneumatic_force(pa, pb, geo.A_a, geo.A_b, p.gas.P_atm)
    v_fr = 0.0 if stick_velocity is not None and abs(v) < stick_velocity else v
    Ff = friction_force_kernel(y, v_fr, Fp, np.asarray(fr.static), np.asarray(fr.dynamic_pos),
                               np.asarray(fr.dynamic_neg))
    acc = acceleration(Fp, Ff, geo.M)
    if y <= geo.y_min and v <= 0.0 and acc < 0.0:      # the stop absorbs the force (D-C3)
        acc = 0.0
    if y >= geo.y_max and v >= 0.0 and acc > 0.0:
        acc = 0.0
    return acc


def oracle_rollout(x0, committed, committed_sp, seq, ndelta, yd, wabs, wE, circuit, p: SystemParams,
                   substeps: int = 1, stick_velocity: float | None = None):
    """Predict one candidate (mode indices per move) from ``x0``; SPEC 5.2 step by step.

    ``substeps`` > 1 integrates the pressures with that many explicit-Euler
    sub-steps per Ts (flows recomputed, position and velocity interpolated
    linearly within the step); ``stick_velocity`` selects the breakaway
    friction rule (:func:`oracle_acceleration`). The defaults are the literal
    reading.

    Returns ``(cost, traj)`` with ``traj`` of shape ``(d + Np + 1, X_SIZE)``
    (only the :data:`COMPARED` columns are filled; the rest are NaN).
    """
    gas, geo, Ts = p.gas, p.geometry, p.timing.Ts
    pumpA, pumpB = p.pumps.A, p.pumps.B
    CV1, CV2, EV1, EV2 = p.valves.CV1, p.valves.CV2, p.valves.EV1, p.valves.EV2
    powers = (CV1.power_W, CV2.power_W, EV1.power_W, EV2.power_W)
    decay = p.valves.coil_decay
    # initial state at t_k (measured, plus what the controller remembers)
    Pa, Pb, Pt = x0[L.X_PA], x0[L.X_PB], x0[L.X_PT]
    y, ydot = x0[L.X_Y], x0[L.X_V]
    yddot_prev = x0[L.X_ACCP]                      # the stored previous acceleration
    yddot = oracle_acceleration(Pa, Pb, y, ydot, p, stick_velocity)
    Sp = x0[L.X_SP]
    pc = [x0[L.X_PC + i] for i in range(4)]
    na_hist = [x0[L.X_NA + i] for i in range(len(pumpA.arx.a))]
    nb_hist = [x0[L.X_NB + i] for i in range(len(pumpB.arx.a))]
    ua_hist = [x0[L.X_UA + i] for i in range(L.UH_MAX)]   # u[j-1], u[j-2], ...
    ub_hist = [x0[L.X_UB + i] for i in range(L.UH_MAX)]
    modes = [int(q) for q in committed] + [int(s) for s in seq for _ in range(ndelta)]
    d = len(committed)
    traj = np.full((len(modes) + 1, L.X_SIZE), np.nan)

    def record(j, Ev, Ecv, Ep):
        row = traj[j]
        row[L.X_PA], row[L.X_PB], row[L.X_PT], row[L.X_Y], row[L.X_V] = Pa, Pb, Pt, y, ydot
        row[L.X_ACC], row[L.X_ACCP], row[L.X_SP] = yddot, yddot_prev, Sp
        for i in range(4):
            row[L.X_PC + i] = pc[i]
        row[L.X_EV], row[L.X_ECV], row[L.X_EP] = Ev, Ecv, Ep
        row[L.X_NA], row[L.X_NB] = na_hist[0], nb_hist[0]

    record(0, x0[L.X_EV], x0[L.X_ECV], x0[L.X_EP])
    cost = 0.0
    for j in range(1, len(modes) + 1):
        m = modes[j - 1]                            # mode in force on [j-1, j]
        cv1, cv2, ev1, ev2 = (MODE_VALVES[m, i] != 0.0 for i in range(4))
        # steps 2, 3: position, velocity (trapezoid of the two last accelerations); they
        # do not depend on this step's pressures
        y_new = y + Ts * ydot + 0.5 * Ts * Ts * yddot
        ydot_new = ydot + 0.5 * Ts * (yddot + yddot_prev)
        if y_new <= geo.y_min:
            y_new = geo.y_min
            ydot_new = 0.0 if ydot_new < 0.0 else ydot_new
        elif y_new >= geo.y_max:
            y_new = geo.y_max
            ydot_new = 0.0 if ydot_new > 0.0 else ydot_new
        for s_ in range(substeps):
            frac = s_ / substeps
            ys = y if s_ == 0 else y + frac * (y_new - y)
            vs = ydot if s_ == 0 else ydot + frac * (ydot_new - ydot)
            h = Ts if substeps == 1 else Ts / substeps
            # step 5: mass flows
            if circuit == L.DPC:
                runs_a, runs_b = MODE_PUMP_A[m] != 0.0, MODE_PUMP_B[m] != 0.0
                mdot_pA = _pflow(na_hist[0], Pa, pumpA) if runs_a else 0.0
                m4 = _flow(Pa, gas.P_atm, EV1, gas) if ev1 else 0.0
                mdot_pB = _pflow(nb_hist[0], Pb, pumpB) if runs_b else 0.0
                m2 = _flow(Pb, gas.P_atm, EV2, gas) if ev2 else 0.0
                mdot_a = mdot_pA - m4
                mdot_b = mdot_pB - m2
                dPt = 0.0
            else:
                m3 = _flow(Pt, Pa, CV1, gas) if cv1 else 0.0
                m1 = _flow(Pt, Pb, CV2, gas) if cv2 else 0.0
                m4 = _flow(Pa, gas.P_atm, EV1, gas) if ev1 else 0.0
                m2 = _flow(Pb, gas.P_atm, EV2, gas) if ev2 else 0.0
                mdot_a = m3 - m4
                mdot_b = m1 - m2
                mdot_pA = _pflow(na_hist[0], Pt, pumpA) if Sp != 0.0 else 0.0
                mdot_t = tank_mass_flow(Sp, mdot_pA, m1, m3)
                dPt = tank_dpdt_prediction_nb(mdot_t, cv1, cv2, Sp != 0.0, Pa, Pb, ys, vs,
                                              gas.n_tank, gas.R, gas.T, geo.A_a, geo.A_b, geo.L,
                                              geo.V_a0, geo.V_b0, geo.V_t, geo.V_t0)
            # step 7: pressure derivatives; step 1: explicit Euler
            dPa = dpa_dt(Pa, ys, vs, mdot_a, gas.K, gas.R, gas.T, geo.A_a, geo.V_a0)
            dPb = dpb_dt(Pb, ys, vs, mdot_b, gas.K, gas.R, gas.T, geo.A_b, geo.L, geo.V_b0)
            Pa = Pa + h * dPa
            Pb = Pb + h * dPb
            Pt = Pt + h * dPt
        if circuit == L.DPC:
            u_a = pumpA.speed_setpoint_rpm * MODE_PUMP_A[m]
            u_b = pumpB.speed_setpoint_rpm * MODE_PUMP_B[m]
        else:
            u_a = pumpA.speed_setpoint_rpm * Sp
            u_b = 0.0
        y, ydot = y_new, ydot_new
        # step 4: ARX, n[j] = sum a_i n[j-i] + sum b_q u[j-delay-q]
        ua_hist = [u_a] + ua_hist[:-1]
        ub_hist = [u_b] + ub_hist[:-1]
        na = arx_step(np.asarray(na_hist), np.asarray(ua_hist), np.asarray(pumpA.arx.a),
                      np.asarray(pumpA.arx.b), pumpA.arx.delay - 1)
        nb = arx_step(np.asarray(nb_hist), np.asarray(ub_hist), np.asarray(pumpB.arx.a),
                      np.asarray(pumpB.arx.b), pumpB.arx.delay - 1)
        na_hist = [na] + na_hist[:-1]
        nb_hist = [nb] + nb_hist[:-1]
        # step 6: valve coil filter (SPEC 2.5) and pump power (SPEC 2.6)
        for i in range(4):
            pc[i] = decay * pc[i] + (1.0 - decay) * powers[i] * MODE_VALVES[m, i]
        E_v = (pc[0] + pc[1] + pc[2] + pc[3]) * Ts
        E_cv = (pc[0] + pc[1]) * Ts
        p_out_a = Pa if circuit == L.DPC else Pt
        # electrical power only while the driver energises the motor (u > 0, D-P7)
        E_p = ((_ppower(na, p_out_a, pumpA) if u_a > 0.0 else 0.0)
               + (_ppower(nb, Pb, pumpB) if u_b > 0.0 else 0.0)) * Ts
        # S_p hysteresis (VC), SPEC 5.2
        if circuit != L.DPC:
            if Pt < p.tank.on_below_Pa:
                Sp = 1.0
            elif Pt >= p.tank.off_at_Pa:
                Sp = 0.0
        # step 8: force, friction, acceleration
        yddot_prev = yddot
        yddot = oracle_acceleration(Pa, Pb, y, ydot, p, stick_velocity)
        if circuit != L.DPC and j <= d:
            Sp = committed_sp[j]            # the switch in force is known up to index d
        record(j, E_v, E_cv, E_p)
        # SPEC 5.3: stage cost at cost step i = j - d
        if j > d:
            i = j - d - 1
            e = y - yd[i]
            stage = e * e + wabs[i] * abs(e) + wE[0] * E_v + wE[1] * E_p + wE[2] * E_cv
            cost += math.inf if math.isnan(stage) else stage
    return cost, traj


def oracle_solve(x0, committed, committed_sp, nm, ndelta, yd, wabs, wE, circuit, p: SystemParams,
                 substeps: int = 1, stick_velocity: float | None = None):
    """Enumerate all 5^Nm sequences in lexicographic order (M1 first) and keep the
    first of the cheapest: the SPEC 5.3 tie rule. Returns ``(seq, cost)``."""
    best, best_seq = math.inf, None
    for seq in itertools.product(range(5), repeat=nm):
        c, _ = oracle_rollout(x0, committed, committed_sp, seq, ndelta, yd, wabs, wE, circuit, p,
                              substeps, stick_velocity)
        if best_seq is None or c < best:
            best, best_seq = c, seq
    return np.asarray(best_seq, dtype=np.int64), best
