"""Residuals: each measurement against the controller's model for the command applied (SPEC 20).

:class:`ResidualGenerator` is fed the reading of every sample and the
command the loop applied at that sample. From sample ``k-1``'s reading it
predicts, with the prediction model of SPEC 5.2 (the same compiled
component kernels), what sample ``k`` should show, and returns the
difference -- one value per channel, in SI:

==========  ======================================================  ==========
channel     residual                                                unit
==========  ======================================================  ==========
``pa``      measured minus model rate of chamber A pressure         [Pa/s]
``pb``      same, chamber B                                         [Pa/s]
``pt``      same, tank (VC; NaN on DPC)                             [Pa/s]
``n_a``     measured minus the ARX observer's prediction, motor A    [RPM]
``n_b``     same, motor B (DPC; NaN on VC)                          [RPM]
``y``       second difference of y / Ts^2 minus model acceleration  [m/s^2]
==========  ======================================================  ==========

Details that make them usable on a rig:

* **Sensor lag.** The pressures pass 5 Hz RC filters (SPEC 3); the rate is
  that of the lag-inverted reading ``(p[k] - a p[k-1]) / (1 - a)``,
  ``a = exp(-Ts / tau)``, and the model is evaluated at the lag-inverted
  pressures (as ``controller.sensor_lag_compensation`` does).
* **Which command is in force.** SPEC 3 puts the effect of a command ``d``
  samples after it; a real link adds its own latency (a Modbus rig one
  more sample, issue 19). The model is evaluated for every mode; the
  residual is the smallest in magnitude over the commands issued ``d`` to
  ``d + 2`` samples before (``d - 1`` to ``d + 1`` for the motor input), so
  an unknown latency of up to two samples and the instant of a switch
  cause no residual, while a fault -- which contradicts every candidate --
  does.
* **Velocity** from :class:`pneumpc.control.estimator.VelocityEstimator`
  (the controllers' own).

The generator also keeps the model's **estimate** of each pressure
(integrated from the last trusted reading with the model rates), which a
"degrade" reaction substitutes for a failed pressure sensor.

**Compiled.** The per-sample work is one call of
:func:`pneumpc.diagnosis._kernel.generator_step` over state arrays the
object owns (issue 19: the detector's cost); ``backend="python"`` gives the
Python implementation it was ported from, which stays as the oracle: the two
are bit-identical (tests/diagnosis/test_compiled.py, D-DG10).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any, Mapping

import numpy as np

from pneumpc.control import layout as L
from pneumpc.control.estimator import VelocityEstimator
from pneumpc.diagnosis import _kernel as K
from pneumpc.diagnosis._kernel import model_acceleration, model_rates
from pneumpc.errors import PneumpcConfigError
from pneumpc.signals import Measurement

__all__ = ["ResidualGenerator", "CHANNELS", "UNITS", "replay_residuals"]

#: residual channels, in this order in every array of the package
CHANNELS = ("pa", "pb", "pt", "n_a", "n_b", "y")
#: SI unit of each channel's raw residual
UNITS = {"pa": "Pa/s", "pb": "Pa/s", "pt": "Pa/s", "n_a": "RPM", "n_b": "RPM", "y": "m/s^2"}
_IDX = {c: i for i, c in enumerate(CHANNELS)}

#: per chamber: (charge mode index, exhaust mode index) -- SPEC 1.1 (M2/M4 for A, M3/M5 for B)
CHAMBER_MODES = {"pa": (1, 3), "pb": (2, 4)}


def _model_setup(gen: Any, circuit: str, params: Any, d: int | None, extra_delay: int,
                 stick_velocity: float, speed_gain: float) -> None:
    """The model constants both generators hold (circuit, delays, model array, filter lag, ARX)."""
    gen.circuit = circuit
    gen.code = L.VC if circuit == "VC" else L.DPC
    gen.params = params
    gen.d = int(params.timing.delay if d is None else d)
    gen.extra = int(extra_delay)
    gen.speed_gain = float(speed_gain)
    gen.Ts = float(params.timing.Ts)
    gen.mp = L.model_array(params, friction_rule="breakaway", stick_velocity=stick_velocity)
    tau = 1.0 / (2.0 * math.pi * params.timing.pressure_filter_hz)
    gen.lag = math.exp(-gen.Ts / tau)
    gen.arx = [(np.asarray(q.arx.a, float), np.asarray(q.arx.b, float), int(q.arx.delay),
                float(q.speed_setpoint_rpm)) for q in (params.pumps.A, params.pumps.B)]


class _PythonResidualGenerator:
    """The Python reference of :class:`ResidualGenerator` (``backend="python"``): the oracle the
    compiled generator is tested against, bit for bit (tests/diagnosis/test_compiled.py, D-DG10).
    Same parameters and attributes as :class:`ResidualGenerator` (without ``backend``).
    """

    def __init__(self, circuit: str, params: Any, *, d: int | None = None, extra_delay: int = 2,
                 stick_velocity: float = 1e-3, speed_gain: float = 0.02) -> None:
        _model_setup(self, circuit, params, d, extra_delay, stick_velocity, speed_gain)
        g = params.geometry
        self.estimator = VelocityEstimator(self.Ts, g.y_min, g.y_max, zero_into_stops=True)
        self._hist = 8 + self.d + self.extra + max(len(a[1]) + a[2] for a in self.arx)
        self._rates = np.zeros((5, 2, 3))
        self.reset()

    def reset(self) -> None:
        """At rest, every earlier command M1 with the pump off."""
        nan = math.nan
        self._cmd: deque[tuple[int, int]] = deque([(0, 0)] * self._hist, maxlen=self._hist)
        # per pump: the motor input [RPM] of each command issued, most recent last
        self._u = [deque([0.0] * self._hist, maxlen=self._hist) for _ in range(2)]
        self._prev: list | None = None             # y, pa, pb, pt, n_a, n_b at k-1
        self._pinv_prev = [math.nan] * 3           # lag-inverted pressures at k-1
        self._rates_prev: list | None = None       # model rates at k-1 [5][2][3]
        self._acc_prev = math.nan                  # model acceleration at k-1
        self._y2 = math.nan                        # y at k-2
        self._n_obs = [[deque([0.0] * 4, maxlen=4) for _ in range(3)] for _ in range(2)]
        self._n_init = [False, False]
        self._same_prev = False
        self._t_prev = math.nan
        self.gaps = 0                              # readings not compared (clock gaps)
        self.estimator.reset()
        #: the model's estimate of each pressure [Pa] (pa, pb, pt), see :meth:`estimate`
        self.p_est = [math.nan, math.nan, math.nan]
        #: per chamber channel, the mode index (0..4) of the candidate chosen at the last update
        self.in_force = {"pa": 0, "pb": 0, "pt": 0}
        #: pa/pb: the residual as a fraction of the exhaust valve's model flow rate [-]
        self.exhaust_fraction = {"pa": math.nan, "pb": math.nan}
        #: pa/pb: (measured rate, model rate with both valves closed, with the charge valve
        #: open, with the exhaust valve open) [Pa/s] at the last update
        self.valve_rates = {"pa": (nan, nan, nan, nan), "pb": (nan, nan, nan, nan)}
        #: per channel: True if every candidate command agreed (no switch in the window)
        self.unambiguous = {"pa": True, "pb": True, "pt": True}
        self._trusted = {"pa": True, "pb": True, "pt": True}
        self._sp_in_force = 0
        self._n_pred = [math.nan, math.nan]
        self.k = 0

    # ------------------------------------------------------------------ API
    def update(self, meas: Measurement) -> np.ndarray:
        """Residuals (see :data:`CHANNELS`, raw SI) of the reading at ``t_k``; NaN where a channel
        cannot be judged (no previous reading, a non-finite value, not on this circuit)."""
        nan = math.nan
        z = [_f(getattr(meas, c, nan)) for c in ("y", "pa", "pb", "pt", "n_a", "n_b")]
        # the rig's own sample clock (a Modbus reading carries the twin's counter, t = k Ts):
        # a reading read twice (dt = 0) or after a lost sample (dt = 2 Ts) spans another time
        # than Ts, so it is not compared with the previous one (D-DG8)
        t = _f(getattr(meas, "t", nan))
        tp = self._t_prev
        gap = t == t and tp == tp and abs(t - tp - self.Ts) > 0.5 * self.Ts
        self._t_prev = t
        if gap:
            self._drop_previous()
        if self.code == L.DPC:
            z[3] = nan
        r = [nan] * 6
        a = self.lag
        prev = self._prev
        if prev is not None:
            pinv = [(z[1 + i] - a * prev[1 + i]) / (1.0 - a) for i in range(3)]
        else:
            pinv = z[1:4]
        rp = self._rates_prev
        Ts = self.Ts
        if rp is not None:
            cmd = self._cmd
            cands = [cmd[-1 - j] for j in range(self.d, self.d + self.extra + 1)]
            same = all(c == cands[0] for c in cands)
            pprev = self._pinv_prev
            same_now = same
            for ci, ch in enumerate(("pa", "pb", "pt")):
                meas_rate = (pinv[ci] - pprev[ci]) / Ts
                if meas_rate != meas_rate or meas_rate in (math.inf, -math.inf):
                    continue
                best, bm, bs = math.inf, 0, 0
                for (m, sp) in cands:
                    res = meas_rate - rp[m][sp][ci]
                    if abs(res) < abs(best):
                        best, bm, bs = res, m, sp
                if ci == 2:
                    self._sp_in_force = bs
                # a switch among the candidates now or one sample ago: the filter and the unknown
                # latency make this sample's rate unreliable -- not judged (NaN)
                r[ci] = best if (same and self._same_prev) else nan
                self.in_force[ch] = bm
                self.unambiguous[ch] = same
                if ci < 2:
                    hold = rp[0][0][ci]
                    chg = rp[CHAMBER_MODES[ch][0]][bs][ci]
                    exh = rp[CHAMBER_MODES[ch][1]][0][ci]
                    self.exhaust_fraction[ch] = best / (exh - hold) if exh != hold else nan
                    # the valve hypotheses (isolation, docs/diagnosis.md section 4): the rate
                    # measured, and the model's with the chamber's charge valve and its exhaust
                    # valve each open or closed (mass flows add at one state: SPEC 2.2)
                    self.valve_rates[ch] = (meas_rate, hold, chg, exh)
            self._same_prev = same_now
        else:
            self._same_prev = False
        # motors: the ARX observers with the applied inputs (SPEC 2.6)
        for p in range(2 if self.code == L.DPC else 1):
            ca, cb, delay, _ = self.arx[p]
            n = z[4 + p]
            if n != n:
                continue
            if not self._n_init[p]:
                # the first reading starts every observer (VC: the motor may still run after
                # the pre-charge)
                for q in range(3):
                    self._n_obs[p][q].extend([n] * 4)
                self._n_init[p] = True
                continue
            u = self._u[p]
            best, pred = math.inf, nan
            base = delay + self.d
            g = self.speed_gain
            for q, sh in enumerate((-1, 0, 1)):
                # an observer per input alignment: the ARX run on its own past estimates,
                # pulled towards the reading by `speed_gain` (1 would be the one-step ARX)
                nh = self._n_obs[p][q]
                acc = 0.0
                for i in range(len(ca)):
                    acc += ca[i] * nh[i]
                for j in range(len(cb)):
                    # u[k - delay - j]: the input of the command issued d + sh samples before it
                    idx = base + j + sh
                    acc += cb[j] * u[-(idx if idx > 1 else 1)]
                res = n - acc
                nh.appendleft(acc + g * res)
                if abs(res) < abs(best):
                    best, pred = res, acc
            r[3 + p] = best
            self._n_pred[p] = pred
        if gap:
            r[3] = r[4] = nan                      # the observers ran one step for another span
        # position: second difference against the model's acceleration at k-1
        y = z[0]
        if prev is not None:
            v = (y - 2.0 * prev[0] + self._y2) / (Ts * Ts) - self._acc_prev
            if v == v:
                r[5] = v
        self._advance(z, pinv)
        return np.array(r)

    def commanded(self, mode: int, pump_on: bool) -> None:
        """Record the command applied at ``t_k`` (call after :meth:`update`)."""
        m = int(mode) - 1
        sp = 1 if (pump_on and self.code == L.VC) else 0
        self._cmd.append((m, sp))
        for p in range(2):
            self._u[p].append(self.arx[p][3] * self._pump_on(p, (m, sp)))
        self.k += 1

    def overruled(self, mode: int, pump_on: bool) -> None:
        """The command last recorded (:meth:`commanded`) was not applied; ``mode`` and
        ``pump_on`` were (the rig loop's safe state after an overrun): it replaces it."""
        m = int(mode) - 1
        sp = 1 if (pump_on and self.code == L.VC) else 0
        self._cmd[-1] = (m, sp)
        for p in range(2):
            self._u[p][-1] = self.arx[p][3] * self._pump_on(p, (m, sp))

    def skip(self, mode: int = 1, pump_on: bool = False) -> None:
        """A sample without a judged reading (a safe sample of the rig loop): the command is
        recorded, and the next reading has no previous one to be compared with."""
        self.commanded(mode, pump_on)
        self._drop_previous()
        self.gaps -= 1

    def _drop_previous(self) -> None:
        """The next reading has no previous one to be compared with."""
        self._prev = None
        self._rates_prev = None
        self._acc_prev = math.nan
        self._y2 = math.nan
        self._same_prev = False
        self.gaps += 1

    def pump_in_force(self) -> bool:
        """VC: the pump switch of the command chosen as in force at the last update."""
        return bool(self._sp_in_force)

    def speed_estimate(self, channel: str) -> float:
        """The one-step ARX prediction of motor speed ``channel`` ("n_a", "n_b") [RPM]."""
        return float(self._n_pred[0 if channel == "n_a" else 1])

    def estimate(self, channel: str) -> float:
        """The model's estimate of pressure ``channel`` ("pa", "pb", "pt") now [Pa] (NaN if none)."""
        return float(self.p_est[("pa", "pb", "pt").index(channel)])

    def trust(self, channel: str, ok: bool) -> None:
        """Whether the last reading of a pressure channel may reset the model's estimate."""
        self._trusted[channel] = ok

    # ------------------------------------------------------------ internals
    def _pump_on(self, p: int, cmd: tuple[int, int]) -> float:
        m, s = cmd
        if self.code == L.VC:
            return float(s) if p == 0 else 0.0
        return float(L.MODE_TABLE[m, L.T_PUMPA if p == 0 else L.T_PUMPB])

    def _advance(self, z: list, pinv: list) -> None:
        """Evaluate the model at this sample's state for the next update."""
        y_raw = z[0]
        est = self.estimator
        Ts = self.Ts
        # model estimate of the pressures: integrate with the rates of the command in force,
        # restart from the reading whenever the reading is trusted
        pe = self.p_est
        rp = self._rates_prev
        if rp is not None:
            m_now, s_now = self._cmd[-1 - self.d] if self.d < len(self._cmd) else (0, 0)
            rr = rp[m_now][s_now]
            pe = [pe[i] + Ts * rr[i] for i in range(3)]
        else:
            pe = list(pe)
        tr = self._trusted
        for ci, ch in enumerate(("pa", "pb", "pt")):
            if pinv[ci] == pinv[ci] and tr[ch]:
                pe[ci] = pinv[ci]
        self.p_est = pe
        if y_raw == y_raw:
            y = est.clamp(y_raw)
            v = est.velocity(y)
            est.accept(y)
        else:
            est.reject(y_raw)
            y, v = math.nan, 0.0
        pa, pb = pe[0], pe[1]
        pt = pe[2] if self.code == L.VC else 0.0
        na = z[4] if z[4] == z[4] else 0.0
        nb = z[5] if z[5] == z[5] else 0.0
        if pa == pa and pb == pb and y == y and pt == pt:
            model_rates(pa, pb, pt, y, v, na, nb, self.code, self.mp, L.MODE_TABLE, self._rates)
            self._rates_prev = self._rates.tolist()
            self._acc_prev = float(model_acceleration(pa, pb, y, v, self.mp))
        else:
            self._rates_prev = None
            self._acc_prev = math.nan
        self._y2 = self._prev[0] if self._prev is not None else math.nan
        self._prev = z
        self._pinv_prev = list(pinv)


#: what ``backend`` may be (the compiled generator, or its Python reference)
BACKENDS = ("numba", "python")


def _check_backend(backend: str) -> str:
    if backend not in BACKENDS:
        raise PneumpcConfigError(
            f"backend = {backend!r}: use 'numba' (compiled, the default) or 'python' (the "
            f"reference implementation the compiled one is tested against)")
    return backend


class ResidualGenerator:
    """One-step-ahead residuals of the controller's model (see the module docstring).

    The per-sample work is one compiled call (:func:`pneumpc.diagnosis._kernel.generator_step`)
    over state arrays this object owns; ``backend="python"`` returns the Python reference
    instead (same interface; the compiled one equals it bit for bit, D-DG10).

    Parameters
    ----------
    circuit : str
        "DPC" or "VC".
    params : SystemParams
        The controller's model of the rig (``cfg.params``).
    d : int, optional
        Actuation delay the controller assumes [samples] (``timing.delay``).
    extra_delay : int
        Further samples of latency tolerated (default 2: the commands issued
        ``d .. d + extra_delay`` samples before are all candidates).
    stick_velocity : float
        Breakaway friction rule's stick velocity [m/s] (the plant's rule).
    speed_gain : float
        Motor-speed observer gain [-]: each observer's estimate moves this far
        towards the reading per sample (1: the one-step ARX; smaller: a motor
        that does not follow its input, a failed pump, shows as a growing
        residual instead of one ARX step's worth).
    backend : str
        "numba" (default) or "python" (the reference implementation).
    """

    def __new__(cls, *args: Any, backend: str = "numba", **kwargs: Any) -> Any:
        if _check_backend(backend) == "python" and cls is ResidualGenerator:
            return _PythonResidualGenerator(*args, **kwargs)
        return super().__new__(cls)

    def __init__(self, circuit: str, params: Any, *, d: int | None = None, extra_delay: int = 2,
                 stick_velocity: float = 1e-3, speed_gain: float = 0.02,
                 backend: str = "numba") -> None:
        self.backend = "numba"
        _model_setup(self, circuit, params, d, extra_delay, stick_velocity, speed_gain)
        g = params.geometry
        for _a, _b, _delay, _n in self.arx:
            if len(_a) > 4:
                raise PneumpcConfigError(
                    f"pump ARX order len(a) = {len(_a)}: the residual generator's "
                    f"speed observers keep 4 past speeds; use an ARX model with at most 4 a-terms")
        if self.d < 0 or self.extra < 0:
            raise PneumpcConfigError(
                f"d = {self.d}, extra_delay = {self.extra} [samples]: both must be >= 0")
        self._hist = 8 + self.d + self.extra + max(len(a[1]) + a[2] for a in self.arx)
        H = self._hist
        amax = max(len(a[0]) for a in self.arx)
        bmax = max(len(a[1]) for a in self.arx)
        C = np.zeros(K.C_SIZE, np.int64)
        C[K.C_D], C[K.C_EXTRA], C[K.C_CODE], C[K.C_H] = self.d, self.extra, self.code, H
        C[K.C_NPUMP] = 2 if self.code == L.DPC else 1
        C[K.C_AMAX], C[K.C_BMAX] = amax, bmax
        P = np.zeros(K.P_ARX + 2 * (amax + bmax))
        P[K.P_TS], P[K.P_LAG], P[K.P_GAIN] = self.Ts, self.lag, self.speed_gain
        P[K.P_YMIN], P[K.P_YMAX], P[K.P_TWO] = float(g.y_min), float(g.y_max), 2.0
        for p, (ca, cb, delay, _) in enumerate(self.arx):
            C[K.C_NA + p], C[K.C_NB + p], C[K.C_DEL + p] = len(ca), len(cb), delay
            P[K.P_ARX + p * amax:K.P_ARX + p * amax + len(ca)] = ca
            o = K.P_ARX + 2 * amax + p * bmax
            P[o:o + len(cb)] = cb
        self._C, self._P = C, P
        # the motor input [RPM] of each command (mode index, VC pump switch), per pump: the same
        # product the reference forms at every command
        self._utab = [[[self.arx[p][3] * self._pump_on(p, (m, s)) for s in range(2)]
                       for m in range(5)] for p in range(2)]
        self._F = np.empty(K.F_U + 2 * H)
        self._I = np.empty(K.I_CMD + 2 * H, np.int64)
        self._x = np.empty(7)
        self._r = np.empty(len(CHANNELS))
        self.reset()

    def reset(self) -> None:
        """At rest, every earlier command M1 with the pump off."""
        F, I = self._F, self._I
        F[:] = math.nan
        F[K.F_NOBS:K.F_NOBS + 24] = 0.0
        F[K.F_U:] = 0.0
        I[:] = 0
        I[K.I_UNAMB:K.I_UNAMB + 3] = 1
        I[K.I_TRUST:K.I_TRUST + 3] = 1
        I[K.I_ESTGAP] = 1
        self._head = 0
        self.k = 0

    # ------------------------------------------------------------------ API
    def update(self, meas: Measurement) -> np.ndarray:
        """Residuals (see :data:`CHANNELS`, raw SI) of the reading at ``t_k``; NaN where a channel
        cannot be judged (no previous reading, a non-finite value, not on this circuit)."""
        _read(meas, self._x)
        K.generator_step(self._x, self._F, self._I, self._P, self._C, self.mp, L.MODE_TABLE,
                         self._r)
        return self._r.copy()

    def commanded(self, mode: int, pump_on: bool) -> None:
        """Record the command applied at ``t_k`` (call after :meth:`update`)."""
        m = int(mode) - 1
        sp = 1 if (pump_on and self.code == L.VC) else 0
        h, H = self._head, self._hist
        I, F, u = self._I, self._F, self._utab
        I[K.I_CMD + h] = m
        I[K.I_CMD + H + h] = sp
        F[K.F_U + h] = u[0][m][sp]
        F[K.F_U + H + h] = u[1][m][sp]
        self._head = h = (h + 1) % H
        I[K.I_HEAD] = h
        self.k += 1

    def overruled(self, mode: int, pump_on: bool) -> None:
        """The command last recorded (:meth:`commanded`) was not applied; ``mode`` and
        ``pump_on`` were (the rig loop's safe state after an overrun): it replaces it."""
        m = int(mode) - 1
        sp = 1 if (pump_on and self.code == L.VC) else 0
        H = self._hist
        h = (self._head - 1) % H
        I, F, u = self._I, self._F, self._utab
        I[K.I_CMD + h] = m
        I[K.I_CMD + H + h] = sp
        F[K.F_U + h] = u[0][m][sp]
        F[K.F_U + H + h] = u[1][m][sp]

    def skip(self, mode: int = 1, pump_on: bool = False) -> None:
        """A sample without a judged reading (a safe sample of the rig loop): the command is
        recorded, and the next reading has no previous one to be compared with."""
        self.commanded(mode, pump_on)
        F, I = self._F, self._I
        I[K.I_HASPREV] = I[K.I_HASRATES] = I[K.I_SAMEPREV] = 0
        F[K.F_ACC] = F[K.F_Y2] = math.nan

    def pump_in_force(self) -> bool:
        """VC: the pump switch of the command chosen as in force at the last update."""
        return bool(self._I[K.I_SP])

    def speed_estimate(self, channel: str) -> float:
        """The one-step ARX prediction of motor speed ``channel`` ("n_a", "n_b") [RPM]."""
        return float(self._F[K.F_NPRED + (0 if channel == "n_a" else 1)])

    def estimate(self, channel: str) -> float:
        """The model's estimate of pressure ``channel`` ("pa", "pb", "pt") now [Pa] (NaN if none)."""
        return float(self._F[K.F_PEST + ("pa", "pb", "pt").index(channel)])

    def trust(self, channel: str, ok: bool) -> None:
        """Whether the last reading of a pressure channel may reset the model's estimate."""
        self._I[K.I_TRUST + ("pa", "pb", "pt").index(channel)] = 1 if ok else 0

    # the reference's attributes, read from the state arrays
    @property
    def p_est(self) -> list[float]:
        """The model's estimate of each pressure [Pa] (pa, pb, pt), see :meth:`estimate`."""
        return self._F[K.F_PEST:K.F_PEST + 3].tolist()

    @property
    def in_force(self) -> dict[str, int]:
        """Per chamber channel, the mode index (0..4) of the candidate chosen at the last update."""
        return dict(zip(("pa", "pb", "pt"), self._I[K.I_INF:K.I_INF + 3].tolist()))

    @property
    def unambiguous(self) -> dict[str, bool]:
        """Per channel: True if every candidate command agreed (no switch in the window)."""
        return {c: bool(v) for c, v in zip(("pa", "pb", "pt"),
                                           self._I[K.I_UNAMB:K.I_UNAMB + 3].tolist())}

    @property
    def exhaust_fraction(self) -> dict[str, float]:
        """pa/pb: the residual as a fraction of the exhaust valve's model flow rate [-]."""
        return dict(zip(("pa", "pb"), self._F[K.F_EXF:K.F_EXF + 2].tolist()))

    @property
    def valve_rates(self) -> dict[str, tuple[float, float, float, float]]:
        """pa/pb: (measured rate, model rate with both valves closed, with the charge valve open,
        with the exhaust valve open) [Pa/s] at the last update."""
        v = self._F[K.F_VR:K.F_VR + 8].tolist()
        return {"pa": tuple(v[:4]), "pb": tuple(v[4:])}

    @property
    def gaps(self) -> int:
        """Readings not compared with the previous one (clock gaps, D-DG8)."""
        return int(self._I[K.I_GAPS])

    # ------------------------------------------------------------ internals
    def _pump_on(self, p: int, cmd: tuple[int, int]) -> float:
        m, s = cmd
        if self.code == L.VC:
            return float(s) if p == 0 else 0.0
        return float(L.MODE_TABLE[m, L.T_PUMPA if p == 0 else L.T_PUMPB])


def _read(meas: Measurement, x: np.ndarray) -> None:
    """The reading into ``x`` (y, pa, pb, pt, n_a, n_b, t): a value that is not a number is NaN
    (the reference's ``float()`` or NaN); non-finite values are kept (the detector tells a
    missing reading from them)."""
    g = getattr
    try:
        x[0] = g(meas, "y", math.nan)
        x[1] = g(meas, "pa", math.nan)
        x[2] = g(meas, "pb", math.nan)
        x[3] = g(meas, "pt", math.nan)
        x[4] = g(meas, "n_a", math.nan)
        x[5] = g(meas, "n_b", math.nan)
        x[6] = g(meas, "t", math.nan)
    except (TypeError, ValueError):
        for i, c in enumerate(("y", "pa", "pb", "pt", "n_a", "n_b", "t")):
            x[i] = _fk(g(meas, c, math.nan))


def _fk(v: object) -> float:
    try:
        return float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan


def _f(v: object) -> float:
    try:
        x = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan
    return x if math.isfinite(x) else math.nan


def _meas_rows(series: Mapping[str, np.ndarray]) -> tuple[np.ndarray, ...]:
    g = lambda k: np.asarray(series[k], dtype=float) if k in series else None  # noqa: E731
    y, pa, pb = g("y_m"), g("pa_Pa"), g("pb_Pa")
    n = y.size
    nan = np.full(n, math.nan)
    pt = g("pt_Pa") if "pt_Pa" in series else nan
    na = g("n_a_rpm") if "n_a_rpm" in series else nan
    nb = g("n_b_rpm") if "n_b_rpm" in series else nan
    mode = np.asarray(series["mode"], dtype=np.int64)
    pump = np.asarray(series["pump_on"], dtype=np.int64) if "pump_on" in series else np.zeros(n, int)
    return y, pa, pb, pt, na, nb, mode, pump


def replay_residuals(circuit: str, series: Mapping[str, np.ndarray], *, params: Any,
                     d: int | None = None, backend: str = "numba") -> np.ndarray:
    """The raw residuals (``n x 6``, :data:`CHANNELS`) of a recorded run, sample by sample as
    on the rig (the recorded reading, then the recorded command); ``backend`` as in
    :class:`ResidualGenerator`."""
    gen = ResidualGenerator(circuit, params, d=d, backend=backend)
    y, pa, pb, pt, na, nb, mode, pump = _meas_rows(series)
    out = np.empty((y.size, len(CHANNELS)))
    for k in range(y.size):
        m = Measurement(k * gen.Ts, y[k], pa[k], pb[k], pt[k], na[k], nb[k])
        out[k] = gen.update(m)
        gen.commanded(int(mode[k]), bool(pump[k]))
    return out
