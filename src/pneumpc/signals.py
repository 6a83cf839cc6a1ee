"""Signals between a controller and a rig: measurement, outputs, plausibility (SPEC 3, 13).

A neutral module (it imports only :mod:`pneumpc.errors` and :mod:`pneumpc.modes`)
so controllers, the control loop, the plant simulators and the rig I/O share
one definition without loading each other:

* :class:`Measurement` -- what the controller reads at one sample;
* :class:`Outputs` -- the six switched outputs of a rig (SPEC 13 coil map:
  CV1, CV2, EV1, EV2, pump A, pump B); :func:`outputs_for_mode` maps a
  mode (SPEC 1.1) and the VC pump switch to them, :meth:`Outputs.mode`
  maps them back;
* :func:`check_measurement` -- the plausibility check behind the M1
  fallback of every controller (DVMPC, and the baselines reuse it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pneumpc.modes import MODE_VALVES, N_MODES

__all__ = ["Measurement", "Outputs", "OUTPUTS_OFF", "outputs_for_mode", "check_measurement",
           "P_RANGE_PA", "Y_MARGIN_M", "N_LIMIT_RPM", "OUTPUT_NAMES"]

#: plausible absolute pressure of any sensor [Pa] (outside: the sample falls back to M1)
P_RANGE_PA: tuple[float, float] = (1e3, 2e6)
#: a position reading may lie this far beyond the hard stops (sensor offset) [m]
Y_MARGIN_M: float = 0.01
#: plausible |motor speed| [RPM]
N_LIMIT_RPM: float = 2e4
#: names of the six outputs, in coil order (SPEC 13: coils 0..5)
OUTPUT_NAMES: tuple[str, ...] = ("CV1", "CV2", "EV1", "EV2", "pump_A", "pump_B")


@dataclass(frozen=True, slots=True)
class Measurement:
    """What the controller reads at one sample (SPEC 3).

    Attributes
    ----------
    t : float
        Sample time [s].
    y : float
        Carriage position, encoder-quantised [m].
    pa, pb : float
        Chamber pressures after the 5 Hz RC filters [Pa, absolute].
    pt : float
        Tank pressure [Pa, absolute]; NaN for DPC (no tank).
    n_a, n_b : float
        Motor speeds of pumps A and B [RPM].
    """

    t: float
    y: float
    pa: float
    pb: float
    pt: float
    n_a: float
    n_b: float


@dataclass(frozen=True, slots=True)
class Outputs:
    """The six switched outputs of a rig (True = energised), SPEC 13 coil order.

    Attributes
    ----------
    cv1, cv2, ev1, ev2 : bool
        Charge valves CV1, CV2 and exhaust valves EV1, EV2 open.
    pump_a, pump_b : bool
        Pump A on (VC: the tank pump); pump B on (DPC only; VC has none).
    """

    cv1: bool = False
    cv2: bool = False
    ev1: bool = False
    ev2: bool = False
    pump_a: bool = False
    pump_b: bool = False

    def as_tuple(self) -> tuple[bool, bool, bool, bool, bool, bool]:
        """The six outputs in coil order (coils 0..5)."""
        return (self.cv1, self.cv2, self.ev1, self.ev2, self.pump_a, self.pump_b)

    @classmethod
    def from_bits(cls, bits: "list[bool] | tuple[bool, ...]") -> "Outputs":
        """Outputs from six values in coil order."""
        b = [bool(v) for v in list(bits)[:6]]
        if len(b) != 6:
            raise ValueError(f"need 6 output bits (coils 0..5), got {len(b)}")
        return cls(*b)

    def mode(self) -> int | None:
        """The mode 1..5 these valves form (SPEC 1.1), or None if no mode has them."""
        v = (self.cv1, self.cv2, self.ev1, self.ev2)
        for m in range(N_MODES):
            if tuple(bool(x) for x in MODE_VALVES[m]) == v:
                return m + 1
        return None

    @property
    def off(self) -> bool:
        """True if every output is off (the safe state)."""
        return not any(self.as_tuple())


#: every valve closed, every pump off: the safe state a valve terminal falls back to
OUTPUTS_OFF = Outputs()


def outputs_for_mode(circuit: str, mode: int, pump_on: bool = False) -> Outputs:
    """The six outputs of ``mode`` (1..5) on ``circuit`` (SPEC 1.1).

    DPC: pump A runs with CV1 (M2), pump B with CV2 (M3); ``pump_on`` is
    ignored. VC: the valves follow the mode and the tank pump (coil 4) is
    the supervisor's switch ``pump_on``; pump B is always off.
    """
    mi = int(mode) - 1
    if not 0 <= mi < N_MODES:
        raise ValueError(f"mode = {mode!r} must be 1..5")
    cv1, cv2, ev1, ev2 = (bool(x) for x in MODE_VALVES[mi])
    if circuit == "DPC":
        return Outputs(cv1, cv2, ev1, ev2, mi == 1, mi == 2)
    return Outputs(cv1, cv2, ev1, ev2, bool(pump_on), False)


def check_measurement(meas: object, *, y_min: float, y_max: float, has_tank: bool) -> str:
    """Why ``meas`` is implausible, or "" if it is fine (SPEC 5: M1 on bad measurements).

    Parameters
    ----------
    meas : Measurement or any object with ``y, pa, pb, pt, n_a, n_b``
        The reading.
    y_min, y_max : float
        Hard stops [m]; a reading up to :data:`Y_MARGIN_M` beyond them is accepted.
    has_tank : bool
        VC: ``pt`` is checked too.

    Returns
    -------
    str
        "" if every field is a finite number inside its plausible range,
        else a sentence naming the field and its value.
    """
    missing = [f for f in ("y", "pa", "pb", "pt", "n_a", "n_b") if not hasattr(meas, f)]
    if missing:
        return (f"bad measurement: {type(meas).__name__} {meas!r:.40} has no "
                f"{', '.join(missing)}")
    checks = [("y", meas.y, y_min - Y_MARGIN_M, y_max + Y_MARGIN_M),  # type: ignore[attr-defined]
              ("pa", meas.pa, *P_RANGE_PA), ("pb", meas.pb, *P_RANGE_PA),  # type: ignore[attr-defined]
              ("n_a", meas.n_a, -N_LIMIT_RPM, N_LIMIT_RPM),  # type: ignore[attr-defined]
              ("n_b", meas.n_b, -N_LIMIT_RPM, N_LIMIT_RPM)]  # type: ignore[attr-defined]
    if has_tank:
        checks.append(("pt", meas.pt, *P_RANGE_PA))  # type: ignore[attr-defined]
    for name, value, lo, hi in checks:
        try:
            v = float(value)
        except (TypeError, ValueError):
            return f"bad measurement: {name}={value!r} is not a number"
        if not math.isfinite(v):
            return f"bad measurement: {name}={v} is not finite"
        if not lo <= v <= hi:
            return f"bad measurement: {name}={v:g} outside the plausible range [{lo:g}, {hi:g}]"
    return ""
