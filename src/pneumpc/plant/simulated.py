"""The digital twins: :class:`DPCPlant` and :class:`VCPlant` (SPEC 3, 4).

Both implement :class:`pneumpc.plant.base.Plant`. Per call of
:meth:`~SimulatedPlant.step` (one control period ``Ts``) Python does only
the per-sample work -- the actuation delay line, the measurement
(quantisation, noise) -- and one compiled call
(:func:`pneumpc.plant._kernel.advance_period`) integrates the whole period
in sub-steps. See ``docs/plant.md`` for the model, its states and options.
"""

from __future__ import annotations

import copy
import math
from collections import deque
from typing import Any, ClassVar

import numpy as np

from pneumpc.errors import PneumpcConfigError, PneumpcInputError, SimulationError
from pneumpc.models.cylinder import volume_a, volume_b
from pneumpc.models.packed import pack
from pneumpc.models.pump import time_scaled_arx
from pneumpc.modes import MODE_VALVES, N_MODES, mode_index
from pneumpc.params import VALVE_NAMES, SystemParams, reading_params
from pneumpc.plant import _kernel as kn
from pneumpc.plant.base import Measurement, Plant
from pneumpc.plant.options import PlantOptions, reading_options
from pneumpc.readings import DEFAULT_VARIANT

__all__ = ["SimulatedPlant", "DPCPlant", "VCPlant"]

_MODE_VALVES_INT = [tuple(int(v) for v in row) for row in MODE_VALVES]
_RESET_KEYS = ("y", "v", "pa", "pb", "pt", "n_a", "n_b", "pa_meas", "pb_meas", "pt_meas",
               "seed")


