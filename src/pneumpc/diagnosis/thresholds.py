"""Decision-test thresholds set from fault-free runs (SPEC 20).

The numbers live in ``thresholds.json`` beside this module, one block per
circuit, written by :func:`calibrate` (``pneumpc rig calibrate-detector``,
docs/diagnosis.md) -- never by hand. A block holds, per residual channel
(:data:`pneumpc.diagnosis.residuals.CHANNELS`):

``scale``
    the 99th percentile of ``|r|`` over the fault-free samples [the
    channel's unit]: residuals are normalised ``z = r / scale``;
``h``
    the CUSUM threshold: ``margin`` x the largest CUSUM statistic any
    fault-free run reached (at least ``h_min``) [-];
``spike``
    the single-sample threshold on ``|z|``: ``margin`` x the largest fault-free
    ``|z|`` (at least ``spike_min``) [-];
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
from typing import Any, Iterable, Mapping

import numpy as np

from pneumpc.diagnosis.residuals import CHANNELS, replay_residuals
from pneumpc.errors import PneumpcConfigError

__all__ = ["Thresholds", "load_thresholds", "calibrate", "THRESHOLDS_FILE", "NU", "MARGIN"]

THRESHOLDS_FILE = "thresholds.json"
#: CUSUM drift: only |z| above this accumulates [-] (z = 1 is the fault-free 99th percentile)
NU = 1.0
#: safety factor of every threshold over the largest fault-free statistic [-]
MARGIN = 1.5
H_MIN = 4.0
SPIKE_MIN = 8.0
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


def _runs(z: np.ndarray) -> int:
    """Longest run of bit-identical consecutive finite values (1 = no repeat)."""
    best = cur = 1 if z.size else 0
    for i in range(1, z.size):
        if z[i] == z[i - 1] and math.isfinite(z[i]):
            cur += 1
            best = max(best, cur)
        else:
            cur = 1
    return best


def calibrate(circuit: str, series: Iterable[Mapping[str, np.ndarray]], *, params: Any,
              d: int | None = None, source: str = "", margin: float = MARGIN, nu: float = NU,
              h_min: float = H_MIN, spike_min: float = SPIKE_MIN,
              flat_extra: int = FLAT_EXTRA) -> Thresholds:
    """Thresholds from fault-free time series (columns of ``pneumpc run``: ``y_m``, ``pa_Pa``,
    ``pb_Pa``, ``pt_Pa``, ``n_a_rpm``, ``n_b_rpm``, ``mode``, ``pump_on``).

    Two passes: the residuals of every run give each channel's ``scale``;
    then the CUSUM statistics of the normalised residuals (drift ``nu``) give
    ``h`` and ``spike``, each ``margin`` times the largest one seen.

    Parameters
    ----------
    circuit : str
        "DPC" or "VC".
    series : iterable of mappings
        Fault-free runs (their tracking samples).
    params : SystemParams
        The controller's model (as the detector on the rig will use).
    d : int, optional
        Actuation delay [samples] (``params.timing.delay``).
    source : str
        Recorded with the numbers (what was run).
    """
    series = list(series)
    res = [replay_residuals(circuit, s, params=params, d=d) for s in series]
    if not res:
        raise PneumpcConfigError("calibrate: no fault-free run given")
    allr = np.concatenate(res, axis=0)
    n = int(allr.shape[0])
    scale, h, spike, flat = {}, {}, {}, {}
    for i, c in enumerate(CHANNELS):
        col = np.abs(allr[:, i])
        col = col[np.isfinite(col)]
        scale[c] = float(np.percentile(col, 99)) if col.size else math.nan
        if not (scale[c] > 0):
            scale[c] = 1.0 if col.size == 0 else float(max(np.max(col), 1e-12))
    for i, c in enumerate(CHANNELS):
        gmax, zmax = 0.0, 0.0
        for r in res:
            z = r[:, i] / scale[c]
            gp = gm = 0.0
            for v in z:
                if not math.isfinite(v):
                    gp = gm = 0.0
                    continue
                gp = max(0.0, gp + v - nu)
                gm = max(0.0, gm - v - nu)
                gmax = max(gmax, gp, gm)
                zmax = max(zmax, abs(v))
        h[c] = float(max(h_min, margin * gmax))
        spike[c] = float(max(spike_min, margin * zmax))
    cols = {"pa": "pa_Pa", "pb": "pb_Pa", "pt": "pt_Pa", "n_a": "n_a_rpm", "n_b": "n_b_rpm"}
    for c in CHANNELS:
        if c == "y" or (circuit == "DPC" and c == "pt") or (circuit == "VC" and c == "n_b"):
            flat[c] = None
            continue
        longest = max(_runs(np.asarray(s[cols[c]], float)) for s in series)
        # a sensor without noise repeats itself at rest: no flat-line test then
        flat[c] = int(max(longest + flat_extra, FLAT_MIN)) if longest <= 5 else None
    Ts = float(params.timing.Ts)
    hours = n * Ts / 3600.0
    return Thresholds(circuit=circuit, scale=scale, h=h, spike=spike, flat=flat, nu=nu,
                      samples=n, runs=len(res), false_alarm_bound_per_hour=3.0 / hours,
                      source=source)
