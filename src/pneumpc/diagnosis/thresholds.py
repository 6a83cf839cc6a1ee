"""Decision-test thresholds set from fault-free runs (SPEC 20).

The numbers live in ``thresholds.json`` beside this module, one block per
circuit, written by :func:`pneumpc.diagnosis.calibration.calibrate` (``pneumpc rig calibrate-detector``,
docs/diagnosis.md) -- never by hand. A block holds, per residual channel
(:data:`pneumpc.diagnosis.residuals.CHANNELS`):

``scale``
    the 99th percentile of ``|r|`` over the fault-free samples [the
    channel's unit]: residuals are normalised ``z = r / scale``;
``h``
    the CUSUM threshold: ``margin`` x the largest CUSUM statistic any
    fault-free run reached (at least ``h_min``) [-];
``spike``
    the spike test's threshold: a jump beyond it answered at the next sample
    by one of the other sign beyond half of it; ``margin`` x the largest
    ``min(|z_k|, 2 |z_k+1|)`` of such pairs in the fault-free runs (at least
    ``spike_min`` = 3) [-];
``flat``
    the longest run of bit-identical readings seen, plus ``flat_extra``,
    at least ``FLAT_MIN`` = 6 [samples] (pressures and motor speeds only: a noisy sensor never
    repeats itself for long; ``null`` = no flat-line test on that channel);

and the design figures: ``samples`` (fault-free samples calibrated on),
``runs``, the drift ``nu`` of the CUSUM, and ``false_alarm_bound_per_hour``
-- the rule-of-three 95 % upper bound on the rate of alarms, ``3 /
hours``, since no calibration sample raised one (docs/diagnosis.md).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from pneumpc.diagnosis.residuals import CHANNELS
from pneumpc.errors import PneumpcConfigError

__all__ = ["Thresholds", "load_thresholds", "THRESHOLDS_FILE", "NU", "MARGIN", "H_MIN", "SPIKE_MIN",
           "FLAT_EXTRA", "FLAT_MIN"]

THRESHOLDS_FILE = "thresholds.json"
#: CUSUM drift: only |z| above this accumulates [-] (z = 1 is the fault-free 99th percentile)
NU = 1.0
#: safety factor of every threshold over the largest fault-free statistic [-]
MARGIN = 1.5
H_MIN = 4.0
SPIKE_MIN = 3.0
FLAT_EXTRA = 2
#: the flat-line limit is never below this [samples]: a Modbus reading quantised to 1 Pa repeats
#: by chance (~0.3 % per sample at 100 Pa noise), and a reading may be read twice in one period
FLAT_MIN = 6


@dataclass(frozen=True)
class Thresholds:
    """One circuit's decision-test numbers (see the module docstring).

    Attributes
    ----------
    circuit : str
        "DPC" or "VC".
    scale, h, spike : dict of str to float
        Per channel: normaliser [channel unit], CUSUM threshold [-],
        single-sample threshold [-].
    flat : dict of str to int or None
        Per channel: flat-line limit [samples] (None: no flat-line test).
    nu : float
        CUSUM drift [-].
    samples, runs : int
        Fault-free samples and runs they were calibrated on.
    false_alarm_bound_per_hour : float
        Design false-alarm rate (rule-of-three 95 % bound) [1/h].
    source : str
        What was calibrated on (the command and the plant reading).
    """

    circuit: str
    scale: Mapping[str, float]
    h: Mapping[str, float]
    spike: Mapping[str, float]
    flat: Mapping[str, int | None]
    nu: float = NU
    samples: int = 0
    runs: int = 0
    false_alarm_bound_per_hour: float = math.inf
    source: str = ""
    extra: Mapping[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {"circuit": self.circuit, "scale": dict(self.scale), "h": dict(self.h),
                "spike": dict(self.spike), "flat": dict(self.flat), "nu": self.nu,
                "samples": self.samples, "runs": self.runs,
                "false_alarm_bound_per_hour": self.false_alarm_bound_per_hour,
                "source": self.source, **({"extra": dict(self.extra)} if self.extra else {})}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Thresholds":
        """Inverse of :meth:`to_dict` (unknown keys are an error)."""
        known = {"circuit", "scale", "h", "spike", "flat", "nu", "samples", "runs",
                 "false_alarm_bound_per_hour", "source", "extra"}
        bad = set(d) - known
        if bad:
            raise PneumpcConfigError(f"thresholds: unknown keys {sorted(bad)}; known: {sorted(known)}")
        for k in ("scale", "h", "spike", "flat"):
            miss = [c for c in CHANNELS if c not in d[k]]
            if miss:
                raise PneumpcConfigError(f"thresholds {k!r} lacks channels {miss}")
        return cls(**{k: d[k] for k in d})


def load_thresholds(circuit: str, path: str | Path | None = None) -> Thresholds:
    """The thresholds of ``circuit`` from ``path`` (default: the packaged ``thresholds.json``).

    Raises
    ------
    PneumpcConfigError
        No block for the circuit, or a malformed file (with the command that writes one).
    """
    if path is None:
        text = resources.files("pneumpc.diagnosis").joinpath(THRESHOLDS_FILE).read_text()
        where = f"pneumpc/diagnosis/{THRESHOLDS_FILE}"
    else:
        text = Path(path).read_text()
        where = str(path)
    doc = json.loads(text)
    if circuit not in doc:
        raise PneumpcConfigError(
            f"{where} has no thresholds for {circuit!r}; write them with "
            f"`pneumpc rig calibrate-detector --circuit {circuit}`")
    return Thresholds.from_dict(doc[circuit])
