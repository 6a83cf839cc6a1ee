"""Pump flow and power surfaces (SPEC 8, SPEC 2.6).

Procedure, from a PRBS test of the pump filling a tank of known volume:

1. zero-phase low-pass of the tank pressure: Butterworth order 10 at
   5 Hz as second-order sections (:func:`scipy.signal.butter` with
   ``output='sos'``, :func:`scipy.signal.sosfiltfilt`);
2. numerical derivative (:func:`numpy.gradient`) and the fixed-volume
   relation ``mdot = V / (kappa R T) dP/dt`` (``kappa`` = ``Gas.n_tank``, the
   index the tank model uses, by default);
3. drop negative flows (leaks, noise);
4. normalise ``n* = (n - n_min)/(n_max - n_min)``, ``P* = (P - P_min)/(P_max - P_min)``
   with ``n_min = 0`` and (unless given) the data's maximum speed and the
   filtered pressure's range; scale the flow as SPEC 2.6, ``m* = mdot * 100 / (P_max - P_min)``;
   nothing is clipped to the bounds (speeds below ``n_min`` count as ``n_min``, D-F1);
5. average ``n*``, ``P*`` and ``m*`` in a 10 x 10 grid of bins spanning the
   data (``[0, 1] x [0, 1]`` with the default bounds);
6. least squares (:func:`scipy.linalg.lstsq`) of the 9-term polynomial of
   SPEC 2.6 with the constraint "zero at zero speed": the three terms
   without ``n`` (1, P, P^2) are fixed at exactly 0 and only the six
   n-containing terms are fitted;
7. power: the same on the measured electrical power, normalised
   ``p* = (p - p_min)/(p_max - p_min)`` with ``p_min = 0 W`` (so the
   constraint means zero power at zero speed) and the data's maximum power;
8. validation: 10-step-ahead tank pressure prediction from every 10th
   sample, MEANAE and MAXAE against the filtered measured pressure, on a
   separate validation record when one is given (``validation_data``),
   otherwise on the training record (in-sample; the result says which).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.linalg import lstsq
from scipy.signal import butter, sosfiltfilt
from scipy.stats import binned_statistic_2d

from pneumpc.errors import PneumpcInputError
from pneumpc.ident._data import as_frame, check_kappa, check_volume, columns, sample_period
from pneumpc.models.pump import pump_mass_flow, pump_power
from pneumpc.models.tank import tank_dpdt_plant
from pneumpc.params import DEFAULT_PARAMS, Gas, PumpParams

__all__ = ["PUMP_COLUMNS", "PumpFit", "fit_pump", "poly9_terms", "N_TERMS"]

PUMP_COLUMNS = ("time_s", "speed_rpm", "p_tank_Pa", "power_W")
#: index of the terms containing n in the order 1, n, n^2, P, P^2, nP, n^2P, nP^2, n^2P^2
N_TERMS = (1, 2, 5, 6, 7, 8)
FILTER_ORDER = 10
FILTER_HZ = 5.0
N_BINS = 10
PRED_STEPS = 10
MIN_BINS = 8


def poly9_terms(n: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Design matrix of the SPEC 2.6 polynomial, columns 1, n, n^2, P, P^2, nP, n^2P, nP^2, n^2P^2."""
    n = np.asarray(n, dtype=float)
    P = np.asarray(P, dtype=float)
    return np.column_stack([np.ones_like(n), n, n * n, P, P * P, n * P, n * n * P,
                            n * P * P, n * n * P * P])


def _constrained_lstsq(n: np.ndarray, P: np.ndarray, y: np.ndarray) -> np.ndarray:
    X = poly9_terms(n, P)[:, N_TERMS]
    theta, *_ = lstsq(X, y)
    c = np.zeros(9)
    c[list(N_TERMS)] = theta  # terms without n stay exactly 0: zero at zero speed
    return c


