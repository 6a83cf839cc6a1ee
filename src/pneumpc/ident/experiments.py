"""Simulated identification experiments (SPEC 6.4): realistic rig data from known parameters.

Each function simulates one test rig at a fine internal step (>= 1 kHz),
samples it at 100 Hz, adds seeded Gaussian measurement noise and returns
a :class:`SimulatedData` whose ``frame`` has exactly the columns the
matching ``pneumpc identify`` procedure reads. They serve two purposes:
round-trip tests of the identification code, and a template showing
users what to record on a real rig.

Noise levels (defaults; every one is a keyword argument):

* valve rig: pressure sensors 0.5 kPa RMS on supply and receiver;
* pump PRBS test: tank pressure 0.2 kPa RMS, electrical power 0.5 W RMS;
  the motor is the ARX of SPEC 2.6 with white equation noise of 5 RPM RMS
  (speed-encoder and torque ripple lumped, the ARX noise structure);
* friction runs: chamber pressures 0.3 kPa RMS after a one-sample sensor
  lag, position quantised by the 3.175 um encoder.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from numba import njit

from pneumpc.errors import PneumpcInputError
from pneumpc.ident._mech import mech_step
from pneumpc.loop import n_samples
from pneumpc.models.cylinder import dpa_dt_nb, dpb_dt_nb, pneumatic_force_nb
from pneumpc.models.pump import arx_simulate, pump_mass_flow, pump_power
from pneumpc.models.tank import tank_dpdt_plant
from pneumpc.models.valve import iso6358_flow
from pneumpc.params import (
    DEFAULT_PARAMS,
    FrictionParams,
    Gas,
    Geometry,
    PumpParams,
    ValveParams,
)

__all__ = [
    "SimulatedData",
    "simulate_valve_test",
    "simulate_pump_prbs",
    "simulate_friction_runs",
    "VALVE_PAIRS",
]

#: the valve pairs tested together on the receiver rig (charge, exhaust)
VALVE_PAIRS = {"A": ("CV1", "EV1"), "B": ("CV2", "EV2")}


@dataclass(frozen=True)
class SimulatedData:
    """A simulated identification data set.

    Attributes
    ----------
    frame : DataFrame
        The measured columns, one row per 100 Hz sample (SI units).
    truth : dict
        The parameters the data were simulated with.
    description : str
        What was simulated and the noise levels.
    """

    frame: pd.DataFrame
    truth: dict[str, Any] = field(default_factory=dict)
    description: str = ""


# --------------------------------------------------------------------------
# valve test rig (SPEC 6.4)
# --------------------------------------------------------------------------


@njit(cache=True)
def _valve_rig(p_reg, charge, exhaust, ps0, pr0, cc_c, cu_c, b_c, cc_e, cu_e, b_e,
               c_reg, b_reg, g_s, g_r, rho0, T0, T1, p_atm, ts, nsub, ps_out, pr_out):  # pragma: no cover
    """Supply tank behind a relieving regulator, charge valve, receiver, exhaust valve.

    RK4 with ``nsub`` sub-steps per sample; ``g_s``, ``g_r`` = kappa R T / V of
    the supply and the receiver tank.
    """
    h = ts / nsub
    ps = ps0
    pr = pr0
    n = p_reg.size
    for k in range(n):
        ps_out[k] = ps
        pr_out[k] = pr
        if k == n - 1:
            break
        for _ in range(nsub):
            ks = np.zeros(4)
            kr = np.zeros(4)
            s_ = ps
            r_ = pr
            for stage in range(4):
                if stage == 1 or stage == 2:
                    s_ = ps + 0.5 * h * ks[stage - 1]
                    r_ = pr + 0.5 * h * kr[stage - 1]
                elif stage == 3:
                    s_ = ps + h * ks[2]
                    r_ = pr + h * kr[2]
                m_reg = iso6358_flow(p_reg[k], s_, c_reg, c_reg, b_reg, rho0, T0, T1)
                m_c = 0.0
                if charge[k] > 0.5:
                    m_c = iso6358_flow(s_, r_, cc_c, cu_c, b_c, rho0, T0, T1)
                m_e = 0.0
                if exhaust[k] > 0.5:
                    m_e = iso6358_flow(r_, p_atm, cc_e, cu_e, b_e, rho0, T0, T1)
                ks[stage] = g_s * (m_reg - m_c)
                kr[stage] = g_r * (m_c - m_e)
            ps += h * (ks[0] + 2 * ks[1] + 2 * ks[2] + ks[3]) / 6.0
            pr += h * (kr[0] + 2 * kr[1] + 2 * kr[2] + kr[3]) / 6.0


def simulate_valve_test(
    charge: ValveParams | str = "CV1",
    exhaust: ValveParams | str = "EV1",
    *,
    inlet_pressures: tuple[float, ...] = (600e3, 400e3, 500e3),
    charge_s: float = 15.0,
    exhaust_s: float = 15.0,
    idle_s: float = 0.5,
    receiver_volume: float = 574e-6,
    supply_volume: float = 2.0e-3,
    regulator_conductance: float = 2.0e-8,
    noise_Pa: float = 500.0,
    Ts: float = 0.01,
    substeps: int = 20,
    gas: Gas | None = None,
    seed: int = 0,
) -> SimulatedData:
    """The valve test rig of SPEC 6.4: three charge/exhaust cycles into a 574 mL receiver.

    A relieving regulator (an ISO 6358 orifice of conductance
    ``regulator_conductance`` [m^3/(s Pa)], b = 0.3, from the set pressure)
    feeds a 2 L supply tank, so the supply droops while the receiver
    charges and recovers afterwards. Cycle i charges for ``charge_s`` from
    the regulator pressure ``inlet_pressures[i]`` [Pa abs], then exhausts
    for ``exhaust_s``; the next cycle's set pressure is applied when the
    exhaust starts (charge valve closed), so the supply settles before
    the next charge. Both tanks fill and empty adiabatically (K), the model
    the identification assumes. Internal step ``Ts / substeps`` (2 kHz by
    default), 100 Hz samples, Gaussian pressure noise ``noise_Pa`` RMS.

    Returns
    -------
    SimulatedData
        Columns ``time_s, p_supply_Pa, p_receiver_Pa, charge, exhaust``.
    """
    g = gas if gas is not None else DEFAULT_PARAMS.gas
    vs = DEFAULT_PARAMS.valves
    cv = vs.by_name(charge) if isinstance(charge, str) else charge
    ev = vs.by_name(exhaust) if isinstance(exhaust, str) else exhaust
    n_idle = int(round(idle_s / Ts))
    n_c = int(round(charge_s / Ts))
    n_e = int(round(exhaust_s / Ts))
    n = n_idle + len(inlet_pressures) * (n_c + n_e) + 1
    ch = np.zeros(n)
    ex = np.zeros(n)
    p_reg = np.full(n, float(inlet_pressures[0]))
    k = n_idle
    for i, _ in enumerate(inlet_pressures):
        ch[k:k + n_c] = 1.0
        k += n_c
        ex[k:k + n_e] = 1.0
        if i + 1 < len(inlet_pressures):
            p_reg[k:] = float(inlet_pressures[i + 1])
        k += n_e
    ps = np.empty(n)
    pr = np.empty(n)
    _valve_rig(p_reg, ch, ex, float(inlet_pressures[0]), g.P_atm,
               cv.c_choked, cv.c_unchoked, cv.b, ev.c_choked, ev.c_unchoked, ev.b,
               regulator_conductance, 0.3, g.K * g.R * g.T / supply_volume,
               g.K * g.R * g.T / receiver_volume, g.rho0, g.T0, g.T1, g.P_atm, Ts,
               int(substeps), ps, pr)
    rng = np.random.default_rng(seed)
    frame = pd.DataFrame({
        "time_s": np.arange(n) * Ts,
        "p_supply_Pa": ps + rng.normal(0.0, noise_Pa, n),
        "p_receiver_Pa": pr + rng.normal(0.0, noise_Pa, n),
        "charge": ch.astype(np.int64),
        "exhaust": ex.astype(np.int64),
    })
    return SimulatedData(
        frame=frame,
        truth={"charge": cv, "exhaust": ev, "receiver_volume": receiver_volume},
        description=(
            f"valve rig: {len(inlet_pressures)} cycles of {charge_s:g} s charge / {exhaust_s:g} s "
            f"exhaust, inlet {', '.join(f'{p / 1e3:g}' for p in inlet_pressures)} kPa, "
            f"receiver {receiver_volume * 1e6:g} mL, supply tank {supply_volume * 1e3:g} L; "
            f"internal step {Ts / substeps * 1e3:g} ms, sampled every {Ts * 1e3:g} ms, "
            f"pressure noise {noise_Pa:g} Pa RMS, seed {seed}"
        ),
    )


# --------------------------------------------------------------------------
# pump PRBS test (SPEC 6.4)
# --------------------------------------------------------------------------


def prbs_setpoint(n: int, Ts: float, *, level: float = 4300.0, max_pulse_s: float = 1.5,
                  min_pulse_s: float = 0.1, seed: int = 0) -> np.ndarray:
    """Alternating 0 / ``level`` RPM setpoint with random pulse lengths (uniform, up to ``max_pulse_s``)."""
    rng = np.random.default_rng(seed)
    u = np.zeros(n)
    k = 0
    on = True
    lo, hi = max(1, int(round(min_pulse_s / Ts))), max(1, int(round(max_pulse_s / Ts)))
    while k < n:
        d = int(rng.integers(lo, hi + 1))
        if on:
            u[k:k + d] = level
        on = not on
        k += d
    return u


def simulate_pump_prbs(
    pump: PumpParams | str = "A",
    *,
    tank_volume: float = 2.0e-3,
    duration_s: float = 80.0,
    stop_pressure: float = 450e3,
    max_pulse_s: float = 1.5,
    speed_noise_rpm: float = 5.0,
    speed_noise: str = "equation",
    pressure_noise_Pa: float = 200.0,
    power_noise_W: float = 0.5,
    Ts: float = 0.01,
    substeps: int = 10,
    gas: Gas | None = None,
    seed: int = 0,
) -> SimulatedData:
    """The pump test of SPEC 6.4: PRBS speed setpoint, pump filling a 2 L tank.

    The motor speed follows the pump's ARX (SPEC 2.6) at the 100 Hz sample
    rate with white noise ``speed_noise_rpm`` RMS, as ARX equation noise
    (``speed_noise="equation"``, the default) or on the measured speed only
    (``"output"``: a speed encoder, SPEC 15; the pump is driven by the
    noise-free speed); between samples the
    speed is interpolated linearly and the tank pressure is integrated at
    ``Ts / substeps`` (1 kHz) with the mass-conserving tank of SPEC 2.3,
    ``dP/dt = n_tank R T mdot_p / V`` (``gas.n_tank``). The test ends at
    ``duration_s`` or when the tank reaches ``stop_pressure`` (before the
    pump stalls). Power is the model's power at the true speed and
    pressure plus ``power_noise_W`` RMS noise.

    Returns
    -------
    SimulatedData
        Columns ``time_s, setpoint_rpm, speed_rpm, p_tank_Pa, power_W``.
    """
    g = gas if gas is not None else DEFAULT_PARAMS.gas
    pp = DEFAULT_PARAMS.pumps.by_name(pump) if isinstance(pump, str) else pump
    rng = np.random.default_rng(seed)
    n = n_samples(duration_s, Ts)
    u = prbs_setpoint(n, Ts, level=pp.speed_setpoint_rpm, max_pulse_s=max_pulse_s, seed=seed + 1)
    a = np.asarray(pp.arx.a)
    b = np.asarray(pp.arx.b)
    e = rng.normal(0.0, speed_noise_rpm, n)
    if speed_noise == "equation":
        # ARX with equation noise: n[k] = sum a_i n[k-i] + sum b_j u[k-d-j] + e[k]
        speed = arx_simulate(u, pp.arx) + arx_simulate(e, type(pp.arx)(a=tuple(a), b=(1.0,), delay=0))
        measured_speed = speed
    elif speed_noise == "output":
        speed = arx_simulate(u, pp.arx)
        measured_speed = speed + e
    else:
        raise PneumpcInputError(f"speed_noise must be 'equation' or 'output', got {speed_noise!r}")
    # no clamp at 0 RPM: a clamp would make the record non-ARX and bias the fit
    p = np.empty(n)
    p[0] = g.P_atm
    h = Ts / substeps
    last = n
    for k in range(n - 1):
        pk = p[k]
        for j in range(substeps):
            s = speed[k] + (j + 0.5) / substeps * (speed[k + 1] - speed[k])
            mdot = pump_mass_flow(s, pk, pp)
            pk += h * tank_dpdt_plant(mdot, g.n_tank, g.R, g.T, tank_volume, 0.0)
        p[k + 1] = pk
        if pk >= stop_pressure:
            last = k + 2
            break
    speed, u, p, measured_speed = speed[:last], u[:last], p[:last], measured_speed[:last]
    power = pump_power(speed, p, pp)
    stop_txt = (f"stop at {stop_pressure / 1e3:g} kPa" if math.isfinite(stop_pressure)
                else "no pressure stop")
    frame = pd.DataFrame({
        "time_s": np.arange(last) * Ts,
        "setpoint_rpm": u,
        "speed_rpm": measured_speed,
        "p_tank_Pa": p + rng.normal(0.0, pressure_noise_Pa, last),
        "power_W": np.asarray(power) + rng.normal(0.0, power_noise_W, last),
    })
    return SimulatedData(
        frame=frame,
        truth={"pump": pp, "tank_volume": tank_volume},
        description=(
            f"pump PRBS test: 0/{pp.speed_setpoint_rpm:g} RPM pulses up to {max_pulse_s:g} s into "
            f"a {tank_volume * 1e3:g} L tank, {last * Ts:.1f} s ({stop_txt}), "
            f"polytropic index {g.n_tank:g}; internal step {h * 1e3:g} ms; noise: ARX {speed_noise} "
            f"{speed_noise_rpm:g} RPM, pressure {pressure_noise_Pa:g} Pa, power {power_noise_W:g} W "
            f"RMS; seed {seed}"
        ),
    )


# --------------------------------------------------------------------------
# friction runs (SPEC 6.4 fallback: own cylinder simulation)
# --------------------------------------------------------------------------


@njit(cache=True)
def _cylinder_run(yd, vmax, tau, move_n, gas, geom, valves, p_supply, c_leak, static, pos, neg, ts, nsub,
                  res, noise_a, noise_b, y_out, pa_out, pb_out, mode_out, v_true):  # pragma: no cover
    """VC-like circuit with a regulated supply, an on/off force controller and Karnopp friction.

    ``gas`` = (K, R, T, T0, T1, P_atm, rho0); ``geom`` = (A_a, A_b, L, y_min,
    y_max, V_a0, V_b0, M); ``valves`` rows CV1, CV2, EV1, EV2 with columns
    (c_choked, c_unchoked, b). The controller runs every sample on the
    measured signals and its mode acts one sample later.
    """
    K, R, T, T0, T1, p_atm, rho0 = gas[0], gas[1], gas[2], gas[3], gas[4], gas[5], gas[6]
    A_a, A_b, L, y_min, y_max, V_a0, V_b0, M = (geom[0], geom[1], geom[2], geom[3], geom[4],
                                                 geom[5], geom[6], geom[7])
    n = yd.size
    h = ts / nsub
    y = 0.5 * (y_min + y_max)
    v = 0.0
    stuck = True
    pa = 0.5 * (p_supply + p_atm)
    pb = pa * A_a / A_b - p_atm * (A_a - A_b) / A_b
    mode_now = 1
    mode_next = 1
    pa_prev = pa
    pb_prev = pb
    y_prev_m = y
    settled = False
    last_yd = yd[0]
    since = 0
    for k in range(n):
        # measurement at t_k: encoder, pressures one sample old (sensor lag) plus noise
        ym = math.floor(y / res + 0.5) * res
        pam = pa_prev + noise_a[k]
        pbm = pb_prev + noise_b[k]
        y_out[k] = ym
        pa_out[k] = pam
        pb_out[k] = pbm
        v_true[k] = v
        vm = (ym - y_prev_m) / ts if k > 0 else 0.0
        y_prev_m = ym
        # on/off force controller (not the DVMPC): velocity reference, force bands
        if yd[k] != last_yd:
            settled = False
            last_yd = yd[k]
            since = 0
        since += 1
        e = yd[k] - ym
        if (abs(e) < 5e-4 and abs(vm) < 0.01) or since > move_n:
            settled = True  # dwell: all valves closed until the next setpoint
        if settled:
            mode = 1
        else:
            # sliding surface: speed-limited approach with time constant tau
            sl = min(max(e, -vmax[k] * tau), vmax[k] * tau) - tau * vm
            if sl > 5e-4:
                mode = 2 if (p_supply - pam) > (pbm - p_atm) else 5
            elif sl < -5e-4:
                mode = 3 if (p_supply - pbm) > (pam - p_atm) else 4
            else:
                mode = 1
        mode_out[k] = mode_now
        mode_next = mode
        pa_prev = pa
        pb_prev = pb
        if k == n - 1:
            break
        for _ in range(nsub):
            m3 = iso6358_flow(p_supply, pa, valves[0, 0], valves[0, 1], valves[0, 2], rho0, T0, T1) if mode_now == 2 else 0.0
            m1 = iso6358_flow(p_supply, pb, valves[1, 0], valves[1, 1], valves[1, 2], rho0, T0, T1) if mode_now == 3 else 0.0
            m4 = iso6358_flow(pa, p_atm, valves[2, 0], valves[2, 1], valves[2, 2], rho0, T0, T1) if mode_now == 4 else 0.0
            m2 = iso6358_flow(pb, p_atm, valves[3, 0], valves[3, 1], valves[3, 2], rho0, T0, T1) if mode_now == 5 else 0.0
            leak = iso6358_flow(pb, p_atm, c_leak, c_leak, 0.5, rho0, T0, T1)
            fp = pneumatic_force_nb(pa, pb, A_a, A_b, p_atm)
            dpa = dpa_dt_nb(pa, y, v, m3 - m4, K, R, T, A_a, V_a0)
            dpb = dpb_dt_nb(pb, y, v, m1 - m2 - leak, K, R, T, A_b, L, V_b0)
            y, v, stuck = mech_step(y, v, stuck, fp, h, M, y_min, y_max, static, pos, neg)
            pa += h * dpa
            pb += h * dpb
        mode_now = mode_next


def friction_setpoints(duration_s: float, Ts: float, *, y_lo: float = 0.005, y_hi: float = 0.115,
                       hold_s: tuple[float, float] = (1.5, 3.0),
                       vmax_range: tuple[float, float] = (0.03, 1.4), seed: int = 0
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Stepped random setpoints [m] and per-move speed limits [m/s] for the friction runs."""
    rng = np.random.default_rng(seed)
    n = n_samples(duration_s, Ts)
    yd = np.empty(n)
    vm = np.empty(n)
    k = 0
    cur = 0.5 * (y_lo + y_hi)
    while k < n:
        d = int(round(rng.uniform(*hold_s) / Ts))
        nxt = cur
        while abs(nxt - cur) < 0.005:
            nxt = rng.uniform(y_lo, y_hi)
        cur = nxt
        yd[k:k + d] = cur
        vm[k:k + d] = math.exp(rng.uniform(math.log(vmax_range[0]), math.log(vmax_range[1])))
        k += d
    return yd, vm


