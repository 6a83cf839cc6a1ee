"""DVMPC3P (DPC) and DVMPC3V (VC): discrete-valued MPC with energy costs (SPEC 5).

At each sample the controller builds the predicted-state vector at t_k from
the measurement and from what it remembers (previous position and speeds,
previous acceleration, the modes it commanded, its estimate of the valve
coil powers), predicts the ``d`` delay steps with the already committed
modes, lets the configured solver find the cheapest of the 5^Nm move
sequences over the next Np steps, and returns the first mode.
"""

from __future__ import annotations

import math
import numbers
import time
from collections import deque
from dataclasses import dataclass
from typing import ClassVar, Sequence

import numpy as np

from pneumpc.control import layout as L
from pneumpc.control.config import DVMPCConfig
from pneumpc.control.estimator import VelocityEstimator
from pneumpc.control.pump_model import prediction_params
from pneumpc.control.predict_nb import acceleration_at
from pneumpc.control.solvers import SOLVERS, HorizonProblem, Solver
from pneumpc.errors import PneumpcConfigError, PneumpcInputError
from pneumpc.params import SystemParams, reading_params
from pneumpc.readings import DEFAULT_VARIANT
from pneumpc.signals import Y_MARGIN_M, Measurement, check_measurement

__all__ = ["SolveInfo", "DVMPCController", "DVMPC3P", "DVMPC3V"]

# plausibility limits of a measurement (pneumpc.signals); outside them the sample falls back to M1
_Y_MARGIN_M = Y_MARGIN_M


@dataclass(frozen=True)
class SolveInfo:
    """What happened at the last :meth:`DVMPCController.step`.

    Attributes
    ----------
    mode : int
        Mode commanded (1..5).
    sequence : tuple of int
        Optimal move sequence (modes 1..5); ``(1,)*Nm`` on fallback.
    cost : float
        Its predicted cost [m^2 + weighted J]; NaN on fallback.
    solve_ms : float
        Wall time of the solver call [ms] (0 on fallback).
    step_ms : float
        Wall time of the whole controller step, state building included [ms].
    nodes : int
        Moves predicted by the solver (Ndelta steps each).
    fallback : str
        Why M1 was commanded instead of the optimum; "" if not.
    solver : str
        Solver name.
    proven_optimal : bool
        The search finished: ``sequence`` is the optimum (always, unless
        ``controller.time_budget_ms`` stopped it, SPEC 13).
    gap : float
        ``cost`` minus the least bound of what the search left unexplored
        (0 when proven) [cost units].
    """

    mode: int = 1
    sequence: tuple[int, ...] = ()
    cost: float = math.nan
    solve_ms: float = 0.0
    step_ms: float = 0.0
    nodes: int = 0
    fallback: str = ""
    solver: str = ""
    proven_optimal: bool = True
    gap: float = 0.0


