"""Fault specifications: ``KIND:TARGET:START_S[:DURATION_S[:VALUE]]`` (SPEC 13).

Faults are injected where hardware would produce them: sensor faults on the
reading the rig publishes, valve and pump faults on the actuators behind the
coils, the leak on the twin's rod seal, communication faults in the link.
Times are counted from the controller's first output write of the session
(the start of the loop) [s]; ``DURATION_S`` defaults to the rest of the run
(``inf``); ``VALUE`` is in SI units of the target (see :data:`KINDS`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from pneumpc.errors import PneumpcInputError

__all__ = ["Fault", "parse_fault", "parse_faults", "KINDS", "SENSORS", "targets_for",
           "apply_sensor_faults", "observable_from"]

SENSORS = ("y", "pa", "pb", "pt", "n_a", "n_b")
VALVES = ("CV1", "CV2", "EV1", "EV2")
PUMPS = ("A", "B")

#: kind -> (allowed targets, what VALUE means, default VALUE per target or a number)
KINDS: dict[str, tuple[tuple[str, ...], str]] = {
    "stuck": (SENSORS, "unused: the reading holds its value at START_S"),
    "spike": (SENSORS, "offset added to the reading while active [m, Pa, RPM]"),
    "dropout": (SENSORS, "unused: the reading is missing (NaN)"),
    "drift": (SENSORS, "rate of a growing offset [m/s, Pa/s, RPM/s]"),
    "noise": (SENSORS, "standard deviation of added Gaussian noise [m, Pa, RPM]"),
    "stuck-open": (VALVES, "unused: the valve stays open whatever its coil"),
    "stuck-closed": (VALVES, "unused: the valve stays closed whatever its coil"),
    "leak": (("rod",), "factor on the rod-seal leak conductance [-]"),
    "pump-fail": (PUMPS, "unused: the motor does not run whatever its switch"),
    "comms-delay": (("link",), "extra latency of every reply [ms]"),
    "comms-loss": (("link",), "unused: requests get no reply"),
}

_DEFAULT_VALUE = {
    ("spike", "y"): 5e-3, ("spike", "pa"): 1e5, ("spike", "pb"): 1e5, ("spike", "pt"): 1e5,
    ("spike", "n_a"): 2000.0, ("spike", "n_b"): 2000.0,
    ("drift", "y"): 2e-3, ("drift", "pa"): 2e4, ("drift", "pb"): 2e4, ("drift", "pt"): 2e4,
    ("drift", "n_a"): 500.0, ("drift", "n_b"): 500.0,
    ("noise", "y"): 2e-4, ("noise", "pa"): 5e3, ("noise", "pb"): 5e3, ("noise", "pt"): 5e3,
    ("noise", "n_a"): 100.0, ("noise", "n_b"): 100.0,
    ("leak", "rod"): 20.0, ("comms-delay", "link"): 30.0,
}


def targets_for(circuit: str) -> dict[str, tuple[str, ...]]:
    """Targets of each kind that exist on ``circuit`` (VC has no pump B, no n_b; DPC no tank)."""
    out = {}
    for kind, (targets, _) in KINDS.items():
        t = targets
        if circuit == "DPC":
            t = tuple(x for x in t if x != "pt")
        else:
            t = tuple(x for x in t if x not in ("n_b", "B"))
        out[kind] = t
    return out


@dataclass(frozen=True)
class Fault:
    """One fault.

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    target : str
        Sensor, valve, pump, ``rod`` or ``link``.
    start_s : float
        Onset after the controller's first write [s].
    duration_s : float
        How long it lasts [s] (``inf``: to the end).
    value : float
        Magnitude in the target's SI unit (see :data:`KINDS`); NaN if unused.
    """

    kind: str
    target: str
    start_s: float
    duration_s: float = math.inf
    value: float = math.nan

    def active(self, t: float) -> bool:
        """True while the fault acts at time ``t`` [s] after the first write."""
        return self.start_s <= t < self.start_s + self.duration_s

    @property
    def spec(self) -> str:
        """The fault written back in the ``--fault`` grammar."""
        parts = [self.kind, self.target, f"{self.start_s:g}"]
        if math.isfinite(self.duration_s) or math.isfinite(self.value):
            parts.append(f"{self.duration_s:g}")
        if math.isfinite(self.value):
            parts.append(f"{self.value:g}")
        return ":".join(parts)


def _num(text: str, what: str, spec: str, *, allow_inf: bool = False) -> float:
    try:
        v = float(text)
    except ValueError:
        raise PneumpcInputError(
            f"fault {spec!r}: {what} = {text!r} is not a number; the form is "
            f"KIND:TARGET:START_S[:DURATION_S[:VALUE]], e.g. stuck:y:2.0:1.5") from None
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise PneumpcInputError(f"fault {spec!r}: {what} = {text!r} must be finite")
    return v


def parse_fault(spec: str, circuit: str) -> Fault:
    """Parse one ``--fault`` value for ``circuit`` ("DPC" or "VC").

    Raises
    ------
    PneumpcInputError
        Malformed spec, unknown kind, a target that does not exist on the
        circuit, negative times or a bad value -- naming it and the choices.
    """
    parts = str(spec).strip().split(":")
    if not 3 <= len(parts) <= 5 or any(p == "" for p in parts):
        raise PneumpcInputError(
            f"fault {spec!r} is malformed: the form is KIND:TARGET:START_S[:DURATION_S[:VALUE]] "
            f"(e.g. stuck:y:2.0:1.5, leak:rod:1:3:20, comms-loss:link:4:0.5)")
    kind, target = parts[0].strip().lower(), parts[1].strip()
    if kind not in KINDS:
        raise PneumpcInputError(
            f"fault {spec!r}: unknown kind {kind!r}; kinds: {', '.join(KINDS)}")
    allowed = targets_for(circuit)[kind]
    canon = {t.lower(): t for t in allowed}
    if target.lower() not in canon:
        raise PneumpcInputError(
            f"fault {spec!r}: target {target!r} does not exist for {kind} on the {circuit} "
            f"circuit; targets: {', '.join(allowed)}")
    target = canon[target.lower()]
    start = _num(parts[2], "START_S", spec)
    dur = _num(parts[3], "DURATION_S", spec, allow_inf=True) if len(parts) > 3 else math.inf
    if start < 0 or dur <= 0:
        raise PneumpcInputError(
            f"fault {spec!r}: START_S must be >= 0 and DURATION_S > 0 [s]")
    if len(parts) > 4:
        value = _num(parts[4], "VALUE", spec)
    else:
        value = _DEFAULT_VALUE.get((kind, target), math.nan)
    if kind in ("noise", "comms-delay", "leak") and not value >= 0:
        raise PneumpcInputError(f"fault {spec!r}: VALUE = {value:g} must be >= 0 for {kind}")
    if kind == "comms-delay" and value > 5000:
        raise PneumpcInputError(f"fault {spec!r}: comms-delay VALUE = {value:g} ms is over 5000 ms")
    return Fault(kind, target, start, dur, value)


def parse_faults(specs: "list[str] | tuple[str, ...]", circuit: str) -> tuple[Fault, ...]:
    """Parse every ``--fault`` value (see :func:`parse_fault`)."""
    return tuple(parse_fault(s, circuit) for s in specs)


def apply_sensor_faults(meas: Any, t: float, faults: "tuple[Fault, ...]", held: dict,
                        rng: Any) -> Any:
    """``meas`` with the sensor faults acting at ``t`` [s after the first write].

    ``held`` keeps the value a ``stuck`` sensor froze at (per fault); ``rng``
    draws the ``noise``.
    """
    from pneumpc.signals import Measurement

    vals = {"y": meas.y, "pa": meas.pa, "pb": meas.pb, "pt": meas.pt,
            "n_a": meas.n_a, "n_b": meas.n_b}
    changed = False
    for f in faults:
        if f.target not in vals:
            continue
        if not (math.isfinite(t) and f.active(t)):
            held.pop(f.spec, None)
            continue
        changed = True
        v = vals[f.target]
        if f.kind == "stuck":
            vals[f.target] = held.setdefault(f.spec, v)
        elif f.kind == "spike":
            vals[f.target] = v + f.value
        elif f.kind == "dropout":
            vals[f.target] = math.nan
        elif f.kind == "drift":
            vals[f.target] = v + f.value * (t - f.start_s)
        elif f.kind == "noise":
            vals[f.target] = v + f.value * float(rng.standard_normal())
    if not changed:
        return meas
    return Measurement(meas.t, vals["y"], vals["pa"], vals["pb"], vals["pt"],
                       vals["n_a"], vals["n_b"])


#: the mode that asks each valve to open (SPEC 1.1)
_OPEN_MODE = {"CV1": 2, "CV2": 3, "EV1": 4, "EV2": 5}
#: carriage travel from which a frozen position reading contradicts the model [m]
MOVED_M = 1e-4
#: a chamber this far above atmosphere vents through an exhaust valve stuck open [Pa]
VENT_PA = 5000.0
#: a DPC pump still turns this long after its valve closes (motor spin-down, SPEC 2.6) [s]
SPIN_DOWN_S = 0.2


def observable_from(fault: Fault, circuit: str, t_s: np.ndarray, mode: np.ndarray,
                    pump_on: np.ndarray, y_true_m: np.ndarray, onset_s: float,
                    end_s: float, pa_Pa: np.ndarray | None = None, pb_Pa: np.ndarray | None = None,
                    p_atm_Pa: float = 101325.0) -> float | None:
    """When, inside its window, a fault can first show in any residual (issue 19, D-DG5).

    A charge or exhaust valve stuck closed shows when it is asked to open, a failed pump when it
    is asked to run (DPC: pump A with M2, B with M3; VC: the pump switch), a frozen position
    reading when the carriage moves (by :data:`MOVED_M`), a DPC charge valve stuck open while its
    pump still turns after the valve was to close (within :data:`SPIN_DOWN_S`), an exhaust valve
    stuck open while its chamber is above atmosphere by :data:`VENT_PA` (given the pressures); a
    VC charge valve stuck open, a leak and the other sensor faults act at once. This is the time from which the detector's delay can fairly be
    counted; SPEC 20's 300 ms still counts from the onset (``detection_ms``).

    Parameters
    ----------
    fault : Fault
        The injected fault (``comms-*`` faults are not judged here: None).
    circuit : {"DPC", "VC"}
    t_s, mode, pump_on, y_true_m : numpy.ndarray
        The run's tracking clock [s], commanded modes 1..5, VC pump switch, true position [m].
    pa_Pa, pb_Pa : numpy.ndarray, optional
        Chamber pressure readings [Pa] (without them an exhaust valve stuck open counts at once).
    p_atm_Pa : float
        Atmospheric pressure [Pa].
    onset_s, end_s : float
        The fault's window on that clock [s].

    Returns
    -------
    float or None
        Seconds after ``onset_s`` of the first sample at which the fault can show; None if it
        cannot at any sample of the window (latent throughout).
    """
    if fault.kind.startswith("comms"):
        return None
    t = np.asarray(t_s, dtype=float)
    win = (t >= onset_s - 1e-9) & (t < end_s)
    if fault.kind == "stuck-closed":
        use = np.asarray(mode) == _OPEN_MODE[fault.target]
    elif fault.kind == "pump-fail":
        if circuit == "DPC":
            use = np.asarray(mode) == (2 if fault.target == "A" else 3)
        else:
            use = np.asarray(pump_on).astype(bool)
    elif fault.kind == "stuck-open" and circuit == "DPC" and fault.target in ("CV1", "CV2"):
        # DPC's charge valve opens onto its own pump: stuck open it passes air only while the
        # pump still turns after the valve was to close (spin-down, SPEC 2.6)
        m = np.asarray(mode)
        opened = (m == _OPEN_MODE[fault.target]).astype(float)
        k = max(int(round(SPIN_DOWN_S / max(float(t[1] - t[0]), 1e-9))), 1) if t.size > 1 else 1
        recent = np.convolve(opened, np.ones(k), mode="full")[:t.size] - opened > 0
        use = (m != _OPEN_MODE[fault.target]) & recent
    elif fault.kind == "stuck-open" and fault.target in ("EV1", "EV2") and (
            (pa_Pa if fault.target == "EV1" else pb_Pa) is not None):
        p = np.asarray(pa_Pa if fault.target == "EV1" else pb_Pa, dtype=float)
        use = p > p_atm_Pa + VENT_PA
    elif fault.kind == "stuck" and fault.target == "y":
        y = np.asarray(y_true_m, dtype=float)
        i0 = np.flatnonzero(win)
        if not i0.size:
            return None
        use = np.abs(y - y[i0[0]]) > MOVED_M
    else:
        use = np.ones(t.size, dtype=bool)
    hit = np.flatnonzero(win & use)
    return None if not hit.size else float(max(t[hit[0]] - onset_s, 0.0))