@dataclass(frozen=True)
class PumpFit:
    """Result of the pump surface identification (SPEC 8).

    Attributes
    ----------
    params : PumpParams
        Flow and power polynomials with their normalisation bounds (the
        ARX is the one passed in, not identified here).
    meanae_kPa, maxae_kPa : float
        Mean and maximum absolute 10-step-ahead pressure prediction error [kPa],
        on the validation record, or in-sample on the training record when
        none was given (``prediction_in_sample``).
    prediction_in_sample : bool
        True when MEANAE/MAXAE come from the record the surfaces were fitted on.
    n_outside_bounds : int
        Samples whose normalised speed or pressure lies outside [0, 1]
        (fitted all the same; given bounds narrower than the data).
    flow_rmse_kg_s, power_rmse_W : float
        RMS misfit of the surfaces at the bin averages [kg/s], [W].
    bins_flow, bins_power : DataFrame
        Bin averages (columns ``n_star, P_star, value, count``).
    """

    params: PumpParams
    meanae_kPa: float
    maxae_kPa: float
    flow_rmse_kg_s: float
    power_rmse_W: float
    bins_flow: Any = field(repr=False)
    bins_power: Any = field(repr=False)
    n_dropped_negative: int = 0
    n_outside_bounds: int = 0
    prediction_in_sample: bool = True

    def to_dict(self) -> dict[str, Any]:
        """JSON form (SPEC 2.6 term order; bounds as [min, max])."""
        p = self.params
        return {
            "flow_coeffs": list(p.flow_coeffs),
            "power_coeffs": list(p.power_coeffs),
            "speed_bounds_rpm": [p.n_min, p.n_max],
            "pressure_bounds_Pa": [p.P_min, p.P_max],
            "power_bounds_W": [p.p_min, p.p_max],
            "meanae_kPa": self.meanae_kPa,
            "maxae_kPa": self.maxae_kPa,
            "prediction_record": ("training record (in-sample)" if self.prediction_in_sample
                                  else "validation record"),
            "flow_rmse_kg_s": self.flow_rmse_kg_s,
            "power_rmse_W": self.power_rmse_W,
            "negative_flow_samples_dropped": self.n_dropped_negative,
            "samples_outside_bounds": self.n_outside_bounds,
            "term_order": ["1", "n", "n^2", "P", "P^2", "nP", "n^2P", "nP^2", "n^2P^2"],
        }

    def to_params_dict(self, pump: str = "A") -> dict[str, Any]:
        """The ``[pumps.<pump>]`` section of SystemParams (without the ARX)."""
        p = self.params
        return {"pumps": {pump: {
            "flow_coeffs": list(p.flow_coeffs), "power_coeffs": list(p.power_coeffs),
            "n_min": p.n_min, "n_max": p.n_max, "P_min": p.P_min, "P_max": p.P_max,
            "p_min": p.p_min, "p_max": p.p_max}}}

    def plot(self, ax: Any = None) -> Any:
        """Fitted flow and power surfaces (contours) with the binned points."""
        import matplotlib.pyplot as plt

        if ax is None:
            fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), constrained_layout=True,
                                     subplot_kw={"projection": "3d"})
        else:
            axes = np.atleast_1d(ax)
            fig = axes[0].figure
        p = self.params
        ng, Pg = np.meshgrid(np.linspace(0, 1, 25), np.linspace(0, 1, 25))
        n_rpm = p.n_min + ng * (p.n_max - p.n_min)
        P_pa = p.P_min + Pg * (p.P_max - p.P_min)
        surfaces = (
            (pump_mass_flow(n_rpm, P_pa, p) * 1e3, self.bins_flow, "mass flow [g/s]",
             (p.P_max - p.P_min) / 100.0 * 1e3, 0.0),
            (pump_power(n_rpm, P_pa, p), self.bins_power, "power [W]", p.p_max - p.p_min, p.p_min),
        )
        for a, (Z, bins, label, scale, off) in zip(axes, surfaces):
            a.plot_surface(n_rpm, P_pa / 1e3, Z, alpha=0.45, cmap="viridis")
            a.scatter(p.n_min + bins["n_star"] * (p.n_max - p.n_min),
                      (p.P_min + bins["P_star"] * (p.P_max - p.P_min)) / 1e3,
                      bins["value"] * scale + off, color="r", s=12, label="bin averages")
            a.set_xlabel("speed [RPM]")
            a.set_ylabel("pressure [kPa abs]")
            a.set_zlabel(label)
            a.legend(fontsize=8)
        fig.suptitle(f"pump surfaces; 10-step pressure prediction "
                     f"({'in-sample' if self.prediction_in_sample else 'validation record'}) "
                     f"MEANAE {self.meanae_kPa:.3f} kPa, MAXAE {self.maxae_kPa:.3f} kPa")
        return fig


