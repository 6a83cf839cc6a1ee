"""Setting the decision-test thresholds from fault-free runs (SPEC 20; D-DG2).

:func:`calibrate` takes fault-free time series and returns the
:class:`~pneumpc.diagnosis.thresholds.Thresholds` of the detector (see that
module for what each number is); ``pneumpc rig calibrate-detector`` runs the
fault-free experiments and writes them.
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Mapping

import numpy as np

from pneumpc.diagnosis.detector import FaultDetector
from pneumpc.diagnosis.residuals import CHANNELS, _meas_rows, replay_residuals
from pneumpc.diagnosis.thresholds import (
    FLAT_EXTRA, FLAT_MIN, H_MIN, MARGIN, NU, SPIKE_MIN, Thresholds,
)
from pneumpc.errors import PneumpcConfigError
from pneumpc.signals import Measurement

__all__ = ["calibrate"]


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


def _feed(det: Any, series: Mapping[str, np.ndarray]) -> None:
    """Feed a recorded run to a detector, sample by sample as the loop does."""
    y, pa, pb, pt, na, nb, mode, pump = _meas_rows(series)
    for k in range(y.size):
        det.update(Measurement(k * det.Ts, y[k], pa[k], pb[k], pt[k], na[k], nb[k]))
        det.commanded(int(mode[k]), bool(pump[k]))


def calibrate(circuit: str, series: Iterable[Mapping[str, np.ndarray]], *, params: Any,
              d: int | None = None, source: str = "", margin: float = MARGIN, nu: float = NU,
              h_min: float = H_MIN, spike_min: float = SPIKE_MIN,
              flat_extra: int = FLAT_EXTRA) -> Thresholds:
    """Thresholds from fault-free time series (columns of ``pneumpc run``: ``y_m``, ``pa_Pa``,
    ``pb_Pa``, ``pt_Pa``, ``n_a_rpm``, ``n_b_rpm``, ``mode``, ``pump_on``).

    Two passes: the residuals of every run give each channel's ``scale`` and,
    normalised, ``spike`` (``margin`` x the largest ``min(|z_k|, 2 |z_k+1|)``
    over consecutive residuals of opposite signs); then the runs are
    fed to the detector itself with ``h = inf`` and ``h`` is ``margin`` x the
    largest CUSUM statistic it built (drift ``nu``).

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
        # the spike rule's statistic: consecutive residuals of opposite signs, min(|first|,
        # 2 |answer|) (0 where the signs agree or one is missing): the rule fires on a jump
        # beyond `spike` answered beyond `spike / 2`
        pmax = 0.0
        for r in res:
            z = r[:, i] / scale[c]
            if z.size < 2:
                continue
            a, b = z[:-1], z[1:]
            pair = np.where(np.isfinite(a) & np.isfinite(b) & (a * b < 0.0),
                            np.minimum(np.abs(a), 2.0 * np.abs(b)), 0.0)
            pmax = max(pmax, float(np.max(pair)))
        spike[c] = float(max(spike_min, margin * pmax))
    # the CUSUM statistics as the detector itself builds them (its spike rule and the muting of
    # the pressures after a position jump change the sequence it sums): replayed with h = inf
    probe = Thresholds(circuit=circuit, scale=scale, h={c: math.inf for c in CHANNELS},
                       spike=spike, flat={c: None for c in CHANNELS}, nu=nu)
    gmax = dict.fromkeys(CHANNELS, 0.0)
    for sr in series:
        det = FaultDetector(circuit, params, probe, d=d)
        _feed(det, sr)
        for c in CHANNELS:
            gmax[c] = max(gmax[c], det.g_max[c])
    for c in CHANNELS:
        h[c] = float(max(h_min, margin * gmax[c]))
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
