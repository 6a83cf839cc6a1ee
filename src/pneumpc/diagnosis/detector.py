"""Fault detection, isolation and reaction (SPEC 20).

:class:`FaultDetector` runs beside the controller, one sample at a time:

1. **residuals** of the controller's own model for the command applied
   (:class:`~pneumpc.diagnosis.residuals.ResidualGenerator`), normalised by
   the fault-free scale of each channel, ``z = r / scale``;
2. **decision**: per channel a two-sided CUSUM ``g+ = max(0, g+ + z - nu)``,
   ``g- = max(0, g- - z - nu)`` against ``h``; a single sample with
   ``|z| > spike``; a reading that stays bit-identical longer than ``flat``
   samples (pressures and motor speeds carry noise); a non-finite reading.
   Every number comes from fault-free runs (:mod:`pneumpc.diagnosis.thresholds`);
3. **isolation** from the pattern (docs/diagnosis.md, the table in
   :func:`isolate`): which channel, which sign, and what the command in force
   asked of that chamber (charge, exhaust, hold), the motor residual beside a
   chamber's, the size of a chamber's loss against its exhaust valve's flow; a
   valve alarm whose two valve hypotheses have not separated waits for them,
   at most :data:`ISOLATION_WAIT` samples (D-DG11; :meth:`FaultDetector.finish`
   raises one still waiting when the run ends);
4. **reaction** per kind (:data:`DEFAULT_REACTIONS`, configurable):
   ``alarm`` (record it), ``degrade`` (a failed pressure or speed sensor is
   replaced by the model's estimate for the rest of the run) or ``safe``
   (every output off for the rest of the run).

Each fault is reported once (kind, target). The detector never reads a
clock and holds no I/O; its cost per sample is measured by
``benchmarks/bench_diagnosis.py``. Steps 1 and 2 are one compiled call per
sample (:func:`pneumpc.diagnosis._kernel.detector_step`); steps 3 and 4 run
in Python when a test fires. ``backend="python"`` gives the Python
implementation, the oracle the compiled one equals bit for bit (D-DG10).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from pneumpc.control import layout as L
from pneumpc.diagnosis import _kernel as K
from pneumpc.diagnosis.residuals import (
    CHANNELS, ResidualGenerator, _check_backend, _meas_rows, _read, replay_residuals,
)
from pneumpc.diagnosis.thresholds import Thresholds, load_thresholds
from pneumpc.errors import PneumpcConfigError
from pneumpc.signals import Measurement

__all__ = ["Alarm", "FaultDetector", "DEFAULT_REACTIONS", "ACTIONS", "isolate",
           "replay_residuals", "replay_alarms", "parse_reactions", "score_detection"]

#: what a reaction may be
ACTIONS = ("alarm", "degrade", "safe")
SENSOR_KINDS = ("stuck", "dropout", "spike", "drift", "noise")
#: reaction per fault kind; ``KIND:TARGET`` keys override (SPEC 20, docs/diagnosis.md)
DEFAULT_REACTIONS: dict[str, str] = {
    "stuck": "degrade", "dropout": "degrade", "drift": "degrade", "noise": "alarm",
    "spike": "alarm",
    # without a position reading there is no position control: outputs off
    "stuck:y": "safe", "dropout:y": "safe", "drift:y": "safe",
    "stuck-open": "alarm", "stuck-closed": "alarm", "pump-fail": "alarm", "leak": "alarm",
    "unexplained": "alarm",
}
_PRESSURES = ("pa", "pb", "pt")
_IY = CHANNELS.index("y")
_CHAMBER = {"pa": ("CV1", "EV1", "A"), "pb": ("CV2", "EV2", "B")}
#: a chamber loss below this fraction of its exhaust valve's flow is a seal leak, not the valve
LEAK_FRACTION = 0.35
#: samples a valve alarm may wait for its two valve hypotheses to separate (D-DG11) [samples]
ISOLATION_WAIT = 10
_CHAMBER_CHANNELS = tuple((CHANNELS.index(c), c) for c in _CHAMBER)


@dataclass
class _Wait:
    """A chamber alarm whose valve is not yet told (D-DG11): the sample its statistic crossed
    ``h``, that statistic, the context it was built in, the other isolation inputs, and the two
    valve hypotheses' misfits so far."""

    k: int
    context: str
    stat: float
    kw: dict[str, Any]
    e0: float
    e1: float