def simulate_friction_runs(
    friction: FrictionParams | None = None,
    *,
    duration_s: float = 300.0,
    mass: float | None = None,
    supply_pressure: float = 400e3,
    leak_conductance: float = 5e-12,
    tau: float = 0.1,
    valve_scale: float = 0.5,
    move_s: float = 0.8,
    pressure_noise_Pa: float = 300.0,
    Ts: float = 0.01,
    substeps: int = 100,
    geometry: Geometry | None = None,
    gas: Gas | None = None,
    seed: int = 0,
) -> SimulatedData:
    """Friction identification data from a simulated cylinder (SPEC 6.4, documented fallback).

    SPEC 6.4 records eight closed-loop VC runs with the controller's
    friction model replaced by 1 N sign(v). Until the plant and the DVMPC
    are available this function simulates the cylinder itself, with the
    component models of SPEC 2 (ISO 6358 valves from a supply regulated
    at ``supply_pressure``, chamber dynamics of 2.2, the given
    ``friction`` with the Karnopp stick-slip rule, hard stops, a chamber-B
    rod-seal leak of conductance ``leak_conductance`` [m^3/(s Pa)] that
    slowly raises the force during dwells so breakaway happens close to
    F_s), in closed loop with a simple on/off force controller that tracks
    random stepped setpoints at random speed limits (0.03-1.4 m/s); each
    move lasts at most ``move_s``, then all valves close for the rest of the
    hold (a dwell). The valve conductances are scaled by ``valve_scale``
    (flow-control valves in the supply and exhaust lines, 50 % by default):
    at full conductance the carriage rings in its air springs at ~12 Hz
    and the 100 Hz second difference is less accurate. One long run
    replaces the eight runs. Internal step ``Ts / substeps``
    (10 kHz); 100 Hz samples; encoder quantisation; pressures measured one
    sample late (the lag the procedure shifts back) with
    ``pressure_noise_Pa`` RMS noise.

    Returns
    -------
    SimulatedData
        Columns ``time_s, y_m, pa_Pa, pb_Pa`` (plus ``mode`` and the true
        velocity ``v_true_m_s`` for reference; the procedure reads neither).
    """
    fr = friction if friction is not None else DEFAULT_PARAMS.friction
    geo = geometry if geometry is not None else DEFAULT_PARAMS.geometry
    g = gas if gas is not None else DEFAULT_PARAMS.gas
    M = geo.M if mass is None else float(mass)
    yd, vmax = friction_setpoints(duration_s, Ts, y_lo=geo.y_min + 0.005, y_hi=geo.y_max - 0.005,
                                  seed=seed + 7)
    n = yd.size
    rng = np.random.default_rng(seed)
    vs = DEFAULT_PARAMS.valves
    valves = np.array([[valve_scale * vs.by_name(nm).c_choked, valve_scale * vs.by_name(nm).c_unchoked,
                        vs.by_name(nm).b] for nm in ("CV1", "CV2", "EV1", "EV2")])
    out = [np.empty(n) for _ in range(3)]
    modes = np.empty(n, dtype=np.int64)
    v_true = np.empty(n)
    _cylinder_run(
        yd, vmax, float(tau), int(round(move_s / Ts)), np.array([g.K, g.R, g.T, g.T0, g.T1, g.P_atm, g.rho0]),
        np.array([geo.A_a, geo.A_b, geo.L, geo.y_min, geo.y_max, geo.V_a0, geo.V_b0, M]),
        valves, float(supply_pressure), float(leak_conductance), np.asarray(fr.static, dtype=float),
        np.asarray(fr.dynamic_pos, dtype=float), np.asarray(fr.dynamic_neg, dtype=float), Ts,
        int(substeps), DEFAULT_PARAMS.timing.encoder_resolution,
        rng.normal(0.0, pressure_noise_Pa, n), rng.normal(0.0, pressure_noise_Pa, n),
        out[0], out[1], out[2], modes, v_true,
    )
    frame = pd.DataFrame({"time_s": np.arange(n) * Ts, "y_m": out[0], "pa_Pa": out[1],
                          "pb_Pa": out[2], "mode": modes, "v_true_m_s": v_true})
    return SimulatedData(
        frame=frame,
        truth={"friction": fr, "mass": M},
        description=(
            f"friction runs: own cylinder simulation (not pneumpc.plant), {duration_s:g} s of random "
            f"stepped setpoints, supply {supply_pressure / 1e3:g} kPa, rod-seal leak "
            f"{leak_conductance:g} m^3/(s Pa), M = {M:g} kg; internal step {Ts / substeps * 1e3:g} ms; "
            f"pressures one sample late + {pressure_noise_Pa:g} Pa RMS noise, encoder "
            f"{DEFAULT_PARAMS.timing.encoder_resolution * 1e6:g} um; seed {seed}"
        ),
    )