class SimulatedPlant(Plant):
    """Common machinery of the two simulated circuits (do not instantiate).

    Parameters
    ----------
    params : SystemParams, optional
        Rig parameters (SPEC 2, 3); if omitted, those of reading ``variant``
        (:func:`pneumpc.params.reading_params`).
    options : PlantOptions, optional
        Simulator options (sub-step, leakage, thermal model, noise,
        mismatch factors); if omitted, those of reading ``variant``
        (:func:`pneumpc.plant.options.reading_options`).
    seed : int or None
        Seed of the measurement noise when :meth:`reset` is given none
        (default 0; an experiment passes its ``seed``).
    variant : {"rig", "rig-0.2", "literal"}
        The reading of the source for what is left out (SPEC 17.3): ``"rig"``
        (default, the calibrated twin ``pneumpc run`` simulates) or
        ``"literal"`` (the printed models, ``DEFAULT_PARAMS`` and ``PlantOptions()``).

    Attributes
    ----------
    Ts : float
        Control period [s].
    delay : int
        Actuation delay ``d_sw + d_hw`` [samples]: a mode commanded at
        ``t_k`` is in force during ``[t_{k+d}, t_{k+d+1})``.
    n_sub : int
        Sub-steps per control period; ``sub_step = Ts / n_sub`` [s].
    """

    circuit: ClassVar[str] = ""
    _dpc: ClassVar[bool] = False

    def __init__(self, params: SystemParams | None = None,
                 options: PlantOptions | None = None, *, seed: int | None = 0,
                 variant: str = DEFAULT_VARIANT) -> None:
        # what is left out comes from reading `variant`: the default reading ('rig', the
        # calibrated twin) as `pneumpc run` uses, 'literal' opt-in (SPEC 17.3, D-WF6)
        if params is None:
            params = reading_params(variant)
        if options is None:
            options = reading_options(variant)
        if not isinstance(params, SystemParams):
            raise PneumpcConfigError(
                f"params must be a pneumpc.params.SystemParams, got {type(params).__name__}")
        if not isinstance(options, PlantOptions):
            raise PneumpcConfigError(
                f"options must be a pneumpc.plant.PlantOptions, got {type(options).__name__}")
        self.params = params
        self.options = options
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))):
            raise PneumpcInputError(f"seed = {seed!r} must be an integer or None")
        self.seed = seed
        tm = params.timing
        self.Ts = float(tm.Ts)
        self.n_sub = options.steps_per_sample(self.Ts)
        self.sub_step = self.Ts / self.n_sub
        self.delay = int(tm.delay)
        self._res = float(tm.encoder_resolution)
        # ARX delay 0 (SPEC 2.6 form n[k] = ... + b0 u[k]): n[k+1], needed at t_k to
        # integrate the period, depends on u[k+1], the input of the next period. The
        # actuation delay line knows it (the command is already issued); without one
        # it is not known yet and the model cannot be run causally.
        # D-V1: the pump setpoint may bypass the valves' delay line ('direct'); the ARX
        # delay then counts from the command, and its next input is not known yet
        self._direct = options.pump_command_path == "direct"
        if self.delay == 0 or self._direct:
            for name in ("A", "B") if self._dpc else ("A",):
                if getattr(params.pumps, name).arx.delay == 0 and self._direct:
                    raise PneumpcConfigError(
                        f"pumps.{name}.arx.delay = 0 cannot be used with "
                        f"plant.pump_command_path = 'direct': the speed n[k+1] would depend "
                        f"on the command of t_(k+1); use an ARX delay >= 1 or 'stacked'")
                if getattr(params.pumps, name).arx.delay == 0:
                    raise PneumpcConfigError(
                        f"pumps.{name}.arx.delay = 0 needs an actuation delay: with "
                        f"timing.d_sw + timing.d_hw = 0 the speed n[k+1] depends on the input "
                        f"u[k+1] commanded only at t_(k+1), after the plant has to integrate "
                        f"[t_k, t_(k+1)]; set pumps.{name}.arx.delay >= 1 or "
                        f"timing.d_sw + timing.d_hw >= 1")

        pk = pack(params)
        geom = pk.geom.copy()
        geom[10] *= options.mass_scale  # GEO_M
        valves = pk.valves.copy()
        valves[:, 0:2] *= options.valve_conductance_scale  # c_choked, c_unchoked
        self._pk = pk._replace(
            geom=geom,
            valves=valves,
            pump_flow=pk.pump_flow * options.pump_flow_scale,
            fr_static=pk.fr_static * (options.friction_scale * options.static_friction_scale),
            fr_pos=pk.fr_pos * (options.friction_scale * options.dynamic_friction_scale),
            fr_neg=pk.fr_neg * (options.friction_scale * options.dynamic_friction_scale),
        )
        if options.motor_time_scale != 1.0:  # SPEC 16.5: a faster (or slower) motor
            arx_a, arx_b = time_scaled_arx(pk.arx_a, pk.arx_b, options.motor_time_scale)
            self._pk = self._pk._replace(arx_a=arx_a, arx_b=arx_b)
        self._valve_lag = int(options.valve_extra_delay)
        self._pump_lag = int(options.pump_extra_delay)
        self._n_set = (float(params.pumps.A.speed_setpoint_rpm),
                       float(params.pumps.B.speed_setpoint_rpm))

        h = self.sub_step
        tau = 1.0 / (2.0 * math.pi * tm.pressure_filter_hz)
        a = math.exp(-h / tau)
        o = np.zeros(kn.N_OPTS)
        o[kn.O_DPC] = 1.0 if self._dpc else 0.0
        o[kn.O_RLAM] = options.laminar_ratio
        o[kn.O_LEAK_C] = options.rod_leak_conductance
        o[kn.O_LEAK_B] = options.rod_leak_b
        o[kn.O_PL_C] = options.piston_leak_conductance
        o[kn.O_PL_B] = options.piston_leak_b
        o[kn.O_THERMAL] = 1.0 if options.thermal else 0.0
        o[kn.O_HA_A] = options.chamber_heat_transfer
        o[kn.O_HA_B] = options.chamber_heat_transfer
        o[kn.O_HA_T] = options.tank_heat_transfer
        o[kn.O_TWALL] = params.gas.T
        o[kn.O_VEPS] = options.stick_velocity
        o[kn.O_INTERP] = 1.0 if options.speed_interpolation == "linear" else 0.0
        o[kn.O_FILT_A] = a
        o[kn.O_FILT_B] = 1.0 - (tau / h) * (1.0 - a)  # first-order-hold exact RC filter
        o[kn.O_STALL_A] = params.pumps.A.stall_pressure
        o[kn.O_STALL_B] = params.pumps.B.stall_pressure
        o[kn.O_BLEND] = options.choke_blend
        o[kn.O_TLEAK_C] = options.tank_leak_conductance
        o[kn.O_TLEAK_B] = options.tank_leak_b
        self._opts = o
        self._tau_filter = tau

        self._na = pk.arx_a.shape[1]
        self._nu = max(1, int(max(pk.arx_delay)) + pk.arx_b.shape[1])
        self._noise = (options.noise_y, options.noise_p, options.noise_n)
        self._noisy = any(s > 0.0 for s in self._noise)
        self.reset()

    # ------------------------------------------------------------------ reset
    def reset(self, **initial: Any) -> Measurement:
        """Put the rig at rest (by default) and return the first measurement.

        Keyword arguments (all optional, SI):

        ``y`` position [m] (default ``y_min``), ``v`` velocity [m/s] (0),
        ``pa``, ``pb`` chamber pressures [Pa] (``P_atm``), ``pt`` tank
        pressure [Pa] (VC only; ``P_atm`` -- the pre-charge is the
        supervisor's job), ``n_a``, ``n_b`` motor speeds [RPM] (0; the
        motors then follow the ARX from this speed with zero input),
        ``pa_meas``, ``pb_meas``, ``pt_meas`` initial RC-filter outputs [Pa]
        (default: settled, equal to the true pressure), ``seed`` of the
        measurement-noise generator (default: the plant's ``seed``, 0 unless
        given; None draws fresh entropy).

        Raises
        ------
        PneumpcInputError
            For an unknown key or an impossible value (naming it).
        """
        bad = sorted(set(initial) - set(_RESET_KEYS))
        if bad:
            raise PneumpcInputError(
                f"unknown initial-state key(s) {', '.join(map(repr, bad))} for {self.circuit}Plant"
                f".reset; allowed: {', '.join(_RESET_KEYS)}")
        if self._dpc and "pt" in initial or self._dpc and "pt_meas" in initial:
            raise PneumpcInputError("DPCPlant has no tank: do not pass pt / pt_meas to reset")
        g, geo = self.params.gas, self.params.geometry

        def num(key: str, default: float) -> float:
            v = initial.get(key, default)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise PneumpcInputError(f"initial {key} = {v!r} must be a number")
            v = float(v)
            if not math.isfinite(v):
                raise PneumpcInputError(f"initial {key} = {v!r} must be finite")
            return v

        y = num("y", geo.y_min)
        if not geo.y_min <= y <= geo.y_max:
            raise PneumpcInputError(
                f"initial y = {y!r} m lies outside the hard stops [{geo.y_min}, {geo.y_max}] m")
        v = num("v", 0.0)
        p = {}
        for key in ("pa", "pb", "pt"):
            p[key] = num(key, g.P_atm)
            if p[key] <= 0.0:
                raise PneumpcInputError(
                    f"initial {key} = {p[key]!r} Pa must be > 0 (absolute pressure)")
        meas = {}
        for key in ("pa", "pb", "pt"):
            meas[key] = num(key + "_meas", p[key])
            if meas[key] < 0.0:
                raise PneumpcInputError(f"initial {key}_meas = {meas[key]!r} Pa must be >= 0")
        n_a = num("n_a", 0.0)
        n_b = num("n_b", 0.0) if self._dpc else 0.0
        if not self._dpc and num("n_b", 0.0) != 0.0:
            raise PneumpcInputError("VCPlant has no pump B: initial n_b must be 0")
        seed = initial.get("seed", self.seed)
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))):
            raise PneumpcInputError(f"seed = {seed!r} must be an integer or None")
        self._rng = np.random.default_rng(seed)

        x = np.zeros(kn.N_STATE)
        x[kn.X_Y] = y
        x[kn.X_V] = v
        x[kn.X_PA] = p["pa"]
        x[kn.X_PB] = p["pb"]
        x[kn.X_PT] = p["pt"]
        R, T = g.R, g.T
        A_a, A_b = geo.A_a, geo.A_b
        V_a = volume_a(y, A_a, geo.V_a0)
        V_b = volume_b(y, A_b, geo.L, geo.V_b0)
        x[kn.X_MA] = p["pa"] * V_a / (R * T)
        x[kn.X_MB] = p["pb"] * V_b / (R * T)
        x[kn.X_MT] = 0.0 if self._dpc else p["pt"] * (geo.V_t + geo.V_t0) / (R * T)
        x[kn.X_FA] = meas["pa"]
        x[kn.X_FB] = meas["pb"]
        x[kn.X_FT] = meas["pt"]
        x[kn.X_STUCK] = 1.0 if v == 0.0 else 0.0
        self._x = x
        self._x0 = x.copy()          # state at reset (mass balance)
        self._x_prev = x.copy()      # state at the start of the last period
        self._x_fail = np.zeros(kn.N_STATE)
        self._n_hist = np.zeros((2, self._na))
        self._n_hist[0, :] = n_a
        self._n_hist[1, :] = n_b
        self._u_hist = np.zeros((2, self._nu))
        self._coil = np.zeros(4)
        self._e_valve = np.zeros(4)
        self._fifo: deque[tuple[int, bool]] = deque([(0, False)] * self.delay)
        # plant-only extra lags of the valve and pump paths (SPEC 16.1), beyond the delay line
        self._valve_fifo: deque[int] = deque([0] * self._valve_lag)
        self._pump_fifo: deque[tuple[int, bool]] = deque([(0, False)] * self._pump_lag)
        self._applied: tuple[int, bool] = (0, False)
        self._k = 0
        self._failed = False
        self._meas = self._measure()
        return self._meas

    # ------------------------------------------------------------------ step
    def step(self, mode: int, pump_on: bool = False) -> Measurement:
        """Command ``mode`` (1..5) and the VC pump switch ``S_p`` at ``t_k``; advance to
        ``t_{k+1}`` and return the measurement there.

        Both pass through the same actuation delay (``Timing.d_sw + d_hw``
        samples). ``pump_on`` is ignored by the DPC plant (its pumps follow
        the mode).

        Raises
        ------
        PneumpcInputError
            Unknown mode or a non-boolean / NaN pump command.
        SimulationError
            Numerical blow-up; ``last_good_state`` is :meth:`true_state` at ``t_k``.
        """
        if mode.__class__ is int and 1 <= mode <= N_MODES:
            mi = mode - 1
        else:
            if isinstance(mode, float) and math.isnan(mode):
                raise PneumpcInputError("mode is NaN; valid modes are 1..5 (or 'M1'..'M5')")
            mi = mode_index(mode)
        if pump_on is True or pump_on is False:
            pon = pump_on
        elif isinstance(pump_on, (int, np.integer, np.bool_)) and int(pump_on) in (0, 1):
            pon = bool(pump_on)
        else:
            raise PneumpcInputError(f"pump_on = {pump_on!r} must be True/False (or 0/1)")
        if self._failed:
            raise SimulationError("the plant failed earlier; call reset() before stepping again")

        fifo = self._fifo
        fifo.append((mi, pon))
        ami, apon = fifo.popleft()
        pump_cmd = (mi, pon) if self._direct else (ami, apon)  # D-V1: the pump's path
        if self._valve_lag:  # SPEC 16.1: the valves act later than the controller knows
            self._valve_fifo.append(ami)
            ami = self._valve_fifo.popleft()
        if self._pump_lag:
            self._pump_fifo.append(pump_cmd)
            pump_cmd = self._pump_fifo.popleft()
        self._applied = (ami, pump_cmd[1] if self._pump_lag else apon)
        cv1, cv2, ev1, ev2 = _MODE_VALVES_INT[ami]
        u_a, u_b = self._speed_inputs(*pump_cmd)
        if self._direct:  # D-V1: the setpoint acts from the command; the ARX delays it
            u_na, u_nb = math.nan, math.nan
        elif self._pump_lag:  # inputs of the next period: the head of the pump's own lag
            u_na, u_nb = self._speed_inputs(*self._pump_fifo[0])
        else:
            # inputs of the next period (head of the delay line), read by an ARX delay of 0
            u_na, u_nb = self._speed_inputs(*fifo[0]) if fifo else (math.nan, math.nan)
        x = self._x
        self._x_prev[:] = x
        pk = self._pk
        status = kn.advance_period(
            x, self._n_hist, self._u_hist, u_a, u_b, u_na, u_nb, cv1, cv2, ev1, ev2,
            self._coil, self._e_valve, pk.gas, pk.geom, pk.valves, pk.coil_decay,
            pk.pump_flow, pk.pump_power, pk.pump_bounds, pk.arx_a, pk.arx_b, pk.arx_delay,
            pk.fr_static, pk.fr_pos, pk.fr_neg, pk.Ts, self._opts, self.n_sub, self.sub_step,
            self._x_fail,
        )
        if status != kn.OK:
            self._failed = True
            t = self._k * self.Ts
            good = self._state_dict(self._x_prev, t)
            what = "a non-finite value" if status == kn.ERR_NONFINITE else "a pressure <= 0"
            raise SimulationError(
                f"{self.circuit} plant produced {what} between t = {t:.4f} s and "
                f"{t + self.Ts:.4f} s (mode M{ami + 1}); last good state: {good}",
                last_good_state=good,
            )
        self._k += 1
        self._meas = self._measure()
        return self._meas

    def _speed_inputs(self, mi: int, pon: bool) -> tuple[float, float]:
        """ARX inputs u_A, u_B [RPM] while mode index ``mi`` (0..4) and switch ``pon`` are in
        force: DPC runs pump A in M2 and pump B in M3; VC runs pump A while S_p is on."""
        if self._dpc:
            return (self._n_set[0] if mi == 1 else 0.0, self._n_set[1] if mi == 2 else 0.0)
        return (self._n_set[0] if pon else 0.0, 0.0)

    # ------------------------------------------------------------------ snapshots
    def snapshot(self) -> tuple[Any, ...]:
        """The plant's whole state at ``t_k``, to come back to with :meth:`restore`.

        State vector, pump and input histories, coil and energy meters, the delay
        lines, the sample index, the last reading and the noise generator's state: a
        plant restored and stepped with the same commands repeats its readings and
        its true state exactly. For what-if steps from a point of a replay (the
        per-command latency of ``identify twin``, issue 19). The tuple is opaque.
        """
        return (self._x.copy(), self._x_prev.copy(), self._x0.copy(), self._x_fail.copy(),
                self._n_hist.copy(), self._u_hist.copy(), self._coil.copy(), self._e_valve.copy(),
                tuple(self._fifo), tuple(self._valve_fifo), tuple(self._pump_fifo),
                self._applied, self._k, self._failed, self._meas,
                copy.deepcopy(self._rng.bit_generator.state))

    def restore(self, snapshot: tuple[Any, ...]) -> None:
        """Go back to the state :meth:`snapshot` returned (of this plant, any number of times)."""
        (x, x_prev, x0, x_fail, n_hist, u_hist, coil, e_valve, fifo, valve_fifo, pump_fifo,
         applied, k, failed, meas, rng_state) = snapshot
        self._x[:] = x
        self._x_prev[:] = x_prev
        self._x0[:] = x0
        self._x_fail[:] = x_fail
        self._n_hist[:] = n_hist
        self._u_hist[:] = u_hist
        self._coil[:] = coil
        self._e_valve[:] = e_valve
        self._fifo = deque(fifo)
        self._valve_fifo = deque(valve_fifo)
        self._pump_fifo = deque(pump_fifo)
        self._applied = applied
        self._k = k
        self._failed = failed
        self._meas = meas
        self._rng.bit_generator.state = copy.deepcopy(rng_state)

    # ------------------------------------------------------------------ sensors
    def measure(self) -> Measurement:
        """The measurement at the current sample ``t_k``, without stepping.

        It is the reading :meth:`reset` or the last :meth:`step` returned (the
        sensors are sampled once per period: with noise on, calling this again
        returns the same reading and draws no new noise).
        """
        return self._meas

    def _measure(self) -> Measurement:
        x = self._x
        y = x[kn.X_Y]
        pa = x[kn.X_FA]
        pb = x[kn.X_FB]
        pt = x[kn.X_FT] if not self._dpc else math.nan
        n_a = self._n_hist[0, 0]
        n_b = self._n_hist[1, 0]
        if self._noisy:
            z = self._rng.standard_normal(6)
            sy, sp, sn = self._noise
            y += sy * z[0]
            pa += sp * z[1]
            pb += sp * z[2]
            if not self._dpc:
                pt += sp * z[3]
            n_a += sn * z[4]
            n_b += sn * z[5]
        res = self._res
        yq = math.floor(y / res + 0.5) * res  # encoder: nearest count
        return Measurement(self._k * self.Ts, yq, float(pa), float(pb), float(pt),
                           float(n_a), float(n_b))

    # ------------------------------------------------------------------ inspection
    @property
    def time(self) -> float:
        """Current time ``t_k`` [s]."""
        return self._k * self.Ts

    @property
    def k(self) -> int:
        """Current sample index."""
        return self._k

    @property
    def applied(self) -> tuple[int, bool]:
        """Mode (1..5) and pump switch in force during the last period (after the delay)."""
        return self._applied[0] + 1, self._applied[1]

    def pending(self) -> list[tuple[int, bool]]:
        """Commanded (mode, pump_on) not yet in force, oldest first (length = delay)."""
        return [(m + 1, p) for m, p in self._fifo]

    def _state_dict(self, x: np.ndarray, t: float) -> dict[str, float]:
        g, geo = self.params.gas, self.params.geometry
        y = float(x[kn.X_Y])
        V_a = volume_a(y, geo.A_a, geo.V_a0)
        V_b = volume_b(y, geo.A_b, geo.L, geo.V_b0)
        V_t = geo.V_t + geo.V_t0
        thermal = self.options.thermal
        T = g.T

        def temp(P: float, m: float, V: float) -> float:
            return P * V / (m * g.R) if thermal and m > 0 else T

        d = {
            "t": t, "y": y, "v": float(x[kn.X_V]),
            "pa": float(x[kn.X_PA]), "pb": float(x[kn.X_PB]),
            "pt": math.nan if self._dpc else float(x[kn.X_PT]),
            "n_a": float(self._n_hist[0, 0]), "n_b": float(self._n_hist[1, 0]),
            "ta": temp(x[kn.X_PA], x[kn.X_MA], V_a), "tb": temp(x[kn.X_PB], x[kn.X_MB], V_b),
            "tt": math.nan if self._dpc else temp(x[kn.X_PT], x[kn.X_MT], V_t),
            "ma": float(x[kn.X_MA]), "mb": float(x[kn.X_MB]),
            "mt": 0.0 if self._dpc else float(x[kn.X_MT]),
            "pa_meas": float(x[kn.X_FA]), "pb_meas": float(x[kn.X_FB]),
            "pt_meas": math.nan if self._dpc else float(x[kn.X_FT]),
            "stuck": bool(x[kn.X_STUCK] > 0.5),
            "mode": self._applied[0] + 1, "pump_on": self._applied[1],
        }
        return d

    def true_state(self) -> dict[str, float]:
        """The unmeasured truth at ``t_k``.

        Keys: ``t`` [s], ``y`` [m], ``v`` [m/s], ``pa``, ``pb``, ``pt`` [Pa]
        (NaN for DPC), ``n_a``, ``n_b`` [RPM], ``ta``, ``tb``, ``tt`` gas
        temperatures [K] (``T`` unless the thermal model is on), ``ma``,
        ``mb``, ``mt`` air masses [kg], ``pa_meas``, ``pb_meas``, ``pt_meas``
        filter outputs before noise [Pa], ``stuck`` (Karnopp stick or at a
        stop), ``mode`` and ``pump_on`` in force during the last period.
        """
        return self._state_dict(self._x, self.time)

    def energy(self) -> dict[str, float]:
        """Electrical energy since reset [J]: ``pump_A``, ``pump_B``, ``CV1``, ``CV2``,
        ``EV1``, ``EV2``, and the sums ``pump``, ``valve``, ``system``."""
        x = self._x
        e = {"pump_A": float(x[kn.X_EPA]), "pump_B": float(x[kn.X_EPB])}
        for i, name in enumerate(VALVE_NAMES):
            e[name] = float(self._e_valve[i])
        e["pump"] = e["pump_A"] + e["pump_B"]
        e["valve"] = e["CV1"] + e["CV2"] + e["EV1"] + e["EV2"]
        e["system"] = e["pump"] + e["valve"]
        return e

    def valve_power(self) -> dict[str, float]:
        """Coil power of each valve during the last period, ``p_i[k]`` (SPEC 2.5) [W]."""
        return {name: float(self._coil[i]) for i, name in enumerate(VALVE_NAMES)}

    def masses(self) -> dict[str, float]:
        """Air masses [kg]: in ``chamber_a``, ``chamber_b``, ``tank`` now (integrated
        states) and cumulative since reset: ``pumped_in`` (by the pumps into the
        circuit), ``exhausted`` (EV1 + EV2), ``leaked`` (rod seal to atmosphere),
        ``piston_leak`` (A to B, internal), ``through_CV1``, ``through_CV2``,
        ``exhausted_EV1``, ``exhausted_EV2``, ``tank_leaked`` (VC tank to atmosphere,
        ``plant.tank_leak_conductance``), and ``initial`` (chambers + tank at reset)."""
        x, x0 = self._x, self._x0
        return {
            "chamber_a": float(x[kn.X_MA]), "chamber_b": float(x[kn.X_MB]),
            "tank": float(x[kn.X_MT]),
            "initial": float(x0[kn.X_MA] + x0[kn.X_MB] + x0[kn.X_MT]),
            "pumped_in": float(x[kn.X_MPUMPA] + x[kn.X_MPUMPB]),
            "exhausted": float(x[kn.X_MEV1] + x[kn.X_MEV2]),
            "exhausted_EV1": float(x[kn.X_MEV1]), "exhausted_EV2": float(x[kn.X_MEV2]),
            "leaked": float(x[kn.X_MLEAK]), "piston_leak": float(x[kn.X_MPL]),
            "through_CV1": float(x[kn.X_MCV1]), "through_CV2": float(x[kn.X_MCV2]),
            "tank_leaked": float(x[kn.X_MTLEAK]),
        }

    def mean_flows(self) -> dict[str, float]:
        """Mean mass flows over the last period [kg/s]: ``CV1``, ``CV2`` (into the
        chambers), ``EV1``, ``EV2`` (out), ``rod_leak``, ``piston_leak``,
        ``pump_A``, ``pump_B`` (delivered into the circuit), ``tank_leak``."""
        x, x1, Ts = self._x, self._x_prev, self.Ts
        idx = {"CV1": kn.X_MCV1, "CV2": kn.X_MCV2, "EV1": kn.X_MEV1, "EV2": kn.X_MEV2,
               "rod_leak": kn.X_MLEAK, "piston_leak": kn.X_MPL, "tank_leak": kn.X_MTLEAK,
               "pump_A": kn.X_MPUMPA, "pump_B": kn.X_MPUMPB}
        if self._k == 0:
            return {k: 0.0 for k in idx}
        return {k: float((x[i] - x1[i]) / Ts) for k, i in idx.items()}

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(t={self.time:.3f} s, sub_step={self.sub_step:g} s, "
                f"delay={self.delay})")


class DPCPlant(SimulatedPlant):
    """Direct pump control rig: pump A -> CV1 -> chamber A, pump B -> CV2 -> chamber B,
    exhaust valves EV1, EV2, cylinder with rod-seal leak (SPEC 1, 4).

    The mode also switches the pumps: M2 runs pump A (setpoint 4300 RPM),
    M3 runs pump B; the motors follow the ARX of SPEC 2.6. ``pump_on`` of
    :meth:`step` is ignored. ``Measurement.pt`` is NaN.
    """

    circuit: ClassVar[str] = "DPC"
    _dpc: ClassVar[bool] = True


class VCPlant(SimulatedPlant):
    """Valve control rig: pump A -> 2 L tank -> CV1/CV2 -> chambers, EV1, EV2 to
    atmosphere, cylinder with rod-seal leak (SPEC 1, 2.3, 4).

    The tank is a separate, mass-conserving volume (SPEC 2.3 plant form,
    polytropic index ``gas.n_tank``). Pump A runs while the (delayed)
    ``pump_on`` switch ``S_p`` is on; the hysteresis supervisor that
    computes ``S_p`` belongs to the caller.
    """

    circuit: ClassVar[str] = "VC"
    _dpc: ClassVar[bool] = False