@dataclass(frozen=True)
class Alarm:
    """One detected fault (a ``metrics.json`` ``alarms`` entry).

    Attributes
    ----------
    t_s : float
        Time of the decision, on the tracking clock [s].
    kind, target : str
        The diagnosis, in the ``--fault`` vocabulary (e.g. ``stuck-open``, ``EV1``).
    residual : str
        The residual channel whose test fired (``pa``, ``pb``, ``pt``, ``n_a``,
        ``n_b``, ``y``).
    statistic : float
        The test statistic at the decision (CUSUM value, ``|z|`` or samples) [-].
    test : str
        ``cusum``, ``spike``, ``flat`` or ``missing``.
    action : str
        The reaction taken (:data:`ACTIONS`).
    """

    t_s: float
    kind: str
    target: str
    residual: str
    statistic: float
    test: str
    action: str

    def to_dict(self) -> dict[str, Any]:
        """The metrics.json form."""
        return {"t_s": self.t_s, "kind": self.kind, "target": self.target,
                "residual": self.residual, "statistic": self.statistic, "test": self.test,
                "action": self.action}


def parse_reactions(specs: "list[str] | tuple[str, ...]") -> dict[str, str]:
    """``KIND[:TARGET]=ACTION`` strings to a reactions mapping (over the defaults).

    Raises
    ------
    PneumpcConfigError
        Malformed item or an action not in :data:`ACTIONS`.
    """
    out = dict(DEFAULT_REACTIONS)
    for s in specs:
        key, sep, act = str(s).partition("=")
        if not sep or not key.strip() or act.strip() not in ACTIONS:
            raise PneumpcConfigError(
                f"reaction {s!r}: the form is KIND[:TARGET]=ACTION with ACTION one of "
                f"{', '.join(ACTIONS)} (e.g. stuck-open:EV1=safe)")
        out[key.strip()] = act.strip()
    return out


def isolate(channel: str, sign: int, context: str, circuit: str, *, motor_low: bool = False,
            fraction: float = math.nan, other_valve: bool = False,
            position_frozen: bool = False) -> tuple[str, str]:
    """``(kind, target)`` from a residual pattern (the diagnosis table, docs/diagnosis.md).

    Parameters
    ----------
    channel : str
        The residual that fired.
    sign : int
        +1: the reading is above the model's, -1 below.
    context : str
        What the command in force did to that chamber: ``charge``, ``exhaust``
        or ``hold`` (tank: ``pump`` or ``hold``).
    motor_low : bool
        The chamber's pump motor residual is negative (the motor is slower
        than its model).
    fraction : float
        The chamber's residual over its exhaust valve's model flow rate [-].
    other_valve : bool
        In a charge (exhaust) context: the measured rates were closer to the
        model's with *both* of the chamber's valves open than to its hold rate,
        i.e. the valve commanded closed is open, not the one commanded open
        closed (:class:`FaultDetector` decides it over the samples that built
        the statistic and could tell the two apart, by a margin of ``h``; D-DG6).
    position_frozen : bool
        The position reading did not change while the statistic was built,
        and the other chamber's residual grew with the opposite sign (the
        signature of a carriage that moves behind a frozen reading).
    """
    if position_frozen and channel in ("pa", "pb", "y"):
        return ("stuck", "y")
    if channel in ("n_a", "n_b"):
        pump = "A" if channel == "n_a" else "B"
        return ("pump-fail", pump) if sign < 0 else ("unexplained", channel)
    if channel == "y":
        return ("unexplained", "y")
    if channel == "pt":
        if sign < 0 and context == "pump":
            return ("pump-fail", "A")
        return ("unexplained", "pt")
    cv, ev, pump = _CHAMBER[channel]
    if context == "charge":
        if sign < 0:
            if circuit == "DPC" and motor_low:
                return ("pump-fail", pump)
            return ("stuck-open", ev) if other_valve else ("stuck-closed", cv)
        return ("unexplained", channel)
    if context == "exhaust":
        if sign > 0:
            return ("stuck-open", cv) if other_valve else ("stuck-closed", ev)
        return ("unexplained", channel)
    # hold: neither valve of the chamber commanded open
    if sign < 0:
        if channel == "pb" and abs(fraction) < LEAK_FRACTION:
            return ("leak", "rod")
        return ("stuck-open", ev)
    return ("stuck-open", cv)