def _bin(n_s: np.ndarray, P_s: np.ndarray, v: np.ndarray, n_edges: np.ndarray,
         P_edges: np.ndarray) -> dict[str, np.ndarray]:
    out = {}
    bins = [n_edges, P_edges]
    for name, z in (("n_star", n_s), ("P_star", P_s), ("value", v)):
        out[name] = binned_statistic_2d(n_s, P_s, z, "mean", bins=bins).statistic.ravel()
    out["count"] = binned_statistic_2d(n_s, P_s, v, "count", bins=bins).statistic.ravel()
    keep = out["count"] > 0
    return {k: v[keep] for k, v in out.items()}


def _filtered(p: np.ndarray, ts: float, procedure: str) -> np.ndarray:
    """Zero-phase Butterworth low-pass of the tank pressure, order 10 at 5 Hz (SPEC 8) [Pa]."""
    fs = 1.0 / ts
    if fs <= 2.5 * FILTER_HZ:
        raise PneumpcInputError(
            f"{procedure} data: the sample rate {fs:g} Hz is too low for the {FILTER_HZ:g} Hz filter; "
            "sample at >= 20 Hz (100 Hz nominal)")
    sos = butter(FILTER_ORDER, FILTER_HZ, fs=fs, output="sos")
    padlen = 3 * (2 * sos.shape[0] + 1)
    if p.size <= max(padlen, 20 * N_BINS):
        raise PneumpcInputError(
            f"too few samples for the {procedure}: {p.size}, need more than {max(padlen, 20 * N_BINS)} "
            f"(SPEC 6.4 records ~80 s at 100 Hz)")
    if np.any(p <= 0):
        raise PneumpcInputError(
            f"{procedure} data: p_tank_Pa must be absolute and > 0 Pa (gauge pressure or kPa given?)")
    return sosfiltfilt(sos, p)