class DVMPCController:
    """Common machinery of DVMPC3P and DVMPC3V (use those classes).

    Parameters
    ----------
    config : DVMPCConfig
        Horizon, weights and solver.
    params : SystemParams, optional
        The prediction model's parameters; if omitted, the rig's under reading
        ``variant`` (:func:`pneumpc.params.reading_params`).
    variant : {"rig", "rig-0.2", "literal"}
        Reading of the source for omitted ``params`` (SPEC 17.3): ``"rig"``
        (default, as ``pneumpc run``) or ``"literal"`` (``DEFAULT_PARAMS``, SPEC 2).
    """

    circuit: ClassVar[str]
    _circuit_code: ClassVar[int]
    _weights: ClassVar[tuple[str, ...]]

    def __init__(self, config: DVMPCConfig, params: SystemParams | None = None, *,
                 variant: str = DEFAULT_VARIANT) -> None:
        if params is None:  # the default reading, as the command line (SPEC 17.3, D-WF6)
            params = reading_params(variant)
        if not isinstance(config, DVMPCConfig):
            raise PneumpcConfigError(f"config must be a DVMPCConfig, got {type(config).__name__}")
        if not isinstance(params, SystemParams):
            raise PneumpcConfigError(
                f"params must be a pneumpc.params.SystemParams (e.g. DEFAULT_PARAMS or "
                f"with_overrides(DEFAULT_PARAMS, {{...}})), got {type(params).__name__}"
            )
        foreign = [w for w in ("w_bi", "w_i", "w_p", "w_cv") if w not in self._weights
                   and getattr(config, w) != 0.0]
        if foreign:
            raise PneumpcConfigError(
                f"{', '.join(foreign)} is not a weight of {type(self).__name__}; its cost uses "
                f"{', '.join(self._weights)} (SPEC 5.3)"
            )
        self.config = config
        self.d = params.timing.delay if config.delay is None else config.delay
        # the pump-speed model of the prediction (config.pump_model, docs/fidelity.md)
        params = prediction_params(params, config.pump_model, self.d, config.pump_tau_s,
                                   config.pump_delay)
        self.params = params
        self.mp = L.model_array(params, substeps=config.predict_substeps,
                                friction_rule=config.friction_rule,
                                stick_velocity=config.stick_velocity_m_s)
        self.Ts = params.timing.Ts
        self.solver: Solver = SOLVERS[config.solver](self.mp, params)
        Np = config.Np
        i = np.arange(1, Np + 1, dtype=np.float64)
        self._wabs = np.ascontiguousarray(self._abs_weights(i, Np))
        self._wE = np.array([config.w_v, config.w_p, config.w_cv], dtype=np.float64)
        self._setpoint_a = params.pumps.A.speed_setpoint_rpm
        self._setpoint_b = params.pumps.B.speed_setpoint_rpm
        tau = 1.0 / (2.0 * math.pi * params.timing.pressure_filter_hz)
        self._lag_a = math.exp(-self.Ts / tau)
        self._coil_P = np.array([params.valves.by_name(n).power_W for n in ("CV1", "CV2", "EV1", "EV2")])
        g = params.geometry
        # velocity by backward difference, its own component (SPEC 3; D-C3, D-C8)
        self.estimator = VelocityEstimator(self.Ts, g.y_min, g.y_max, zero_into_stops=True,
                                           y_margin=_Y_MARGIN_M)
        self.last_solve = SolveInfo(solver=config.solver)
        self.reset()

    # ----------------------------------------------------------------- API
    @property
    def window_length(self) -> int:
        """Setpoints needed per step: ``yd(t_k + j Ts)`` for ``j = 0..d+Np``."""
        return self.d + self.config.Np + 1

    def reset(self) -> None:
        """Forget the past: at rest, every earlier command M1, pumps off."""
        hist = self.d + L.UH_MAX + 2
        self._cmd: deque[int] = deque([0] * hist, maxlen=hist)      # mode indices, oldest first
        self._pump: deque[float] = deque([0.0] * hist, maxlen=hist)  # VC pump commands
        self.estimator.reset()
        self._na = np.zeros(L.NA_MAX)
        self._nb = np.zeros(L.NA_MAX)
        self._acc_prev = 0.0
        self._coil = np.zeros(4)
        self._coil_before = self._coil           # the estimate before the last sample's update
        # ARX inputs in force at indices -1, -2, ... (most recent first) [RPM]
        self._ua = np.zeros(L.UH_MAX)
        self._ub = np.zeros(L.UH_MAX)
        self._prev_seq = np.zeros(self.config.Nm, dtype=np.int64)
        self._p_prev = np.full(3, math.nan)      # measured pa, pb, pt at t_{k-1}
        self.last_solve = SolveInfo(solver=self.config.solver)

    def step(self, meas: Measurement, setpoint_window: Sequence[float] | np.ndarray,
             pump_on: bool = False) -> int:
        """Choose the mode (1..5) to command at ``meas.t``.

        Parameters
        ----------
        meas : Measurement
            Sensors at t_k.
        setpoint_window : array_like, length :attr:`window_length`
            ``yd(t_k + j Ts)`` for ``j = 0..d+Np`` [m].
        pump_on : bool
            VC: the pump switch S_p commanded at t_k (ignored for DPC).

        Returns
        -------
        int
            Mode 1..5. Bad measurements (including ``meas=None`` or a
            measurement without the fields of :class:`Measurement`) or no
            finite cost give M1, with the reason in :attr:`last_solve`
            ``.fallback``; no exception.

        Raises
        ------
        PneumpcInputError
            If ``setpoint_window`` is not numeric or does not have exactly
            :attr:`window_length` values (a programming error, not bad data).
        """
        t0 = time.perf_counter()
        win = self._window(setpoint_window)
        sp = 1.0 if (pump_on and self._circuit_code == L.VC) else 0.0
        reason = self._check(meas)
        if not reason and not np.all(np.isfinite(win)):
            reason = "setpoint window has non-finite values"
        x0 = None
        solve_ms, nodes, cost = 0.0, 0, math.nan
        proven, bound = True, math.nan
        seq = np.zeros(self.config.Nm, dtype=np.int64)
        if not reason:
            x0 = self._state(meas, sp)
            prob = HorizonProblem(
                x0=x0,
                committed=np.array(list(self._cmd)[len(self._cmd) - self.d:], dtype=np.int64),
                committed_sp=self._committed_sp(sp),
                yd=np.ascontiguousarray(win[self.d + 1: self.d + self.config.Np + 1]),
                wabs=self._wabs, wE=self._wE, nm=self.config.Nm, ndelta=self.config.Ndelta,
                circuit=self._circuit_code,
                incumbents=np.stack([self._prev_seq,
                                     np.concatenate([self._prev_seq[1:], self._prev_seq[-1:]])]),
            )
            ts = time.perf_counter()
            res = self.solver.solve(prob)
            solve_ms = (time.perf_counter() - ts) * 1e3
            nodes, cost = res.nodes, res.cost
            proven = bool(getattr(self.solver, "last_proven", True))
            bound = float(getattr(self.solver, "last_bound", cost))
            if math.isfinite(res.cost):
                seq = res.seq
            else:
                reason = "no candidate sequence has a finite predicted cost"
        mode_idx = int(seq[0]) if not reason else 0
        self._remember(meas, x0, mode_idx, sp, seq if not reason else None)
        self.last_solve = SolveInfo(
            mode=mode_idx + 1,
            sequence=tuple(int(s) + 1 for s in seq) if not reason else (1,) * self.config.Nm,
            cost=float(cost) if not reason else math.nan,
            solve_ms=solve_ms, step_ms=(time.perf_counter() - t0) * 1e3, nodes=int(nodes),
            fallback=reason, solver=self.config.solver, proven_optimal=proven,
            gap=float(cost - bound) if (not reason and not proven) else 0.0,
        )
        return mode_idx + 1

    def observe(self, meas: Measurement, mode: int, pump_on: bool = False) -> None:
        """Record a sample at which ``mode`` (1..5) and ``pump_on`` were commanded by
        someone else (e.g. the VC tank pre-charge, M1 with the pump on).

        Updates the controller's memory exactly as :meth:`step` would have had it
        chosen ``mode``: the commanded history (hence the modes and pump switch it
        predicts as committed over the next ``d`` samples), the ARX input and speed
        histories, the coil-power estimate, previous position and acceleration.
        Nothing is solved; :attr:`last_solve` is unchanged.
        """
        if _is_int(mode) and 1 <= int(mode) <= 5:
            mode_idx = int(mode) - 1
        else:
            raise PneumpcInputError(f"mode = {mode!r} must be an integer 1..5")
        sp = 1.0 if (pump_on and self._circuit_code == L.VC) else 0.0
        x0 = None if self._check(meas) else self._state(meas, sp)
        self._remember(meas, x0, mode_idx, sp, None)

    def overruled(self, mode: int, pump_on: bool = False) -> None:
        """The mode :meth:`step` last returned was not applied; ``mode`` (1..5) and
        ``pump_on`` were (the rig loop's safe state after an overrun, SPEC 13).

        The commanded history then holds them (with ``d = 0`` also the coil-power estimate and
        the ARX inputs, which that command put in force at once), as if :meth:`observe` had
        been called instead of :meth:`step`. :attr:`last_solve` (what was decided) and the
        warm start of the next solve are kept.
        """
        if _is_int(mode) and 1 <= int(mode) <= 5:
            mode_idx = int(mode) - 1
        else:
            raise PneumpcInputError(f"mode = {mode!r} must be an integer 1..5")
        sp = 1.0 if (pump_on and self._circuit_code == L.VC) else 0.0
        self._cmd[-1] = mode_idx
        self._pump[-1] = sp
        if self.d == 0:
            self._in_force(mode_idx, sp)

    def warmup(self) -> None:
        """Compile (or load from cache) and run the solver once; state is unchanged."""
        saved = (self._cmd.copy(), self._pump.copy(), self.estimator.copy(), self._na.copy(),
                 self._nb.copy(), self._acc_prev, self._coil.copy(), self._prev_seq.copy(),
                 self.last_solve, self._ua.copy(), self._ub.copy(), self._p_prev.copy())
        p = self.params
        meas = Measurement(t=0.0, y=0.5 * (p.geometry.y_min + p.geometry.y_max),
                           pa=1.5e5, pb=1.5e5, pt=1.8e5 if self._circuit_code == L.VC else math.nan,
                           n_a=0.0, n_b=0.0)
        self.step(meas, np.full(self.window_length, meas.y + 0.01), pump_on=True)
        if self.config.time_budget_ms is not None:
            self._calibrate_budget(meas)
        (self._cmd, self._pump, self.estimator, self._na, self._nb, self._acc_prev, self._coil,
         self._prev_seq, self.last_solve, self._ua, self._ub, self._p_prev) = saved

    def _calibrate_budget(self, meas: Measurement) -> None:
        """Node budget of ``controller.time_budget_ms`` (SPEC 13).

        Numba code cannot read a clock, so the budget is a number of moves
        predicted: the time per move is measured here on full searches of a
        few set-point steps (median over solves of >= 100 moves), and the
        budget is 80 % of ``time_budget_ms`` at that rate. Fixed for the run,
        so a run is reproducible for a given budget (``node_budget``).
        """
        solver = self.solver
        solver.max_nodes = 0
        per: list[float] = []
        for rep in range(3):
            for dy in (0.01, 0.03, -0.02, 0.0, 0.05):
                self.step(meas, np.full(self.window_length, meas.y + dy), pump_on=True)
                ls = self.last_solve
                if ls.nodes >= 100 and ls.solve_ms > 0:
                    per.append(ls.solve_ms / ls.nodes)
        ms_per_node = float(np.median(per)) if per else 1e-3
        self.ns_per_node = ms_per_node * 1e6
        self.node_budget = max(5 * self.config.Nm, int(0.8 * self.config.time_budget_ms / ms_per_node))
        solver.max_nodes = self.node_budget

    # ------------------------------------------------------------ internals
    def _abs_weights(self, i: np.ndarray, Np: int) -> np.ndarray:
        raise NotImplementedError

    def _window(self, setpoint_window: object) -> np.ndarray:
        try:
            win = np.asarray(setpoint_window, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise PneumpcInputError(
                f"setpoint_window must be {self.window_length} numbers yd(t_k + j Ts) [m]; "
                f"could not read it as numbers ({exc})"
            ) from None
        if win.size != self.window_length:
            raise PneumpcInputError(
                f"setpoint_window has {win.size} values; {type(self).__name__} needs exactly "
                f"{self.window_length} (yd at t_k + j Ts, j = 0..d+Np = 0..{self.window_length - 1})"
            )
        return win

    def _check(self, meas: Measurement) -> str:
        # the shared plausibility check (pneumpc.signals, SPEC 13: baselines and the rig reuse it)
        g = self.params.geometry
        return check_measurement(meas, y_min=g.y_min, y_max=g.y_max,
                                 has_tank=self._circuit_code == L.VC)

    def _clamp_y(self, y: float) -> float:
        g = self.params.geometry
        return min(max(y, g.y_min), g.y_max)

    def _committed_sp(self, sp: float) -> np.ndarray:
        """VC pump switch in force at indices 0..d: commanded at t_{k-d}..t_{k-1}, then now."""
        if self._circuit_code == L.DPC:
            return np.zeros(self.d + 1)
        past = list(self._pump)[len(self._pump) - self.d:] if self.d > 0 else []
        return np.array(past + [sp], dtype=np.float64)

    def _state(self, meas: Measurement, sp: float) -> np.ndarray:
        x = np.zeros(L.X_SIZE)
        x[L.X_PA], x[L.X_PB] = meas.pa, meas.pb
        x[L.X_PT] = meas.pt if self._circuit_code == L.VC else 0.0
        if self.config.sensor_lag_compensation and np.all(np.isfinite(self._p_prev[:2])):
            # invert the first-order RC filter of the pressure sensors (not in the source)
            a = self._lag_a
            x[L.X_PA] = (meas.pa - a * self._p_prev[0]) / (1.0 - a)
            x[L.X_PB] = (meas.pb - a * self._p_prev[1]) / (1.0 - a)
            if self._circuit_code == L.VC and math.isfinite(self._p_prev[2]):
                x[L.X_PT] = (meas.pt - a * self._p_prev[2]) / (1.0 - a)
        # position clamped into the stops (D-C3): a reading a few mm beyond them (sensor
        # offset, tolerated by _check) would otherwise give negative chamber volumes
        y = self._clamp_y(float(meas.y))
        x[L.X_Y] = y
        # velocity by backward difference (0 at the first sample), over the time since the
        # last valid position (D-C8), none into a stop (D-C3): control/estimator.py
        x[L.X_V] = self.estimator.velocity(y)
        x[L.X_ACCP] = self._acc_prev
        x[L.X_SP] = self._committed_sp(sp)[0]
        x[L.X_PC:L.X_PC + 4] = self._coil
        x[L.X_NA] = meas.n_a
        x[L.X_NA + 1:L.X_NA + L.NA_MAX] = self._na[: L.NA_MAX - 1]
        x[L.X_NB] = meas.n_b
        x[L.X_NB + 1:L.X_NB + L.NA_MAX] = self._nb[: L.NA_MAX - 1]
        x[L.X_UA:L.X_UA + L.UH_MAX] = self._ua
        x[L.X_UB:L.X_UB + L.UH_MAX] = self._ub
        x[L.X_ACC] = acceleration_at(x[L.X_PA], x[L.X_PB], x[L.X_Y], x[L.X_V], self.mp)
        return x

    def _remember(self, meas: Measurement, x0: np.ndarray | None, mode_idx: int, sp: float,
                  seq: np.ndarray | None) -> None:
        # mode in force on [t_k, t_k+1]: committed d samples ago (or the new one if d = 0)
        in_force = self._cmd[len(self._cmd) - self.d] if self.d > 0 else mode_idx
        pump_in_force = self._pump[len(self._pump) - self.d] if self.d > 0 else sp
        self._coil_before = self._coil
        # what is in force on [t_k, t_k+1] becomes index -1 of the next sample's ARX history
        self._ua[1:] = self._ua[:-1]
        self._ub[1:] = self._ub[:-1]
        self._in_force(in_force, pump_in_force)
        self._cmd.append(mode_idx)
        self._pump.append(sp)
        self._p_prev = np.array([_num(getattr(meas, f, math.nan)) for f in ("pa", "pb", "pt")],
                                dtype=np.float64)
        if x0 is not None:
            self._acc_prev = float(x0[L.X_ACC])
            self.estimator.accept(float(x0[L.X_Y]))
            self._na = np.concatenate([[meas.n_a], self._na[:-1]])
            self._nb = np.concatenate([[meas.n_b], self._nb[:-1]])
        else:
            self._acc_prev = 0.0
            for name, arr in (("n_a", "_na"), ("n_b", "_nb")):
                v = getattr(meas, name, math.nan)
                h = getattr(self, arr)
                setattr(self, arr, np.concatenate([[float(v) if _finite(v) else h[0]], h[:-1]]))
            self.estimator.reject(getattr(meas, "y", math.nan))
        if seq is not None:
            self._prev_seq = np.asarray(seq, dtype=np.int64).copy()

    def _in_force(self, in_force: int, pump_in_force: float) -> None:
        """The coil-power estimate and the ARX inputs at index -1 for the mode (index) and VC
        pump switch in force on [t_k, t_k+1] (``_coil_before``: the estimate at t_k)."""
        dec = self.params.valves.coil_decay
        self._coil = (dec * self._coil_before
                      + (1.0 - dec) * self._coil_P * L.MODE_TABLE[in_force, :4])
        if self._circuit_code == L.DPC:
            self._ua[0] = self._setpoint_a * L.MODE_TABLE[in_force, L.T_PUMPA]
            self._ub[0] = self._setpoint_b * L.MODE_TABLE[in_force, L.T_PUMPB]
        else:
            self._ua[0] = self._setpoint_a * pump_in_force
            self._ub[0] = 0.0


def _is_int(v: object) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, (bool, np.bool_))