class _PythonFaultDetector:
    """The Python reference of :class:`FaultDetector` (``backend="python"``): the oracle the
    compiled detector is tested against, bit for bit (tests/diagnosis/test_compiled.py, D-DG10).
    Same parameters and attributes.
    """

    _backend = "python"

    def __init__(self, circuit: str, params: Any, thresholds: Thresholds | None = None, *,
                 d: int | None = None, reactions: Mapping[str, str] | None = None) -> None:
        self._setup(circuit, params, thresholds, d, reactions)
        self.reset()

    def _setup(self, circuit: str, params: Any, thresholds: Thresholds | None, d: int | None,
               reactions: Mapping[str, str] | None) -> None:
        if circuit not in ("DPC", "VC"):
            raise PneumpcConfigError(f"circuit = {circuit!r} must be 'DPC' or 'VC'")
        self.circuit = circuit
        self.thresholds = thresholds if thresholds is not None else load_thresholds(circuit)
        if self.thresholds.circuit != circuit:
            raise PneumpcConfigError(
                f"thresholds are for {self.thresholds.circuit}, the detector for {circuit}")
        self.reactions = dict(DEFAULT_REACTIONS)
        for k, v in (reactions or {}).items():
            if v not in ACTIONS:
                raise PneumpcConfigError(f"reaction {k}={v!r}: the action must be one of {ACTIONS}")
            self.reactions[k] = v
        self.gen = ResidualGenerator(circuit, params, d=d, backend=self._backend)
        self.Ts = float(params.timing.Ts)
        th = self.thresholds
        self._scale = np.array([th.scale[c] for c in CHANNELS], dtype=float)
        self._h = [float(th.h[c]) for c in CHANNELS]
        self._spike = [float(th.spike[c]) for c in CHANNELS]
        self._flat = [th.flat[c] for c in CHANNELS]
        self._nu = float(th.nu)
        self._live = [(i, c) for i, c in enumerate(CHANNELS) if self._exists(c)]
        self._order = [(_IY, "y")] + [(i, c) for i, c in enumerate(CHANNELS) if c != "y"]

    def reset(self) -> None:
        """No history, no alarms."""
        self.gen.reset()
        n = len(CHANNELS)
        self._gp = [0.0] * n
        self._gm = [0.0] * n
        # per channel and sign: evidence by context since the CUSUM last sat at 0
        self._ctx: list[list[dict[str, float]]] = [[{}, {}] for _ in range(n)]
        # per chamber channel, sign and context: the squared normalised misfit of the two valve
        # hypotheses (both valves closed; both open) over the samples that built the statistic
        self._hyp: list[list[dict[str, list[float]]]] = [[{}, {}] for _ in range(n)]
        # per channel and sign: the sample at which the statistic last left 0
        self._since = [[0, 0] for _ in range(n)]
        self._y_last = math.nan
        self._y_same = 0                   # samples the position reading has not changed
        self._last = [math.nan] * n
        self._same = [0] * n
        self._motor_low = [0.0, 0.0]
        self._pending = [0.0] * n          # a jump beyond `spike` awaiting the next sample
        self._quiet = 0                    # samples left without judging the pressures
        self._muted = False                # the pressures were not judged at this sample
        # per channel and sign: a valve alarm waiting for its isolation (D-DG11)
        self._wait: list[list[_Wait | None]] = [[None, None] for _ in range(n)]
        self._n_waiting = 0
        self._gmax = [0.0] * n             # the largest CUSUM statistic so far (calibration)
        self.alarms: list[Alarm] = []
        self._seen: set[tuple[str, str]] = set()
        #: sensors replaced by the model's estimate ("degrade")
        self.degraded: set[str] = set()
        #: True once a "safe" reaction was taken: the loop keeps every output off
        self.safe = False
        self.z = np.full(n, math.nan)
        self._k = 0
        self._n_pred = [math.nan, math.nan]

    # ------------------------------------------------------------------ API
    def update(self, meas: Measurement, t_s: float | None = None) -> list[Alarm]:
        """Feed the reading of one sample (before its command); the alarms it raised."""
        t = self._k * self.Ts if t_s is None else float(t_s)
        r = self.gen.update(meas)
        self.z = r / self._scale
        z = self.z.tolist()
        new: list[Alarm] = []
        raw = [getattr(meas, c, math.nan) for c in CHANNELS]
        yv = _f(raw[_IY])
        self._y_same = self._y_same + 1 if yv == self._y_last else 0
        self._y_last = yv
        for i, c in self._live:
            v = _f(raw[i])
            # missing reading
            if not math.isfinite(v):
                if c not in self.degraded:
                    new += self._raise(t, "dropout", c, c, 1.0, "missing")
                self._same[i] = 0
                continue
            # flat line
            lim = self._flat[i]
            if lim is not None:
                self._same[i] = self._same[i] + 1 if v == self._last[i] else 0
                if self._same[i] + 1 > lim and c not in self.degraded:
                    new += self._raise(t, "stuck", c, c, float(self._same[i] + 1), "flat")
            self._last[i] = v
        # the position first: a jump of the position reading also corrupts the pressure
        # residuals (the model's chamber volumes and velocity come from it), so while one is
        # pending the pressures are not judged (this sample and the next two)
        iy = _IY
        zy = z[iy]
        if zy == zy and abs(zy) > self._spike[iy]:
            self._quiet = 3
        self._muted = self._quiet > 0
        for i, c in self._order:
            zi = z[i]
            if c in _PRESSURES and self._quiet > 0:
                self._pending[i] = 0.0
                continue
            if zi != zi or c in self.degraded:
                self._pending[i] = 0.0
                continue
            if c in ("n_a", "n_b"):
                p = 0 if c == "n_a" else 1
                self._motor_low[p] = 0.9 * self._motor_low[p] + 0.1 * min(zi, 0.0)
            # spike: a jump beyond `spike` answered by one of the other sign beyond `spike / 2` at
            # the next sample (a reading that jumped and came back, or stepped: the calibration
            # sets `spike` above every such pair of the fault-free runs); a jump that is not
            # answered goes to the CUSUM one sample late
            feed = [zi]
            if c not in ("n_a", "n_b"):
                pend = self._pending[i]
                if pend != 0.0 and zi * pend < 0.0 and abs(zi) > 0.5 * self._spike[i]:
                    self._pending[i] = 0.0
                    new += self._raise(t, "spike", c, c, float(abs(pend)), "spike")
                    continue
                if abs(zi) > self._spike[i]:
                    feed = [pend] if pend != 0.0 else []
                    self._pending[i] = zi
                else:
                    feed = ([pend] if pend != 0.0 else []) + [zi]
                    self._pending[i] = 0.0
            for zv in feed:
                new += self._cusum(i, c, zv, t)
        if self._quiet > 0:
            self._quiet -= 1
        new += self._waits(t, self._k)
        self._k += 1
        return new

    def commanded(self, mode: int, pump_on: bool) -> None:
        """Record the command applied at this sample (after :meth:`update`)."""
        self.gen.commanded(mode, pump_on)

    def overruled(self, mode: int, pump_on: bool) -> None:
        """The command last recorded was not applied; ``mode``, ``pump_on`` were (the rig
        loop's safe state after an overrun, SPEC 13)."""
        self.gen.overruled(mode, pump_on)

    def _cusum(self, i: int, c: str, zi: float, t: float) -> list[Alarm]:
        """One step of channel ``i``'s two-sided CUSUM; the alarm it raises, isolated."""
        out: list[Alarm] = []
        nu = self._nu
        if self._gp[i] == 0.0 and self._gm[i] == 0.0 and -nu <= zi <= nu:
            return out                  # the usual fault-free sample: nothing accumulates
        ctx = self._context(c)
        chamber = c in _CHAMBER
        for s, g in ((0, self._gp), (1, self._gm)):
            inc = (zi if s == 0 else -zi) - self._nu
            if g[i] == 0.0 and inc > 0:
                self._since[i][s] = self._k
            g[i] = max(0.0, g[i] + inc)
            ev = self._ctx[i][s]
            if g[i] == 0.0:
                ev.clear()
                if chamber:
                    self._hyp[i][s].clear()
            elif inc > 0:
                ev[ctx] = ev.get(ctx, 0.0) + inc
                if chamber:
                    self._weigh(i, s, c, ctx)
            if g[i] > self._gmax[i]:
                self._gmax[i] = g[i]
            if g[i] > self._h[i]:
                context = max(ev, key=ev.get) if ev else ctx
                out += self._crossing(t, self._k, i, s, c, context, float(g[i]),
                                      *self._isolation_inputs(i, s, c, context))
                g[i] = 0.0
                ev.clear()
                if chamber:
                    self._hyp[i][s].clear()
        return out

    def _weigh(self, i: int, s: int, c: str, ctx: str) -> None:
        """Add this sample's misfit of the two valve hypotheses of chamber ``c`` (see
        :func:`isolate` ``other_valve``): the chamber with both valves closed (the hold rate),
        and with both open (charge + exhaust - hold: the mass flows add, SPEC 2.2)."""
        mr, hold, chg, exh = self.gen.valve_rates[c]
        sc = self._scale[i]
        # a sample at which the two hypotheses predict rates closer than the fault-free residual
        # spread (|difference| / scale <= nu) cannot tell them apart: no evidence either way
        if not abs(chg + exh - 2.0 * hold) > self._nu * sc:
            return
        e = self._hyp[i][s].setdefault(ctx, [0.0, 0.0])
        e[0] += ((mr - hold) / sc) ** 2
        e[1] += ((mr - (chg + exh - hold)) / sc) ** 2

    def skip(self) -> None:
        """A sample the loop commanded safe without judging a reading (every output off)."""
        self.gen.skip(1, False)
        self._k += 1

    def substitute(self, meas: Measurement) -> Measurement:
        """``meas`` with every degraded sensor replaced by the model's estimate (SPEC 20)."""
        if not self.degraded:
            return meas
        vals = {c: getattr(meas, c) for c in ("y", "pa", "pb", "pt", "n_a", "n_b")}
        for c in self.degraded:
            if c in _PRESSURES:
                vals[c] = self.gen.estimate(c)
            elif c in ("n_a", "n_b"):
                vals[c] = self.gen.speed_estimate(c)
        return Measurement(meas.t, vals["y"], vals["pa"], vals["pb"], vals["pt"], vals["n_a"],
                           vals["n_b"])

    @property
    def g_max(self) -> dict[str, float]:
        """The largest CUSUM statistic each channel reached since :meth:`reset` [-]."""
        return dict(zip(CHANNELS, self._gmax))

    @property
    def alarm_dicts(self) -> list[dict[str, Any]]:
        """:attr:`alarms` in the metrics.json form."""
        return [a.to_dict() for a in self.alarms]

    # ------------------------------------------------------------ internals
    def _exists(self, c: str) -> bool:
        return not ((self.circuit == "DPC" and c == "pt") or (self.circuit == "VC" and c == "n_b"))

    def _context(self, c: str) -> str:
        if c not in _PRESSURES:
            return "-"
        m = self.gen.in_force[c]
        if c == "pt":
            return "pump" if self.gen.pump_in_force() else "hold"
        charge, exhaust = (1, 3) if c == "pa" else (2, 4)
        return "charge" if m == charge else ("exhaust" if m == exhaust else "hold")

    def _isolation_inputs(self, i: int, s: int, c: str, context: str
                          ) -> tuple[bool, float, bool, bool, float, float, bool]:
        """What :func:`isolate` needs of channel ``i``'s statistic of sign ``s`` as it crosses
        ``h``: ``(motor_low, fraction, other_valve, position_frozen, e0, e1, has)`` with the
        two valve hypotheses' misfits ``e0`` (both closed), ``e1`` (both open) and whether any
        sample weighed them (``has``)."""
        low = c in ("pa", "pb") and self._motor_low[0 if c == "pa" else 1] < -0.5
        other_valve, frozen, e0, e1, has = False, False, math.nan, math.nan, False
        if c in _CHAMBER:
            e = self._hyp[i][s].get(context)
            has = e is not None
            if e is not None:
                e0, e1 = e[0], e[1]
            # "both open" must fit better by as much as an alarm needs evidence (h, in the same
            # normalised units): a sample or two around a switch is no reason to leave the table
            other_valve = bool(e is not None and e[0] - e[1] > self._h[i])
            # a frozen position reading: unchanged since this statistic left 0, while the other
            # chamber's residual of the opposite sign accumulates too (a carriage moving behind
            # the reading compresses one chamber and expands the other, SPEC 2.2)
            j = CHANNELS.index("pb" if c == "pa" else "pa")
            g_other = self._gm[j] if s == 0 else self._gp[j]
            frozen = self._y_same >= self._k - self._since[i][s] and g_other > 0.0
        return low, self.gen.exhaust_fraction.get(c, math.nan), other_valve, frozen, e0, e1, has

    def _crossing(self, t: float, k: int, i: int, s: int, c: str, context: str, stat: float,
                  low: bool, frac: float, other: bool, frozen: bool, e0: float, e1: float,
                  has: bool) -> list[Alarm]:
        """A CUSUM of channel ``i``, sign ``s`` crossed ``h`` at sample ``k``: its alarm, or
        none yet if the valve it names rests on hypotheses that have not separated (D-DG11:
        it waits, at most :data:`ISOLATION_WAIT` samples, see :meth:`_waits`)."""
        if self._wait[i][s] is not None:
            return []               # this statistic's alarm already waits for its isolation
        sign = 1 if s == 0 else -1
        kw: dict[str, Any] = {"motor_low": low, "fraction": frac, "position_frozen": frozen}
        if has and not abs(e0 - e1) > self._h[i] and (
                isolate(c, sign, context, self.circuit, other_valve=True, **kw)
                != isolate(c, sign, context, self.circuit, other_valve=False, **kw)):
            self._wait[i][s] = _Wait(k, context, stat, kw, e0, e1)
            self._n_waiting += 1
            return []
        kind, target = isolate(c, sign, context, self.circuit, other_valve=other, **kw)
        return self._raise(t, kind, target, c, stat, "cusum")

    def _waits(self, t: float, k: int) -> list[Alarm]:
        """Sample ``k`` of every waiting valve alarm (D-DG11): a sample judged in the context
        the statistic was built in adds its misfit of the two valve hypotheses (as
        :meth:`_weigh`); the alarm is raised once one hypothesis leads by ``h``, or after
        :data:`ISOLATION_WAIT` samples (then "both open" must lead by ``h``, as D-DG6)."""
        out: list[Alarm] = []
        if not self._n_waiting:
            return out
        for i, c in _CHAMBER_CHANNELS:
            for s in (0, 1):
                w = self._wait[i][s]
                if w is None:
                    continue
                h = self._h[i]
                if (k > w.k and not self._muted and c not in self.degraded
                        and math.isfinite(self.z[i]) and self._context(c) == w.context):
                    mr, hold, chg, exh = self.gen.valve_rates[c]
                    sc = self._scale[i]
                    if abs(chg + exh - 2.0 * hold) > self._nu * sc:
                        w.e0 += ((mr - hold) / sc) ** 2
                        w.e1 += ((mr - (chg + exh - hold)) / sc) ** 2
                if abs(w.e0 - w.e1) > h or k - w.k >= ISOLATION_WAIT:
                    out += self._resolve(t, i, s, c)
        return out

    def _resolve(self, t: float, i: int, s: int, c: str) -> list[Alarm]:
        """Raise the waiting alarm of channel ``i``, sign ``s`` at ``t`` [s]: "both open"
        names the valve if it leads by ``h`` (D-DG6), else the table's default."""
        w = self._wait[i][s]
        assert w is not None
        self._wait[i][s] = None
        self._n_waiting -= 1
        kind, target = isolate(c, 1 if s == 0 else -1, w.context, self.circuit,
                               other_valve=bool(w.e0 - w.e1 > self._h[i]), **w.kw)
        return self._raise(t, kind, target, c, w.stat, "cusum")

    def finish(self, t_s: float) -> list[Alarm]:
        """The run is over at ``t_s`` [s]: every alarm still waiting for its valve's
        isolation (D-DG11) is raised now, by D-DG6's rule, so that none is lost. Returns them
        (they are in :attr:`alarms` too)."""
        out: list[Alarm] = []
        for i, c in _CHAMBER_CHANNELS:
            for s in (0, 1):
                if self._wait[i][s] is not None:
                    out += self._resolve(float(t_s), i, s, c)
        return out

    def _action(self, kind: str, target: str) -> str:
        a = self.reactions.get(f"{kind}:{target}", self.reactions.get(kind, "alarm"))
        if a == "degrade" and target not in ("pa", "pb", "pt", "n_a", "n_b"):
            a = "safe" if kind in SENSOR_KINDS and target == "y" else "alarm"
        return a

    def _raise(self, t: float, kind: str, target: str, channel: str, stat: float,
               test: str) -> list[Alarm]:
        if (kind, target) in self._seen:
            return []
        self._seen.add((kind, target))
        action = self._action(kind, target)
        if action == "degrade":
            self.degraded.add(target)
            if target in _PRESSURES:
                self.gen.trust(target, False)
        elif action == "safe":
            self.safe = True
        a = Alarm(round(t, 9), kind, target, channel, stat, test, action)
        self.alarms.append(a)
        return [a]