def _read_record(data: Any, procedure: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time [s], speed [RPM] and filtered tank pressure [Pa] of a pump test record."""
    cols = columns(as_frame(data), PUMP_COLUMNS, procedure)
    t = cols["time_s"]
    ts = sample_period(t, procedure)
    return t, cols["speed_rpm"], _filtered(cols["p_tank_Pa"], ts, procedure)


def _ten_step_errors(speed: np.ndarray, p_f: np.ndarray, ts: float, params: PumpParams, kap: float,
                     g: Gas, volume: float) -> np.ndarray:
    """|error| of the 10-step-ahead tank pressure prediction from every 10th sample [Pa] (SPEC 8)."""
    starts = np.arange(0, speed.size - PRED_STEPS, PRED_STEPS)
    sub = 10
    h = ts / sub
    pk = p_f[starts].copy()
    for j in range(PRED_STEPS):
        for s in range(sub):
            frac = (s + 0.5) / sub
            nk = speed[starts + j] + frac * (speed[starts + j + 1] - speed[starts + j])
            pk = pk + h * tank_dpdt_plant(pump_mass_flow(nk, pk, params), kap, g.R, g.T, volume, 0.0)
    return np.abs(pk - p_f[starts + PRED_STEPS])


def fit_pump(
    data: Any,
    *,
    tank_volume: float = 2.0e-3,
    pump: str = "A",
    gas: Gas | None = None,
    kappa: float | None = None,
    base: PumpParams | None = None,
    n_max: float | None = None,
    pressure_bounds: tuple[float, float] | None = None,
    power_max: float | None = None,
    validation_data: Any = None,
) -> PumpFit:
    """Identify the pump flow and power surfaces from a PRBS tank-filling test (SPEC 8).

    Parameters
    ----------
    data : path, DataFrame or mapping
        Columns ``time_s`` [s], ``speed_rpm`` [RPM], ``p_tank_Pa`` [Pa abs],
        ``power_W`` [W]; uniform sampling.
    tank_volume : float
        Volume the pump fills, tank plus tubes [m^3].
    pump : {"A", "B"}
        Which pump's other parameters (ARX, setpoint, stall) to carry over.
    gas : Gas, optional
        Gas constants (R, T, n_tank); SPEC 2.1 defaults.
    kappa : float, optional
        Index of the fixed-volume relation, in [1, ``gas.K``] (1 isothermal,
        1.4 adiabatic for air) [-]; ``gas.n_tank`` by default.
    base : PumpParams, optional
        Parameters carried into the result unchanged (ARX, setpoint, stall).
    n_max, pressure_bounds, power_max : optional
        Normalisation bounds to use instead of the data's range: speed
        upper bound [RPM], (P_min, P_max) [Pa], power upper bound [W]
        (e.g. to share pump A's bounds with pump B, decision D-F12).
        ``n_min`` and ``p_min`` are always 0 (the zero-speed constraint).
        Samples outside the bounds are fitted where they are (not clipped;
        the model extrapolates the polynomial, D-F9), so the fitted surface
        in physical units does not depend on the bounds chosen (D-I2).
    validation_data : path, DataFrame or mapping, optional
        A second pump test record (same columns) on which the 10-step-ahead
        prediction errors are computed. Without it they are computed on
        the training record itself (in-sample; ``prediction_in_sample``).

    Returns
    -------
    PumpFit
    """
    frame = as_frame(data)
    cols = columns(frame, PUMP_COLUMNS, "pump")
    t = cols["time_s"]
    ts = sample_period(t, "pump")
    g = gas if gas is not None else DEFAULT_PARAMS.gas
    kap = g.n_tank if kappa is None else check_kappa(kappa, g.K)
    tank_volume = check_volume(tank_volume, "tank")
    bp = base if base is not None else DEFAULT_PARAMS.pumps.by_name(pump)
    speed, p, power = cols["speed_rpm"], cols["p_tank_Pa"], cols["power_W"]
    p_f = _filtered(p, ts, "pump fit")
    mdot = np.gradient(p_f, ts) * tank_volume / (kap * g.R * g.T)  # fixed-volume relation (SPEC 8)
    keep = mdot >= 0.0  # negative flows are leaks / noise (SPEC 8)
    n_neg = int((~keep).sum())

    n_min = 0.0
    n_max = float(np.max(speed)) if n_max is None else float(n_max)
    if pressure_bounds is None:
        P_min, P_max = float(np.min(p_f)), float(np.max(p_f))
    else:
        P_min, P_max = (float(v) for v in pressure_bounds)
        if not 0 < P_min < P_max:
            raise PneumpcInputError(f"pressure bounds must satisfy 0 < min < max [Pa], got {pressure_bounds!r}")
    if np.max(speed) <= 0:
        raise PneumpcInputError("speed_rpm never rises above 0 RPM; the pump must run during the test")
    if not n_max > 0:
        raise PneumpcInputError(f"n_max must be > 0 RPM, got {n_max!r}")
    span = float(np.ptp(p_f))  # the data's span, whatever the bounds (the fit does not depend on them)
    if span < 20e3:
        raise PneumpcInputError(
            f"the tank pressure spans only {span / 1e3:.1f} kPa; the surfaces need a "
            "test that fills the tank over the working range (e.g. 100 to 450 kPa)")
    w_min = 0.0
    w_max = float(np.max(power)) if power_max is None else float(power_max)
    if np.max(power) <= 0:
        raise PneumpcInputError("power_W is never positive; record current x voltage of the motor")
    if not w_max > 0:
        raise PneumpcInputError(f"power_max must be > 0 W, got {power_max!r}")
    # No clipping to [0, 1]: the model extrapolates the polynomial outside the bounds
    # (D-F9), so the fit sees every sample where it is (D-I2). Only speeds below n_min
    # count as n_min, as the model treats them (zero flow, p_min; D-F1).
    n_s = (np.maximum(speed, n_min) - n_min) / (n_max - n_min)
    P_s = (p_f - P_min) / (P_max - P_min)
    m_s = mdot * 100.0 / (P_max - P_min)  # SPEC 2.6 scaling of the flow polynomial
    # the 10 x 10 bins span the data (0 to the top speed, the filtered pressure's range),
    # whatever the bounds: with bounds equal to the data's range that is [0, 1] x [0, 1]
    n_edges = np.linspace(0.0, float(np.max(n_s)), N_BINS + 1)
    P_edges = np.linspace(float(np.min(P_s)), float(np.max(P_s)), N_BINS + 1)
    n_out = int(np.count_nonzero((n_s > 1.0) | (P_s < 0.0) | (P_s > 1.0)))

    bf = _bin(n_s[keep], P_s[keep], m_s[keep], n_edges, P_edges)
    bw = _bin(n_s, P_s, (power - w_min) / (w_max - w_min), n_edges, P_edges)
    if bf["value"].size < MIN_BINS:
        raise PneumpcInputError(
            f"the data populate only {bf['value'].size} of the {N_BINS}x{N_BINS} speed/pressure bins; "
            f"at least {MIN_BINS} are needed: use a PRBS setpoint over the whole pressure range")
    flow_c = _constrained_lstsq(bf["n_star"], bf["P_star"], bf["value"])
    power_c = _constrained_lstsq(bw["n_star"], bw["P_star"], bw["value"])
    params = PumpParams(
        arx=bp.arx, flow_coeffs=tuple(float(v) for v in flow_c),
        power_coeffs=tuple(float(v) for v in power_c),
        n_min=n_min, n_max=n_max, P_min=P_min, P_max=P_max, p_min=w_min, p_max=w_max,
        speed_setpoint_rpm=bp.speed_setpoint_rpm, stall_pressure=bp.stall_pressure,
    )
    resid_f = (poly9_terms(bf["n_star"], bf["P_star"]) @ flow_c - bf["value"]) * (P_max - P_min) / 100.0
    resid_w = (poly9_terms(bw["n_star"], bw["P_star"]) @ power_c - bw["value"]) * (w_max - w_min)

    # 10-step-ahead pressure prediction (SPEC 8) from every 10th sample: on the
    # validation record if one is given, else on the training record (in-sample)
    if validation_data is None:
        err = _ten_step_errors(speed, p_f, ts, params, kap, g, tank_volume)
    else:
        vt, v_speed, v_pf = _read_record(validation_data, "pump validation")
        err = _ten_step_errors(v_speed, v_pf, sample_period(vt, "pump validation"), params, kap, g,
                               tank_volume)
    return PumpFit(
        params=params, meanae_kPa=float(err.mean() / 1e3), maxae_kPa=float(err.max() / 1e3),
        flow_rmse_kg_s=float(np.sqrt(np.mean(resid_f ** 2))),
        power_rmse_W=float(np.sqrt(np.mean(resid_w ** 2))),
        bins_flow=bf, bins_power=bw, n_dropped_negative=n_neg, n_outside_bounds=n_out,
        prediction_in_sample=validation_data is None,
    )