def _num(v: object) -> float:
    """``float(v)`` if that is finite, else NaN."""
    return float(v) if _finite(v) else math.nan  # type: ignore[arg-type]


def _finite(v: object) -> bool:
    try:
        return math.isfinite(float(v))  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return False


class DVMPC3P(DVMPCController):
    """DVMPC3P for direct pump control (SPEC 5.3): squared error + BITAE + valve and pump energy.

    ``J = sum_i e_i^2 + w_bi (Np - i + 1) Ts |e_i| + w_v E_v,i + w_p E_p,i``
    """

    circuit = "DPC"
    _circuit_code = L.DPC
    _weights = ("w_bi", "w_v", "w_p")

    def _abs_weights(self, i: np.ndarray, Np: int) -> np.ndarray:
        return self.config.w_bi * (Np - i + 1.0) * self.Ts


class DVMPC3V(DVMPCController):
    """DVMPC3V for valve control (SPEC 5.3): squared error + ITAE + valve and charge-valve energy.

    ``J = sum_i e_i^2 + w_i i Ts |e_i| + w_v E_v,i + w_cv E_cv,i``
    """

    circuit = "VC"
    _circuit_code = L.VC
    _weights = ("w_i", "w_v", "w_cv")

    def _abs_weights(self, i: np.ndarray, Np: int) -> np.ndarray:
        return self.config.w_i * i * self.Ts