#: the detector's kind per test of the compiled kernel (missing, flat, spike)
_TEST_KINDS = ("dropout", "stuck", "spike")


class FaultDetector(_PythonFaultDetector):
    """Residuals, decision tests, isolation and reactions (see the module docstring).

    The per-sample work -- the residual generator's step, the flat-line and missing tests,
    the spike rule and the CUSUMs -- is one compiled call
    (:func:`pneumpc.diagnosis._kernel.detector_step`) over state arrays; it reports the tests
    that fired, and isolation, reactions and alarms are done here in Python (they run only when
    a test fires). ``backend="python"`` returns the Python reference instead (same interface;
    the compiled one equals it bit for bit, D-DG10).

    Parameters
    ----------
    circuit : str
        "DPC" or "VC".
    params : SystemParams
        The controller's model of the rig.
    thresholds : Thresholds, optional
        Default: the packaged ones of ``circuit`` (:func:`load_thresholds`).
    d : int, optional
        Actuation delay the controller assumes [samples].
    reactions : mapping, optional
        Kind (or ``KIND:TARGET``) to action; missing kinds: :data:`DEFAULT_REACTIONS`.
    backend : str
        "numba" (default) or "python" (the reference implementation).
    """

    _backend = "numba"

    def __new__(cls, *args: Any, backend: str = "numba", **kwargs: Any) -> Any:
        if _check_backend(backend) == "python" and cls is FaultDetector:
            return _PythonFaultDetector(*args, **kwargs)
        return super().__new__(cls)

    def __init__(self, circuit: str, params: Any, thresholds: Thresholds | None = None, *,
                 d: int | None = None, reactions: Mapping[str, str] | None = None,
                 backend: str = "numba") -> None:
        self._setup(circuit, params, thresholds, d, reactions)
        DP = np.empty(K.DP_SIZE)
        DP[K.DP_SCALE:K.DP_SCALE + 6] = self._scale
        DP[K.DP_H:K.DP_H + 6] = self._h
        DP[K.DP_SPIKE:K.DP_SPIKE + 6] = self._spike
        DP[K.DP_FLAT:K.DP_FLAT + 6] = [-1.0 if f is None else float(f) for f in self._flat]
        DP[K.DP_NU] = self._nu
        DP[K.DP_TWO] = 2.0
        self._DP = DP
        self._DF = np.empty(K.DF_SIZE)
        self._DI = np.empty(K.DI_SIZE, np.int64)
        self._EV = np.empty((K.EV_MAX, K.E_SIZE))
        self.reset()

    def reset(self) -> None:
        """No history, no alarms."""
        super().reset()
        DF, DI = self._DF, self._DI
        DF[:] = 0.0
        DF[K.DF_YLAST] = math.nan
        DF[K.DF_LAST:K.DF_LAST + 6] = math.nan
        DF[K.DF_Z:K.DF_Z + 6] = math.nan
        DI[:] = 0
        for i, c in enumerate(CHANNELS):
            DI[K.DI_LIVE + i] = 1 if self._exists(c) else 0
        self._sync()

    # ------------------------------------------------------------------ API
    def update(self, meas: Measurement, t_s: float | None = None) -> list[Alarm]:
        """Feed the reading of one sample (before its command); the alarms it raised."""
        gen = self.gen
        _read(meas, gen._x)
        n = K.detector_step(gen._x, gen._F, gen._I, gen._P, gen._C, gen.mp, L.MODE_TABLE, gen._r,
                            self._DP, self._DF, self._DI, self._EV)
        self.z = self._DF[K.DF_Z:K.DF_Z + 6].copy()
        if not n and not self._n_waiting:
            return []
        if n > K.EV_MAX:  # pragma: no cover - bounded by construction (36 per sample)
            raise RuntimeError(f"fault detector: {n} events in one sample, room for {K.EV_MAX}")
        k = int(self._DI[K.DI_K]) - 1
        t = k * self.Ts if t_s is None else float(t_s)
        self._muted = bool(self._DI[K.DI_MUTED])
        new: list[Alarm] = []
        for e in self._EV[:n].tolist():
            test, i = int(e[K.E_TEST]), int(e[K.E_CH])
            c = CHANNELS[i]
            if test == K.T_MISSING:
                new += self._raise(t, "dropout", c, c, 1.0, "missing")
            elif test == K.T_FLAT:
                new += self._raise(t, "stuck", c, c, e[K.E_STAT], "flat")
            elif test == K.T_SPIKE:
                new += self._raise(t, "spike", c, c, e[K.E_STAT], "spike")
            else:
                new += self._crossing(
                    t, k, i, int(e[K.E_S]), c, K.CTX_NAMES[int(e[K.E_CTX])], e[K.E_STAT],
                    bool(e[K.E_LOW]), e[K.E_FRAC], bool(e[K.E_OTHER]), bool(e[K.E_FROZEN]),
                    e[K.E_E0], e[K.E_E1], bool(e[K.E_HAS]))
        new += self._waits(t, k)
        return new

    def skip(self) -> None:
        """A sample the loop commanded safe without judging a reading (every output off)."""
        self.gen.skip(1, False)
        self._DI[K.DI_K] += 1

    @property
    def g_max(self) -> dict[str, float]:
        """The largest CUSUM statistic each channel reached since :meth:`reset` [-]."""
        return dict(zip(CHANNELS, self._DF[K.DF_GMAX:K.DF_GMAX + 6].tolist()))

    # ------------------------------------------------------------ internals
    def _raise(self, t: float, kind: str, target: str, channel: str, stat: float,
               test: str) -> list[Alarm]:
        out = super()._raise(t, kind, target, channel, stat, test)
        if out:
            self._sync()
        return out

    def _sync(self) -> None:
        """The kernel's view of the alarms raised so far: which sensors are degraded, and per
        test and channel whether an alarm would be new and whether its reaction degrades."""
        DI = self._DI
        for i, c in enumerate(CHANNELS):
            DI[K.DI_DEG + i] = 1 if c in self.degraded else 0
            for tst, kind in enumerate(_TEST_KINDS):
                DI[K.DI_EMIT + 6 * tst + i] = 0 if (kind, c) in self._seen else 1
                DI[K.DI_DEGR + 6 * tst + i] = 1 if self._action(kind, c) == "degrade" else 0


