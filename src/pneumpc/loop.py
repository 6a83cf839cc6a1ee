"""The one sample step of a controller on a rig (SPEC 5, 6.1, 13; DESIGN 1).

:class:`ControlLoop` holds everything that happens between reading the
sensors at ``t_k`` and commanding the outputs, and nothing else: no I/O, no
plant truth, no logging, no clock. Three drivers use it:

* :func:`pneumpc.closedloop.simulate_closed_loop` -- the simulated plant in
  virtual time (results bit-identical to the loop it replaced);
* :func:`pneumpc.rig.runner.run_on_rig` -- absolute 10 ms deadlines behind
  the I/O boundary of :mod:`pneumpc.rig.io`;
* :mod:`pneumpc.gym` -- the Gymnasium environments.

It is a small state machine::

    idle --start()--> precharge (VC only) --tank at target--> track --n_steps--> done

* **precharge** (VC, SPEC 1): M1 with the tank pump on until the *measured*
  tank pressure reaches ``tank.precharge_Pa``; the controller is shown each
  command (``observe``) so its memory of the applied inputs matches the
  rig's delay line when tracking starts (D-C2).
* **track**: the VC supervisor sets the pump switch from the measured tank
  pressure (hysteresis), the controller chooses a mode from the window of
  precomputed setpoints ``yd(t_k + j Ts)``, ``j = 0..window_length-1``.

The :class:`Controller` protocol below is all the loop asks of a
controller; DVMPC3P/DVMPC3V satisfy it and so do the baselines (SMC, PID).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Protocol, Sequence, runtime_checkable

import numpy as np

from pneumpc.control.supervisor import TankSupervisor
from pneumpc.diagnosis import FaultDetector
from pneumpc.errors import PneumpcConfigError, PneumpcInputError, SimulationError
from pneumpc.models import static_friction
from pneumpc.signals import OUTPUTS_OFF, Measurement, Outputs, outputs_for_mode

__all__ = ["Controller", "ControlLoop", "Command", "StuckSensorDetector", "setpoint_windows",
           "PHASES", "n_samples", "HoldController"]

#: states of :class:`ControlLoop`
PHASES = ("idle", "precharge", "track", "done")


def n_samples(duration_s: float, Ts: float) -> int:
    """Samples of a record that lasts ``duration_s`` [s] at period ``Ts`` [s]:
    ``round(duration_s / Ts) + 1``, so the sample at the end time is in it (D-E2, D-L1).

    The one counting rule of every driver (the simulated closed loop, the
    rig loop, the Gymnasium episodes, the experiment configurations).

    Raises
    ------
    PneumpcConfigError
        ``duration_s`` not a finite number > 0.
    """
    if isinstance(duration_s, bool) or not isinstance(duration_s, (int, float, np.floating)) \
            or not math.isfinite(duration_s) or duration_s <= 0:
        raise PneumpcConfigError(f"duration_s = {duration_s!r} must be a number of seconds > 0")
    return int(round(float(duration_s) / float(Ts))) + 1


@runtime_checkable
class Controller(Protocol):
    """What :class:`ControlLoop` needs of a controller (keep it stable: SMC and PID plug in).

    Required
    --------
    window_length : int
        Setpoints the controller wants per sample: ``yd(t_k + j Ts)`` for
        ``j = 0..window_length-1`` [m].
    reset() -> None
        Forget the past (at rest, every earlier command M1, pumps off).
    step(meas, setpoint_window, pump_on=False) -> int
        The mode 1..5 to command at ``meas.t``; ``pump_on`` is the VC pump
        switch the supervisor commands at the same sample (ignored by DPC
        controllers). Bad measurements must give M1 (use
        :func:`pneumpc.signals.check_measurement`), never an exception.
    last_solve
        After ``step``: an object with at least ``solve_ms`` [ms] (NaN if
        nothing was solved) and ``fallback`` (str, "" unless M1 was commanded
        because of bad data).

    Optional
    --------
    circuit : str
        "DPC" or "VC"; checked against the plant/rig.
    Ts : float
        Sample period [s]; checked against the plant/rig.
    d : int
        Actuation delay the controller assumes [samples] (the stuck-sensor
        detector uses it; ``timing.delay`` otherwise).
    observe(meas, mode, pump_on) -> None
        Shown each command somebody else chose (the VC pre-charge, a safe
        state commanded by the rig loop), so its memory stays true.
    overruled(mode, pump_on) -> None
        The mode its last ``step`` returned was not applied, ``mode`` was
        (the rig loop's safe state after an overrun, D-R12).
    warmup() -> None
        Compile or load what it needs before the loop (state unchanged).
    """

    @property
    def window_length(self) -> int: ...

    def reset(self) -> None: ...

    def step(self, meas: Any, setpoint_window: Any, pump_on: bool = False) -> int: ...


@dataclass(frozen=True)
class Command:
    """What :meth:`ControlLoop.decide` commands at one sample.

    Attributes
    ----------
    outputs : Outputs
        The six outputs (SPEC 13 coil order).
    mode : int
        Mode 1..5 (SPEC 1.1).
    pump_on : bool
        VC pump switch S_p (False for DPC).
    phase : str
        ``"precharge"`` or ``"track"`` (the phase this command belongs to).
    k : int
        Sample index within the phase (tracking sample ``t_k = k Ts``).
    yd : float
        Setpoint at ``t_k`` [m] (NaN during the pre-charge).
    info : object or None
        The controller's ``last_solve`` (None during the pre-charge or when
        the loop overrode the controller).
    fallback : str
        Why the loop (not the controller) commanded M1: a stuck sensor, the
        fault detector's safe state; "" otherwise. The controller's own
        reasons are in ``info.fallback``.
    tracking_started : bool
        True on the first tracking sample (``phase == "track"`` and ``k == 0``),
        the one test every driver uses for the pre-charge -> tracking switch
        (the tracking clock and energy start there).
    alarms : tuple of Alarm
        Faults the detector (:mod:`pneumpc.diagnosis`) raised at this sample.
    """

    outputs: Outputs
    mode: int
    pump_on: bool
    phase: str
    k: int
    yd: float = math.nan
    info: Any = None
    fallback: str = ""
    tracking_started: bool = False
    alarms: tuple = ()

    @property
    def reason(self) -> str:
        """The loop's or the controller's fallback reason ("" if none)."""
        return self.fallback or str(getattr(self.info, "fallback", "") or "")


def setpoint_windows(setpoint: Callable[[Any], Any] | Sequence[float] | np.ndarray, n_steps: int,
                     window_length: int, Ts: float) -> np.ndarray:
    """The ``(n_steps, window_length)`` table ``yd(k Ts + j Ts)`` [m].

    ``setpoint`` is ``yd(t)`` [m] (vectorised over an array of t [s]) or
    ``yd`` sampled at Ts (the last value holds beyond its end). Row ``k``
    is evaluated exactly as ``yd(k*Ts + arange(W)*Ts)``.

    Raises
    ------
    PneumpcInputError
        Empty or non-finite setpoint array.
    """
    k = np.arange(n_steps, dtype=np.float64)[:, None] * Ts
    t = k + (np.arange(window_length) * Ts)[None, :]
    if callable(setpoint):
        return np.asarray(setpoint(t), dtype=np.float64) * np.ones_like(t)
    arr = np.asarray(setpoint, dtype=np.float64).reshape(-1)
    if arr.size == 0:
        raise PneumpcInputError("setpoint array is empty; give yd sampled at Ts [m]")
    if not np.all(np.isfinite(arr)):
        raise PneumpcInputError("setpoint array has non-finite values")
    idx = np.clip(np.rint(t / Ts).astype(np.int64), 0, arr.size - 1)
    return arr[idx]


class StuckSensorDetector:
    """Detects a sensor whose reading froze while physics says it must move (SPEC 13 faults).

    The M1 fallback of :func:`pneumpc.signals.check_measurement` catches
    non-finite and implausible readings; a *stuck* sensor is finite and
    plausible, so it needs its own rule. A reading is declared stuck while
    it stays bit-identical and:

    * ``pa`` (``pb``): for ``n_pressure`` samples in each of which the mode
      in force (commanded ``d`` samples earlier) charged or exhausted
      chamber A (B) -- an open valve always moves an RC-filtered pressure;
    * ``pt`` (VC): for ``n_pressure`` samples in each of which a charge
      valve or the tank pump was in force;
    * ``y``: for ``n_position`` samples, more than ``stop_margin_m`` away
      from both stops, while the measured pneumatic force
      ``pa A_a - pb A_b`` swept a range wider than ``force_factor`` times
      the largest static friction -- no stiction holds a free carriage
      against that.

    A stuck verdict lasts until the reading changes again.

    Parameters
    ----------
    circuit : str
        "DPC" or "VC".
    params : SystemParams
        Geometry (stops, areas) and friction fits.
    d : int
        Actuation delay [samples].
    n_pressure, n_position : int
        Samples a reading must stay frozen [samples].
    force_factor : float
        Force sweep needed, in units of the largest static friction [-].
    stop_margin_m : float
        Readings this close to a stop are never declared stuck [m].
    """

    def __init__(self, circuit: str, params: Any, d: int, *, n_pressure: int = 10,
                 n_position: int = 30, force_factor: float = 3.0,
                 stop_margin_m: float = 2e-3) -> None:
        g = params.geometry
        self.circuit = circuit
        self.d = int(d)
        self.n_pressure = int(n_pressure)
        self.n_position = int(n_position)
        self.y_lo = g.y_min + stop_margin_m
        self.y_hi = g.y_max - stop_margin_m
        self.A_a, self.A_b = float(g.A_a), float(g.A_b)
        ys = np.linspace(g.y_min, g.y_max, 65)
        self.f_sweep = force_factor * float(np.max(np.abs(static_friction(ys, params.friction))))
        self.reset()

    def reset(self) -> None:
        """Forget the history (at rest, M1 in force)."""
        self._modes: list[tuple[int, bool]] = [(1, False)] * (self.d + 1)
        self._last: dict[str, float] = {}
        self._frozen: dict[str, int] = {}
        self._active: dict[str, int] = {}     # frozen samples with the "must move" condition
        self._force: list[float] = []
        self.stuck: dict[str, str] = {}

    def update(self, meas: Measurement) -> str:
        """Feed the reading at t_k (before the command of t_k); "" or why a sensor is stuck."""
        mode, pump = self._modes[-1 - self.d] if self.d < len(self._modes) else (1, False)
        charges_a = mode in (2, 4)
        charges_b = mode in (3, 5)
        tank = mode in (2, 3) or pump
        for name, cond in (("pa", charges_a), ("pb", charges_b),
                           ("pt", tank if self.circuit == "VC" else False), ("y", True)):
            v = float(getattr(meas, name, math.nan))
            if not math.isfinite(v):
                self._frozen[name] = 0
                self._active[name] = 0
                self.stuck.pop(name, None)
                continue
            if self._last.get(name) == v:
                self._frozen[name] = self._frozen.get(name, 0) + 1
                self._active[name] = self._active.get(name, 0) + 1 if cond else 0
            else:
                self._frozen[name] = 0
                self._active[name] = 0
                self.stuck.pop(name, None)
            self._last[name] = v
        try:
            f = float(meas.pa) * self.A_a - float(meas.pb) * self.A_b
        except (TypeError, ValueError, AttributeError):
            f = math.nan
        if self._frozen.get("y", 0) == 0:
            self._force = []
        if math.isfinite(f):
            self._force.append(f)
            if len(self._force) > self.n_position + 1:
                self._force.pop(0)
        for name in ("pa", "pb", "pt"):
            if name not in self.stuck and self._active.get(name, 0) >= self.n_pressure:
                self.stuck[name] = (f"stuck sensor: {name} frozen at {self._last[name]:.6g} Pa for "
                                    f"{self._frozen[name] + 1} samples while the valves in force "
                                    f"moved it")
        y = self._last.get("y", math.nan)
        if ("y" not in self.stuck and self._frozen.get("y", 0) >= self.n_position
                and self.y_lo < y < self.y_hi and len(self._force) > 1
                and max(self._force) - min(self._force) > self.f_sweep):
            self.stuck["y"] = (f"stuck sensor: y frozen at {y * 1e3:.4f} mm for "
                               f"{self._frozen['y'] + 1} samples while the pneumatic force swept "
                               f"{max(self._force) - min(self._force):.0f} N")
        return next(iter(self.stuck.values()), "")

    def commanded(self, mode: int, pump_on: bool) -> None:
        """Record the command of t_k (call after :meth:`update`)."""
        self._modes.append((int(mode), bool(pump_on)))
        if len(self._modes) > self.d + 2:
            self._modes.pop(0)

    def overruled(self, mode: int, pump_on: bool) -> None:
        """The command last recorded was not applied; ``mode``, ``pump_on`` were."""
        self._modes[-1] = (int(mode), bool(pump_on))


class HoldController:
    """A controller that commands one fixed mode (M1 unless told), for drivers that choose
    the mode themselves: the Gymnasium agent sets :attr:`next_mode` before each sample,
    a replay only needs the loop's pre-charge (:class:`Controller` protocol).

    Parameters
    ----------
    circuit : str
        "DPC" or "VC".
    Ts : float
        Sample period [s].
    """

    window_length = 1

    def __init__(self, circuit: str, Ts: float) -> None:
        self.circuit = circuit
        self.Ts = float(Ts)
        self.next_mode = 1
        self.last_solve = None

    def reset(self) -> None:
        """Back to M1."""
        self.next_mode = 1

    def step(self, meas: Any, setpoint_window: Any, pump_on: bool = False) -> int:
        """The mode set in :attr:`next_mode`."""
        return self.next_mode


class ControlLoop:
    """A controller, the VC supervisor and a precomputed setpoint, one sample at a time.

    Parameters
    ----------
    controller : Controller
        DVMPC3P/DVMPC3V or a baseline (see :class:`Controller`).
    setpoint : callable or array_like
        ``yd(t)`` [m], t [s] from the start of tracking, or ``yd`` sampled at Ts.
    n_steps : int
        Tracking samples.
    Ts : float
        Sample period [s].
    circuit : str
        "DPC" or "VC".
    supervisor : TankSupervisor, optional
        VC pre-charge thresholds and hysteresis. When None and the circuit
        is VC: the one default, ``TankSupervisor(tank)``. Unused for DPC.
    detector : StuckSensorDetector, optional
        If given, a stuck sensor makes the loop command M1 (and show it to
        the controller with ``observe``) with the reason in
        :attr:`Command.fallback`. The rig loop uses one; the simulated closed
        loop does not (its sensors cannot stick).
    diagnosis : FaultDetector, optional
        The fault detector of SPEC 20 (:mod:`pneumpc.diagnosis`), fed every
        tracking sample's reading and command. Its reactions act here: a
        degraded sensor is replaced by the model's estimate before the
        controller sees the reading; after a ``safe`` reaction every output
        is off for the rest of the run (recorded, reason in ``fallback``).
        Its alarms are in :attr:`Command.alarms`.
    tank : pneumpc.params.TankThresholds, optional
        Thresholds of the default supervisor [Pa] (the rig's, e.g.
        ``plant.params.tank``; the default parameters' when None).

    Raises
    ------
    PneumpcConfigError
        Bad ``n_steps`` or circuit.
    """

    def __init__(self, controller: Controller, setpoint: Any, *, n_steps: int, Ts: float,
                 circuit: str, supervisor: Any = None,
                 detector: StuckSensorDetector | None = None, tank: Any = None,
                 diagnosis: FaultDetector | None = None) -> None:
        if circuit not in ("DPC", "VC"):
            raise PneumpcConfigError(f"circuit = {circuit!r} must be 'DPC' or 'VC'")
        if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
            raise PneumpcConfigError(f"n_steps = {n_steps!r} must be an integer >= 1")
        self.controller = controller
        self.circuit = circuit
        self.Ts = float(Ts)
        self.n_steps = int(n_steps)
        self.is_vc = circuit == "VC"
        if self.is_vc and supervisor is None:
            supervisor = TankSupervisor() if tank is None else TankSupervisor(tank)
        self.supervisor = supervisor if self.is_vc else None
        self.window_length = int(controller.window_length)
        self.windows = setpoint_windows(setpoint, self.n_steps, self.window_length, self.Ts)
        self.detector = detector
        self.diagnosis = diagnosis
        self._observe = getattr(controller, "observe", None)
        self.phase = "idle"
        self.k = 0
        self.precharge_steps = 0
        self._limit = 0
        self._last = ""          # what the last decide() commanded: "precharge", "track" or ""

    # ------------------------------------------------------------------ API
    def warmup(self) -> None:
        """Let the controller compile/load its solver (its state is unchanged)."""
        if hasattr(self.controller, "warmup"):
            self.controller.warmup()

    def start(self) -> None:
        """Reset the controller and enter the pre-charge (VC) or tracking (DPC)."""
        self.controller.reset()
        if self.detector is not None:
            self.detector.reset()
        if self.diagnosis is not None:
            self.diagnosis.reset()
        self.k = 0
        self.precharge_steps = 0
        self._last = ""
        if self.is_vc:
            sup = self.supervisor
            self._limit = int(round(sup.max_precharge_s / self.Ts))
            self.phase = "precharge"
        else:
            self.phase = "track"

    @property
    def done(self) -> bool:
        """True once ``n_steps`` tracking samples were decided."""
        return self.phase == "done"

    @property
    def precharge_time_s(self) -> float:
        """Pre-charge duration so far [s] (whole samples, rounded to 1 ns)."""
        return round(self.precharge_steps * self.Ts, 9)

    def precharge_step(self, meas: Measurement) -> Command | None:
        """The pre-charge command for ``meas`` (M1, pump on), or None once there is none.

        The one pre-charge rule (SPEC 1, DESIGN 1): while the *measured* tank
        pressure is below ``tank.precharge_Pa`` the loop commands M1 with the
        pump on and shows it to the controller (``observe``, D-C2); at the
        target it switches the pump off, enters tracking and returns None.
        None also outside the pre-charge phase (DPC, or tracking already).

        Raises
        ------
        SimulationError
            The target was not reached within ``supervisor.max_precharge_s``.
        """
        if self.phase != "precharge":
            return None
        sup = self.supervisor
        if sup.charged(meas.pt):
            sup.pump_on = False
            sup.reset(False)
            self.phase = "track"
            return None
        if self.precharge_steps >= self._limit:
            raise SimulationError(
                f"tank pre-charge did not reach {sup.tank.precharge_Pa / 1e3:g} kPa within "
                f"{sup.max_precharge_s:g} s (last measured {meas.pt / 1e3:.1f} kPa); check "
                f"the pump parameters or raise max_precharge_s",
                last_good_state=meas,
            )
        if self._observe is not None:
            self._observe(meas, 1, True)
        if self.detector is not None:
            self.detector.update(meas)
            self.detector.commanded(1, True)
        k = self.precharge_steps
        self.precharge_steps += 1
        return Command(outputs_for_mode("VC", 1, True), 1, True, "precharge", k)

    def run_precharge(self, meas: Measurement,
                      step: Callable[[int, bool], Measurement]) -> Measurement:
        """Drive the whole pre-charge in virtual time; the measurement tracking starts from.

        ``step(mode, pump_on)`` applies a command for one period and returns
        the next measurement (``plant.step``). A no-op for DPC. The simulated
        closed loop, the Gymnasium reset and the twin replay use it; the rig
        loop calls :meth:`decide` per deadline instead (same rule).
        """
        cmd = self.precharge_step(meas)
        while cmd is not None:
            meas = step(cmd.mode, cmd.pump_on)
            cmd = self.precharge_step(meas)
        return meas

    def decide(self, meas: Measurement) -> Command:
        """The command for the sample whose sensors read ``meas``.

        Raises
        ------
        SimulationError
            The VC pre-charge did not reach its target within
            ``supervisor.max_precharge_s``.
        PneumpcInputError
            Called before :meth:`start` or after the last tracking sample.
        """
        pre = self.precharge_step(meas)
        if pre is not None:
            self._last = "precharge"
            return pre
        self._last = ""
        if self.phase != "track":
            raise PneumpcInputError(
                f"ControlLoop.decide called in phase {self.phase!r}; call start() first "
                f"(and no more than n_steps = {self.n_steps} tracking samples)")
        k = self.k
        diag = self.diagnosis
        alarms: tuple = ()
        if diag is not None:
            # SPEC 20: residuals of this reading, then the reactions (degrade: the model's
            # estimate replaces a failed sensor before anyone else reads it)
            alarms = tuple(diag.update(meas, t_s=round(k * self.Ts, 9)))
            meas = diag.substitute(meas)
        pump_on = bool(self.supervisor.update(meas.pt)) if self.is_vc else False
        window = self.windows[k]
        reason = self.detector.update(meas) if self.detector is not None else ""
        safe = diag is not None and diag.safe
        if safe:
            pump_on = False
            last = next((a for a in reversed(diag.alarms) if a.action == "safe"), None)
            reason = "safe state: " + (f"{last.kind}:{last.target} detected" if last else "fault")
        if reason:
            if self._observe is not None:
                self._observe(meas, 1, pump_on)
            mode, info = 1, None
        else:
            mode = int(self.controller.step(meas, window, pump_on=pump_on))
            info = getattr(self.controller, "last_solve", None)
        if self.detector is not None:
            self.detector.commanded(mode, pump_on)
        if diag is not None:
            diag.commanded(mode, pump_on)
        self.k = k + 1
        if self.k >= self.n_steps:
            self.phase = "done"
        self._last = "track"
        outputs = OUTPUTS_OFF if safe else outputs_for_mode(self.circuit, mode, pump_on)
        return Command(outputs, mode, pump_on, "track", k, float(window[0]), info, reason, k == 0,
                       alarms)

    def overruled(self, mode: int = 1, pump_on: bool = False) -> None:
        """The command of the last :meth:`decide` was not applied; ``mode`` and ``pump_on``
        were (an overrun: the rig loop discards a late decision and puts every output off,
        SPEC 13). The controller (``overruled``, if it has it), the stuck-sensor detector and
        the fault detector then hold the applied command in their memory of what was
        commanded, so their delay compensation and their residuals over the next ``d``
        samples are those of what the rig did. Nothing to do after a :meth:`safe_command`."""
        last, self._last = self._last, ""
        if not last:
            return
        f = getattr(self.controller, "overruled", None)
        if f is not None:
            f(mode, pump_on)
        if self.detector is not None:
            self.detector.overruled(mode, pump_on)
        if last == "track" and self.diagnosis is not None:
            self.diagnosis.overruled(mode, pump_on)

    def safe_command(self, meas: Measurement | None, why: str) -> Command:
        """M1 with every output off for this sample, decided by the rig (not the controller).

        Used by the rig loop on an overrun or an I/O error (SPEC 13). The
        sample counts as one tracking sample (the clock does not stop); the
        controller is shown the command (``observe``) when ``meas`` is given.
        """
        k = self.k
        phase = self.phase
        self._last = ""
        if phase == "track":
            if self._observe is not None and meas is not None:
                self._observe(meas, 1, False)
            if self.detector is not None:
                self.detector.commanded(1, False)
            if self.diagnosis is not None:
                self.diagnosis.skip()         # no reading judged this sample
            yd = float(self.windows[k][0])
            self.k = k + 1
            if self.k >= self.n_steps:
                self.phase = "done"
        else:
            yd = math.nan
            if phase == "precharge":
                self.precharge_steps += 1
                k = self.precharge_steps - 1
        return Command(OUTPUTS_OFF, 1, False, phase, k, yd, None, why,
                       phase == "track" and k == 0)