def simulate_friction_runs_plant(
    params: Any = None,
    *,
    duration_s: float = 300.0,
    valve_scale: float = 0.5,
    tau: float = 0.1,
    move_s: float = 0.8,
    tank_band: tuple[float, float] = (350e3, 400e3),
    pressure_noise_Pa: float = 300.0,
    seed: int = 0,
) -> SimulatedData:
    """Friction identification data from the VC digital twin (:class:`pneumpc.plant.VCPlant`).

    The same exciter as :func:`simulate_friction_runs` (random stepped
    setpoints, speed-limited on/off force rule, dwells with every valve
    closed) runs at 100 Hz against the plant, which adds what the simple
    simulation leaves out: the 5 Hz pressure RC filters, the two-sample
    actuation delay, the tank with its pump (kept between ``tank_band``
    [Pa] by a hysteresis switch), coil dynamics and the plant's rod-seal
    leak. The valve conductances are scaled by ``valve_scale`` through the
    plant's mismatch knob (flow-control valves). The controller sees only
    the plant's measurements.

    Returns
    -------
    SimulatedData
        Columns ``time_s, y_m, pa_Pa, pb_Pa`` (measured), plus ``mode`` and
        ``v_true_m_s`` for reference.
    """
    from pneumpc.plant import PlantOptions, VCPlant

    p = params if params is not None else DEFAULT_PARAMS
    g, geo = p.gas, p.geometry
    ts = p.timing.Ts
    plant = VCPlant(p, PlantOptions(noise_p=pressure_noise_Pa, valve_conductance_scale=valve_scale))
    y0 = 0.5 * (geo.y_min + geo.y_max)
    pa0 = 250e3
    pb0 = (pa0 * geo.A_a - g.P_atm * geo.A_rod) / geo.A_b
    m = plant.reset(y=y0, pa=pa0, pb=pb0, pt=tank_band[1], seed=seed)
    yd, vmax = friction_setpoints(duration_s, ts, y_lo=geo.y_min + 0.005, y_hi=geo.y_max - 0.005,
                                  seed=seed + 7)
    n = yd.size
    rows = np.empty((n, 6))
    pump_on = False
    last_yd = yd[0]
    since = 0
    settled = False
    y_prev = m.y
    for k in range(n):
        vm = (m.y - y_prev) / ts if k > 0 else 0.0
        y_prev = m.y
        if yd[k] != last_yd:
            settled, last_yd, since = False, yd[k], 0
        since += 1
        e = yd[k] - m.y
        if (abs(e) < 5e-4 and abs(vm) < 0.01) or since > move_s / ts:
            settled = True
        mode = 1
        if not settled:
            sl = min(max(e, -vmax[k] * tau), vmax[k] * tau) - tau * vm
            if sl > 5e-4:
                mode = 2 if (m.pt - m.pa) > (m.pb - g.P_atm) else 5
            elif sl < -5e-4:
                mode = 3 if (m.pt - m.pb) > (m.pa - g.P_atm) else 4
        if m.pt < tank_band[0]:
            pump_on = True
        elif m.pt >= tank_band[1]:
            pump_on = False
        rows[k] = (m.t, m.y, m.pa, m.pb, mode, plant.true_state()["v"])
        m = plant.step(mode, pump_on)
    frame = pd.DataFrame({"time_s": np.arange(n) * ts, "y_m": rows[:, 1], "pa_Pa": rows[:, 2],
                          "pb_Pa": rows[:, 3], "mode": rows[:, 4].astype(np.int64),
                          "v_true_m_s": rows[:, 5]})
    return SimulatedData(
        frame=frame, truth={"friction": p.friction, "mass": geo.M},
        description=(f"friction runs on pneumpc.plant.VCPlant: {duration_s:g} s of random stepped "
                     f"setpoints, valve conductance x{valve_scale:g}, tank {tank_band[0] / 1e3:g}-"
                     f"{tank_band[1] / 1e3:g} kPa, pressure noise {pressure_noise_Pa:g} Pa RMS "
                     f"behind the plant's 5 Hz RC filters; seed {seed}"),
    )