def _f(v: object) -> float:
    try:
        x = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan
    return x


def replay_alarms(circuit: str, series: Mapping[str, np.ndarray], *, params: Any,
                  thresholds: Thresholds | None = None, d: int | None = None,
                  t_s: np.ndarray | None = None, clock: bool = False,
                  backend: str = "numba") -> list[Alarm]:
    """The alarms a detector would raise on a recorded run (reactions are recorded, not played).

    ``t_s`` [s]: the time of each row (default: the series' ``t_s``), for the alarm times.
    ``clock``: the readings carry that time as the rig's sample clock (a repeated or skipped
    sample is then not judged, D-DG8); by default the rows are taken as consecutive samples.
    ``backend``: as in :class:`FaultDetector`.
    """
    det = FaultDetector(circuit, params, thresholds, d=d, backend=backend)
    y, pa, pb, pt, na, nb, mode, pump = _meas_rows(series)
    ts = np.asarray(series["t_s"], float) if t_s is None and "t_s" in series else t_s
    for k in range(y.size):
        tk = float(ts[k]) if clock and ts is not None else k * det.Ts
        m = Measurement(tk, y[k], pa[k], pb[k], pt[k], na[k], nb[k])
        det.update(m, None if ts is None else float(ts[k]))
        det.commanded(int(mode[k]), bool(pump[k]))
    if y.size:
        det.finish((y.size - 1) * det.Ts if ts is None else float(ts[-1]))
    return det.alarms


