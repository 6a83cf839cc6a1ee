"""Compiled model rates for the residual generator (SPEC 20, from the prediction model of SPEC 5.2).

One call per sample evaluates the controller's own model -- the same
``_pressure_step`` of :mod:`pneumpc.control.predict_nb` the DVMPC solvers
use -- at the measured state for every mode (and, VC, both pump switches),
so the residual generator can compare the measured change with the change
the model expects for each command that may be in force.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pneumpc.control.layout import MODE_TABLE, X_PA, X_PB, X_PT, X_SIZE
from pneumpc.control.predict_nb import _pressure_step, acceleration_at_nb

__all__ = ["model_rates", "model_acceleration"]


@njit(cache=True)
def model_rates(pa, pb, pt, y, v, na, nb, circuit, mp, tab, out):  # pragma: no cover - compiled
    """``out[m, s, c]``: dP/dt [Pa/s] of chamber A (c=0), B (1), tank (2) in mode ``m``
    (0..4 = M1..M5) with the VC pump switch ``s`` (0/1), at the given state (SPEC 2.2-2.4)."""
    buf = np.empty(X_SIZE)
    for m in range(5):
        for s in range(2):
            _pressure_step(pa, pb, pt, y, v, float(s), na, nb, m, circuit, mp, tab, 1.0, buf)
            out[m, s, 0] = buf[X_PA] - pa
            out[m, s, 1] = buf[X_PB] - pb
            out[m, s, 2] = buf[X_PT] - pt


@njit(cache=True)
def model_acceleration(pa, pb, y, v, mp):  # pragma: no cover - compiled
    """Acceleration [m/s^2] of the prediction model at a state (SPEC 2.2, 2.7)."""
    return acceleration_at_nb(pa, pb, y, v, mp)


TABLE = MODE_TABLE