def friction_trajectories(Ts: float = 0.01, *, y_lo: float = 0.01, y_hi: float = 0.11,
                          hold_s: float = 1.5) -> list[np.ndarray]:
    """The two stepped setpoint trajectories of the DVMPC friction runs [m], sampled at ``Ts``.

    1. a staircase over the whole range, up and down in 10 mm steps;
    2. large and small steps in a fixed scrambled order (long moves at speed).
    """
    stair = np.round(np.arange(y_lo, y_hi + 1e-9, 0.01), 4)
    t1 = np.concatenate([stair, stair[::-1][1:]])
    t2 = np.array([0.02, 0.10, 0.04, 0.11, 0.015, 0.08, 0.03, 0.095, 0.05, 0.11, 0.01, 0.065, 0.02])
    n = int(round(hold_s / Ts))
    return [np.repeat(t1, n), np.repeat(t2, n)]


def simulate_friction_runs_dvmpc(
    params: Any = None,
    *,
    runs_per_trajectory: int = 4,
    preset_name: str = "VTest6",
    pressure_noise_Pa: float = 300.0,
    seed: int = 0,
) -> SimulatedData:
    """The friction experiment of SPEC 6.4 on the VC digital twin with DVMPC3V.

    Eight closed-loop runs (two stepped trajectories, :func:`friction_trajectories`,
    ``runs_per_trajectory`` runs each, every setpoint level moved by a random
    offset of up to +-2 mm per run) of
    :class:`pneumpc.control.DVMPC3V` (``preset_name`` weights) on
    :class:`pneumpc.plant.VCPlant`, the controller's friction model
    replaced by ``F_f = 1 N sign(v)`` (static 1 N) as in the source. The
    runs are stacked in one table with a ``run`` column; the plant's
    pressures are measured behind its 5 Hz RC filters (fit with
    ``pressure_filter_hz=5, shift_samples=0``).

    Returns
    -------
    SimulatedData
        Columns ``run, time_s, y_m, pa_Pa, pb_Pa`` (measured), plus
        ``yd_m``, ``mode`` and ``v_true_m_s`` for reference.
    """
    import dataclasses

    from pneumpc.closedloop import simulate_closed_loop
    from pneumpc.control import DVMPC3V, preset
    from pneumpc.plant import PlantOptions, VCPlant

    p = params if params is not None else DEFAULT_PARAMS
    ctrl_params = dataclasses.replace(p, friction=FrictionParams(
        static=(0.0, 0.0, 1.0), dynamic_pos=(0.0, 0.0, 0.0, 0.0, 0.0, 1.0),
        dynamic_neg=(0.0, 0.0, 0.0, 0.0, 0.0, -1.0)))
    frames = []
    k = 0
    rng = np.random.default_rng(seed)
    for traj in friction_trajectories(p.timing.Ts):
        for _ in range(runs_per_trajectory):
            # the repeats differ by a random offset of up to +-2 mm per setpoint level
            levels, idx = np.unique(traj, return_inverse=True)
            run_traj = np.clip((levels + rng.uniform(-2e-3, 2e-3, levels.size))[idx],
                               p.geometry.y_min + 2e-3, p.geometry.y_max - 2e-3)
            plant = VCPlant(p, PlantOptions(noise_p=pressure_noise_Pa))
            ctrl = DVMPC3V(preset(preset_name, variant="literal"), ctrl_params)
            res = simulate_closed_loop(plant, ctrl, run_traj, n_steps=traj.size)
            df = res.to_pandas()
            frames.append(pd.DataFrame({
                "run": k + 1, "time_s": df["t_s"].to_numpy(), "y_m": df["y_m"].to_numpy(),
                "pa_Pa": df["pa_Pa"].to_numpy(), "pb_Pa": df["pb_Pa"].to_numpy(),
                "yd_m": df["yd_m"].to_numpy(), "mode": df["mode"].to_numpy(),
                "v_true_m_s": df["v_true_m_s"].to_numpy()}))
            k += 1
    frame = pd.concat(frames, ignore_index=True)
    return SimulatedData(
        frame=frame, truth={"friction": p.friction, "mass": p.geometry.M},
        description=(f"friction runs (SPEC 6.4): {k} closed-loop runs of DVMPC3V ({preset_name}) on "
                     f"VCPlant, controller friction 1 N sign(v); pressure noise {pressure_noise_Pa:g} Pa "
                     f"RMS behind the plant's 5 Hz RC filters; seed {seed}"),
    )