def score_detection(target: str, alarms: "list[Mapping[str, Any]]", onset_s: float,
                    end_s: float = math.inf, *, grace_s: float = 0.5) -> dict[str, Any]:
    """The ``faults.json`` fields of SPEC 20 for one injected fault.

    Parameters
    ----------
    target : str
        The injected fault's target (``EV1``, ``rod``, ``A``, ``pb``, ...).
    alarms : list of mappings
        The run's ``metrics.json`` ``alarms``.
    onset_s, end_s : float
        The fault's window on the tracking clock [s]; alarms up to ``grace_s``
        after its end still count.

    Returns
    -------
    dict
        ``detected`` (an alarm in the window), ``detection_ms`` (first alarm
        minus onset [ms], None if none), ``isolated`` (that first alarm names
        ``target``), ``action`` (its reaction), ``alarm`` (``KIND:TARGET`` of
        it), ``false_alarms`` (alarms before the onset).
    """
    eps = 1e-9
    before = [a for a in alarms if a["t_s"] < onset_s - eps]
    inside = [a for a in alarms if onset_s - eps <= a["t_s"] < end_s + grace_s]
    first = inside[0] if inside else None
    return {
        "detected": first is not None,
        "detection_ms": None if first is None else round((first["t_s"] - onset_s) * 1e3, 3),
        "isolated": bool(first is not None and first["target"] == target),
        "action": None if first is None else first["action"],
        "alarm": None if first is None else f"{first['kind']}:{first['target']}",
        "false_alarms": len(before),
    }
