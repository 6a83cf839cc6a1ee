"""Friction identification: static envelope and dynamic surfaces (SPEC 8, SPEC 2.7).

From position and chamber pressures sampled while the carriage moves and
dwells:

1. pneumatic force ``F_p = Pa A_a - Pb A_b - P_atm A_rod`` (SPEC 2.2) from
   the pressures shifted one sample earlier (sensor lag); steps 1-3 run on
   each run of a stacked table separately (:func:`friction_samples`), so
   no shift, difference or filter reaches from one run into another;
2. acceleration: the second difference of position through a 20 Hz
   first-order low-pass, applied zero-phase (:func:`scipy.signal.sosfiltfilt`)
   so that it adds no lag; the same filter is applied to ``F_p`` so that
   ``F_f = F_p - M yddot`` combines signals of equal bandwidth
   (``filter_force=False`` filters the acceleration only);
3. velocity: the central difference of position; a sample is at rest when
   the position does not change from the sample before to the sample
   after. Samples within ``stop_margin`` of the hard stops are dropped
   (the stop, not friction, holds the carriage there);
4. static set: ``|F_f|`` at rest, merged over both directions; the upper
   envelope is the maximum per position bin (30 bins over [0, 0.12] m);
   the quadratic ``F_s(y) = c0 y^2 + c1 y + c2`` is the tightest one lying
   on or above every envelope point (a linear programme,
   :func:`scipy.optimize.linprog`), so it never underestimates the data;
5. dynamic sets: moving samples, one per direction; 30 x 30 bins over
   y in [0, 0.12] m and |v| in [0, 1.2] m/s; least squares of the bin
   averages on the 6-term quadratic ``(y, v, y^2, y v, v^2, 1)``;
6. validation: the motion is integrated from the measured pressures with
   the fitted friction (Karnopp stick-slip, hard stops) over 0.5 s windows
   starting from the measured state; RMS position error.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from numba import njit
from scipy.linalg import lstsq
from scipy.optimize import linprog
from scipy.signal import butter, sosfiltfilt
from scipy.stats import binned_statistic_2d

from pneumpc.errors import PneumpcInputError
from pneumpc.ident._data import as_frame, columns, sample_period
from pneumpc.ident._mech import mech_step
from pneumpc.models.cylinder import pneumatic_force
from pneumpc.params import DEFAULT_PARAMS, FrictionParams, Gas, Geometry

__all__ = ["FRICTION_COLUMNS", "FrictionFit", "fit_friction", "friction_samples", "dynamic_terms"]

FRICTION_COLUMNS = ("time_s", "y_m", "pa_Pa", "pb_Pa")
#: optional column numbering the runs when several are stacked in one table
RUN_COLUMN = "run"
LOWPASS_HZ = 20.0
Y_RANGE = (0.0, 0.12)
V_RANGE = (0.0, 1.2)
N_BINS = 30
MIN_STATIC_BINS = 5
MIN_DYNAMIC_BINS = 10
VALIDATION_WINDOW_S = 0.5
REST_ATOL_M = 1e-7
#: shortest run of a stacked table [samples]
MIN_RUN_SAMPLES = 20


def dynamic_terms(y: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Design matrix of the dynamic friction fit, columns y, v, y^2, y v, v^2, 1 (SPEC 2.7)."""
    y = np.asarray(y, dtype=float)
    v = np.asarray(v, dtype=float)
    return np.column_stack([y, v, y * y, y * v, v * v, np.ones_like(y)])


@njit(cache=True)
def _integrate_windows(starts, nwin, y0, v0, fp, ts, nsub, M, y_min, y_max, static, pos, neg,
                       out):  # pragma: no cover - compiled
    h = ts / nsub
    for w in range(starts.size):
        s = starts[w]
        y = y0[w]
        v = v0[w]
        stuck = v == 0.0
        out[w, 0] = y
        for j in range(nwin - 1):
            f = fp[s + j]
            for _ in range(nsub):
                y, v, stuck = mech_step(y, v, stuck, f, h, M, y_min, y_max, static, pos, neg)
            out[w, j + 1] = y


@dataclass(frozen=True)
class FrictionFit:
    """Result of the friction identification (SPEC 8).

    Attributes
    ----------
    params : FrictionParams
        Static quadratic and the two dynamic surfaces, ready for
        :func:`pneumpc.models.friction_force`.
    static_rmse_N, dynamic_pos_rmse_N, dynamic_neg_rmse_N : float
        RMS misfit against the envelope points / bin averages [N].
    validation_rmse_mm : float
        RMS position error of the motion integrated from measured
        pressures over 0.5 s windows [mm].
    envelope : dict
        Static envelope points (``y``, ``F``) [m], [N].
    bins_pos, bins_neg : dict
        Dynamic bin averages (``y``, ``v``, ``F``, ``count``).
    """

    params: FrictionParams
    static_rmse_N: float
    dynamic_pos_rmse_N: float
    dynamic_neg_rmse_N: float
    validation_rmse_mm: float
    envelope: dict[str, np.ndarray] = field(repr=False)
    bins_pos: dict[str, np.ndarray] = field(repr=False)
    bins_neg: dict[str, np.ndarray] = field(repr=False)
    n_rest: int = 0
    n_moving: int = 0
    static_samples: dict[str, np.ndarray] = field(default=None, repr=False)  # type: ignore[assignment]

    def to_dict(self) -> dict[str, Any]:
        """JSON form: ``static`` (y^2, y, 1), ``dynamic_pos``/``dynamic_neg`` (y, v, y^2, yv, v^2, 1), RMSEs."""
        p = self.params
        return {
            "static": list(p.static), "dynamic_pos": list(p.dynamic_pos),
            "dynamic_neg": list(p.dynamic_neg),
            "static_rmse_N": self.static_rmse_N,
            "dynamic_pos_rmse_N": self.dynamic_pos_rmse_N,
            "dynamic_neg_rmse_N": self.dynamic_neg_rmse_N,
            "validation_rmse_mm": self.validation_rmse_mm,
            "rest_samples": self.n_rest, "moving_samples": self.n_moving,
            "static_terms": ["y^2", "y", "1"],
            "dynamic_terms": ["y", "v", "y^2", "yv", "v^2", "1"],
        }

    def to_params_dict(self) -> dict[str, Any]:
        """The ``[friction]`` section of SystemParams."""
        p = self.params
        return {"friction": {"static": list(p.static), "dynamic_pos": list(p.dynamic_pos),
                             "dynamic_neg": list(p.dynamic_neg)}}

    def plot(self, ax: Any = None) -> Any:
        """Static envelope with its quadratic; dynamic bin averages against the fitted surfaces."""
        import matplotlib.pyplot as plt

        if ax is None:
            fig, axes = plt.subplots(1, 3, figsize=(14, 4.2), constrained_layout=True)
        else:
            axes = np.atleast_1d(ax)
            fig = axes[0].figure
        p = self.params
        yy = np.linspace(*Y_RANGE, 100)
        a0 = axes[0]
        if self.static_samples is not None:
            a0.plot(self.static_samples["y"] * 1e3, self.static_samples["F"], ".", ms=1.5,
                    color="0.75", label="|F_f| at rest")
        a0.plot(self.envelope["y"] * 1e3, self.envelope["F"], "o", ms=4, label="envelope (bin max)")
        a0.plot(yy * 1e3, np.polyval(p.static, yy), "k-",
                label=f"F_s fit (RMSE {self.static_rmse_N:.2f} N)")
        a0.set_xlabel("position y [mm]")
        a0.set_ylabel("static friction [N]")
        a0.legend(fontsize=8)
        for a, bins, c, name, rmse in ((axes[1], self.bins_pos, p.dynamic_pos, "v > 0", self.dynamic_pos_rmse_N),
                                       (axes[2], self.bins_neg, p.dynamic_neg, "v < 0", self.dynamic_neg_rmse_N)):
            fit = dynamic_terms(bins["y"], bins["v"]) @ np.asarray(c)
            sc = a.scatter(bins["F"], fit, c=np.abs(bins["v"]), s=10, cmap="viridis")
            lim = [min(bins["F"].min(), fit.min()), max(bins["F"].max(), fit.max())]
            a.plot(lim, lim, "k--", lw=0.8)
            a.set_xlabel("bin-average F_f from data [N]")
            a.set_ylabel("fitted F_f [N]")
            a.set_title(f"dynamic friction, {name} (RMSE {rmse:.2f} N)")
            fig.colorbar(sc, ax=a, label="|v| [m/s]")
        fig.suptitle(f"friction fit; motion integrated from measured pressures: "
                     f"RMS position error {self.validation_rmse_mm:.2f} mm over "
                     f"{VALIDATION_WINDOW_S:g} s windows")
        return fig


def _static_envelope(y: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    edges = np.linspace(*Y_RANGE, N_BINS + 1)
    idx = np.digitize(y, edges) - 1
    ys, Fs = [], []
    for b in range(N_BINS):
        m = idx == b
        if m.any():
            j = np.argmax(F[m])
            ys.append(y[m][j])
            Fs.append(F[m][j])
    return np.asarray(ys), np.asarray(Fs)


def _upper_quadratic(y: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Coefficients (y^2, y, 1) of the tightest quadratic on or above every point (LP)."""
    X = np.column_stack([y * y, y, np.ones_like(y)])
    res = linprog(c=X.sum(axis=0), A_ub=-X, b_ub=-F, bounds=[(None, None)] * 3, method="highs")
    if not res.success:  # pragma: no cover - the LP is always feasible and bounded for >= 3 points
        theta, *_ = lstsq(X, F)
        theta[2] += max(0.0, float(np.max(F - X @ theta)))
        return theta
    return res.x


def _dynamic_bins(y: np.ndarray, v: np.ndarray, F: np.ndarray, X: np.ndarray) -> dict[str, np.ndarray]:
    """Averages per (y, |v|) bin of y, v, F and the regressor rows X (30 x 30 bins)."""
    ye = np.linspace(*Y_RANGE, N_BINS + 1)
    ve = np.linspace(*V_RANGE, N_BINS + 1)
    av = np.abs(v)
    out = {}
    for name, z in (("y", y), ("v", v), ("F", F)):
        out[name] = binned_statistic_2d(y, av, z, "mean", bins=[ye, ve]).statistic.ravel()
    out["count"] = binned_statistic_2d(y, av, F, "count", bins=[ye, ve]).statistic.ravel()
    out["X"] = np.column_stack([
        binned_statistic_2d(y, av, X[:, j], "mean", bins=[ye, ve]).statistic.ravel()
        for j in range(X.shape[1])])
    keep = out["count"] > 0
    return {k: val[keep] for k, val in out.items()}


def _run_bounds(frame: Any, t: np.ndarray) -> tuple[np.ndarray, float]:
    """Row ranges of the runs ([bounds[i], bounds[i+1])) and the common sample period [s]."""
    if RUN_COLUMN in frame.columns:
        run = columns(frame, (RUN_COLUMN,), "friction")[RUN_COLUMN]
        cuts = np.flatnonzero(np.diff(run) != 0) + 1
        bounds = np.concatenate([[0], cuts, [t.size]]).astype(np.int64)
        for a, z in zip(bounds[:-1], bounds[1:]):
            if z - a < MIN_RUN_SAMPLES:
                raise PneumpcInputError(
                    f"friction run {run[a]:g} (data rows {a}..{z - 1}) has only {z - a} sample(s); "
                    f"each run needs at least {MIN_RUN_SAMPLES}: merge or drop it")
        periods = [sample_period(t[a:z], f"friction (run {run[a]:g}; rows counted within the run)")
                   for a, z in zip(bounds[:-1], bounds[1:])]
        ts = float(np.median(periods))
        if max(abs(p_ - ts) for p_ in periods) > 0.01 * ts:
            raise PneumpcInputError("all runs must share one sample period; resample them to a common rate")
        return bounds, ts
    return np.array([0, t.size], dtype=np.int64), sample_period(t, "friction")


def _run_estimates(y: np.ndarray, pa: np.ndarray, pb: np.ndarray, ts: float, M: float, geo: Geometry,
                   g: Gas, force_estimate: str, sh: int, tau: float | None) -> dict[str, np.ndarray]:
    """Per-sample estimates of one run: ``fp`` (shifted F_p), ``ff`` (F_f), ``vel``, ``rest``, ``near_rest``.

    Everything here sees only the run's own samples, so stacking runs cannot
    mix them: a value whose stencil (shift, difference, filter) would reach
    past either end of the run is NaN.
    """
    n = y.size
    if tau is not None:
        # undo a first-order sensor filter: p = p_m + tau dp_m/dt (exact for a first-order lag)
        pa = pa + tau * np.gradient(pa, ts)
        pb = pb + tau * np.gradient(pb, ts)
    # pneumatic force from the pressures sh samples later: they describe sample k (sensor lag)
    fp = np.full(n, np.nan)
    fp[: n - sh] = pneumatic_force(pa[sh:], pb[sh:], geo.A_a, geo.A_b, g.P_atm)
    acc = np.full(n, np.nan)
    acc[1:-1] = (y[2:] - 2.0 * y[1:-1] + y[:-2]) / ts**2
    # velocity: five-point central difference (flat gain up to ~15 Hz, unlike the
    # three-point one, which under-reads the fast part of the motion by ~10 %)
    vel = np.full(n, np.nan)
    vel[2:-2] = (-y[4:] + 8.0 * y[3:-1] - 8.0 * y[1:-3] + y[:-4]) / (12.0 * ts)
    if force_estimate == "triangular":
        # the second difference's own kernel; NaN wherever one of its three inputs is NaN
        fp_tri = np.full(n, np.nan)
        fp_tri[1:-1] = fp[:-2] / 6.0 + 2.0 * fp[1:-1] / 3.0 + fp[2:] / 6.0
        ff = fp_tri - M * acc
    else:  # "lowpass" or "spec": 20 Hz first-order low-pass, zero-phase, on the finite part only
        sos = butter(1, LOWPASS_HZ, fs=1.0 / ts, output="sos")
        inner = slice(1, n - 1)
        acc_f = np.full(n, np.nan)
        acc_f[inner] = sosfiltfilt(sos, acc[inner])
        fp_f = fp.copy()
        if force_estimate == "lowpass":
            fin = slice(1, min(n - 1, n - sh))  # fp is finite on [0, n - sh)
            fp_f[:] = np.nan
            fp_f[fin] = sosfiltfilt(sos, fp[fin])
        ff = fp_f - M * acc_f  # F_f = F_p - M yddot (SPEC 8)
    rest = np.zeros(n, dtype=bool)
    rest[1:-1] = (np.abs(y[2:] - y[1:-1]) < REST_ATOL_M) & (np.abs(y[1:-1] - y[:-2]) < REST_ATOL_M)
    # moving samples next to a rest sample straddle stick/slip; leave them out
    near_rest = np.convolve(rest.astype(float), np.ones(5), mode="same") > 0
    # and so do samples next to a reversal (friction flips sign inside the kernel)
    flip = np.zeros(n, dtype=bool)
    sv = np.sign(np.nan_to_num(vel))
    flip[1:] = sv[1:] * sv[:-1] < 0
    near_rest |= np.convolve(flip.astype(float), np.ones(4), mode="same") > 0
    return {"fp": fp, "ff": ff, "vel": vel, "rest": rest, "near_rest": near_rest}


def _estimates(data: Any, mass: float | None, geometry: Geometry | None, gas: Gas | None,
               force_estimate: str, shift_samples: int, pressure_filter_hz: float | None) -> dict[str, Any]:
    """Checked input and per-sample estimates of every run, concatenated."""
    frame = as_frame(data)
    cols = columns(frame, FRICTION_COLUMNS, "friction")
    t = cols["time_s"]
    # several runs in one table: an optional integer column "run"; time is uniform within each
    bounds, ts = _run_bounds(frame, t)
    geo = geometry if geometry is not None else DEFAULT_PARAMS.geometry
    g = gas if gas is not None else DEFAULT_PARAMS.gas
    M = geo.M if mass is None else float(mass)
    if not M > 0:
        raise PneumpcInputError(f"the moving mass must be > 0 kg, got {mass!r}")
    y, pa, pb = cols["y_m"], cols["pa_Pa"], cols["pb_Pa"]
    n = y.size
    if n < 500:
        raise PneumpcInputError(
            f"too few samples for the friction fit: {n}, need at least 500 (SPEC 6.4 uses eight "
            "runs of several seconds at 100 Hz)")
    if np.any(pa <= 0) or np.any(pb <= 0):
        raise PneumpcInputError("pa_Pa and pb_Pa must be absolute and > 0 Pa (gauge pressure or kPa given?)")
    if 1.0 / ts <= 2.0 * LOWPASS_HZ:
        raise PneumpcInputError(
            f"the sample rate {1 / ts:g} Hz is too low for the {LOWPASS_HZ:g} Hz low-pass; sample at 100 Hz")
    if np.ptp(y) < 0.01:
        raise PneumpcInputError(
            f"the carriage moves over only {np.ptp(y) * 1e3:.1f} mm; the friction fit needs motion over the range")
    tau = None
    if pressure_filter_hz is not None:
        if not (np.isfinite(pressure_filter_hz) and pressure_filter_hz > 0):
            raise PneumpcInputError(
                f"pressure_filter_hz must be a finite value > 0 Hz, got {pressure_filter_hz!r}")
        tau = 1.0 / (2.0 * np.pi * pressure_filter_hz)
    try:
        sh = operator.index(shift_samples)
    except TypeError:
        sh = -1
    if not 0 <= sh <= 5:
        raise PneumpcInputError(f"shift_samples must be an integer in 0..5, got {shift_samples!r}")
    if force_estimate not in ("triangular", "lowpass", "spec"):
        raise PneumpcInputError(
            f"force_estimate must be 'triangular', 'lowpass' or 'spec', got {force_estimate!r}")
    parts = [_run_estimates(y[a:z], pa[a:z], pb[a:z], ts, M, geo, g, force_estimate, sh, tau)
             for a, z in zip(bounds[:-1], bounds[1:])]
    est = {k: np.concatenate([p_[k] for p_ in parts]) for k in parts[0]}
    est.update(t=t, y=y, ts=ts, M=M, geo=geo, bounds=bounds, frame=frame)
    return est


def friction_samples(
    data: Any,
    *,
    mass: float | None = None,
    geometry: Geometry | None = None,
    gas: Gas | None = None,
    force_estimate: str = "triangular",
    shift_samples: int = 1,
    pressure_filter_hz: float | None = None,
) -> pd.DataFrame:
    """Per-sample force estimates that :func:`fit_friction` bins (SPEC 8, steps 1-3).

    Parameters are those of :func:`fit_friction`. Each run of a stacked
    table is processed on its own, so a run's rows come out the same
    whether it is fitted alone or stacked with others.

    Returns
    -------
    DataFrame
        One row per sample: ``time_s`` [s], ``y_m`` [m], ``v_m_s`` [m/s]
        (five-point central difference), ``fp_N`` (pneumatic force from
        the shifted pressures) [N], ``ff_N`` (friction estimate
        ``F_p - M yddot``) [N], ``rest`` (position unchanged from the
        sample before to the one after); ``run`` when the input has it.
        NaN where a stencil would reach past either end of a run.
    """
    e = _estimates(data, mass, geometry, gas, force_estimate, shift_samples, pressure_filter_hz)
    out = {"time_s": e["t"], "y_m": e["y"], "v_m_s": e["vel"], "fp_N": e["fp"], "ff_N": e["ff"],
           "rest": e["rest"]}
    if RUN_COLUMN in e["frame"].columns:
        out = {RUN_COLUMN: e["frame"][RUN_COLUMN].to_numpy(), **out}
    return pd.DataFrame(out)


def fit_friction(
    data: Any,
    *,
    mass: float | None = None,
    geometry: Geometry | None = None,
    gas: Gas | None = None,
    force_estimate: str = "triangular",
    stop_margin: float = 1e-3,
    min_bin_count: int = 1,
    shift_samples: int = 1,
    pressure_filter_hz: float | None = None,
) -> FrictionFit:
    """Identify static and dynamic friction from motion records (SPEC 8).

    Parameters
    ----------
    data : path, DataFrame or mapping
        Columns ``time_s`` [s], ``y_m`` [m], ``pa_Pa``, ``pb_Pa`` [Pa abs];
        uniform sampling (100 Hz nominal). Several runs may be stacked in
        one table with an integer column ``run``; time must then be uniform
        within each run, and each run is processed on its own (nothing is
        shifted, differentiated or filtered across runs).
    mass : float, optional
        Moving mass [kg]; ``geometry.M`` by default.
    geometry : Geometry, optional
        Areas, hard stops and mass; SPEC 2.1 defaults.
    gas : Gas, optional
        ``P_atm`` for the rod-side force; SPEC 2.1 default.
    force_estimate : {"triangular", "lowpass", "spec"}
        How ``F_f = F_p - M yddot`` is formed (see the module notes):
        ``"spec"`` low-passes the acceleration only (20 Hz, zero-phase),
        ``"lowpass"`` low-passes force and acceleration alike,
        ``"triangular"`` (default) weights ``F_p`` with the second
        difference's own kernel (1/6, 2/3, 1/6) and needs no filter.
    stop_margin : float
        Samples closer than this to a hard stop are dropped [m].
    min_bin_count : int
        Dynamic bins with fewer samples are left out of the fit.
    shift_samples : int
        Pressures are shifted this many samples earlier (sensor lag; 1 in
        SPEC 8); the last ``shift_samples`` samples of each run then have
        no force estimate.
    pressure_filter_hz : float, optional
        Corner of a first-order (RC) filter in front of the pressure
        sensors [Hz]; when given, the filter is inverted
        (``p = p_m + tau dp_m/dt``) before the shift. The rig's sensors sit
        behind 5 Hz filters (SPEC 3).

    Returns
    -------
    FrictionFit
    """
    e = _estimates(data, mass, geometry, gas, force_estimate, shift_samples, pressure_filter_hz)
    y, fp, ff, vel, rest, near_rest = e["y"], e["fp"], e["ff"], e["vel"], e["rest"], e["near_rest"]
    ts, M, geo, bounds = e["ts"], e["M"], e["geo"], e["bounds"]
    cuts = bounds[1:-1]
    n = y.size
    valid = np.isfinite(ff) & np.isfinite(vel)
    valid &= (y > geo.y_min + stop_margin) & (y < geo.y_max - stop_margin)
    s_mask = valid & rest
    d_mask = valid & ~near_rest
    pos_mask = d_mask & (vel > 0) & (vel <= V_RANGE[1])
    neg_mask = d_mask & (vel < 0) & (vel >= -V_RANGE[1])

    ys_static = y[s_mask]
    Fs_static = np.abs(fp[s_mask])  # at rest yddot = 0; the raw force, not the smoothed one
    env_y, env_F = _static_envelope(ys_static, Fs_static)
    if env_y.size < MIN_STATIC_BINS:
        raise PneumpcInputError(
            f"only {env_y.size} position bin(s) contain samples at rest (need {MIN_STATIC_BINS}); "
            "the static fit needs dwells spread over the travel")
    static = _upper_quadratic(env_y, env_F)
    static_rmse = float(np.sqrt(np.mean((np.polyval(static, env_y) - env_F) ** 2)))

    coeffs = {}
    bins = {}
    rmse = {}
    X_all = dynamic_terms(np.nan_to_num(y), np.nan_to_num(vel))
    for name, m in (("pos", pos_mask), ("neg", neg_mask)):
        b = _dynamic_bins(y[m], vel[m], ff[m], X_all[m])
        if b["F"].size < MIN_DYNAMIC_BINS:
            raise PneumpcInputError(
                f"only {b['F'].size} (y, |v|) bin(s) contain {'positive' if name == 'pos' else 'negative'}"
                f"-velocity samples (need {MIN_DYNAMIC_BINS}); move the carriage both ways at several speeds")
        keep = b["count"] >= min_bin_count
        b = {k: val[keep] for k, val in b.items()}
        if b["F"].size < MIN_DYNAMIC_BINS:
            raise PneumpcInputError(
                f"only {b['F'].size} (y, |v|) bin(s) hold at least {min_bin_count} "
                f"{'positive' if name == 'pos' else 'negative'}-velocity samples (need "
                f"{MIN_DYNAMIC_BINS}); move the carriage both ways at several speeds")
        c, *_ = lstsq(b["X"], b["F"])
        coeffs[name] = c
        bins[name] = b
        rmse[name] = float(np.sqrt(np.mean((b["X"] @ c - b["F"]) ** 2)))
    params = FrictionParams(static=tuple(float(v) for v in static),
                            dynamic_pos=tuple(float(v) for v in coeffs["pos"]),
                            dynamic_neg=tuple(float(v) for v in coeffs["neg"]))

    # validation: integrate the motion from measured pressures over short windows
    nwin = int(round(VALIDATION_WINDOW_S / ts))
    starts = np.arange(2, n - nwin - 2, nwin)
    starts = np.array([s_ for s_ in starts if not np.any((cuts >= s_ - 2) & (cuts <= s_ + nwin + 2))
                       and np.all(np.isfinite(fp[s_:s_ + nwin - 1]))], dtype=np.int64)
    v0 = np.where(rest[starts], 0.0, np.nan_to_num(vel[starts]))
    sim = np.empty((starts.size, nwin))
    _integrate_windows(starts.astype(np.int64), nwin, y[starts].copy(), v0, np.nan_to_num(fp), ts, 20,
                       M, geo.y_min, geo.y_max, np.asarray(params.static), np.asarray(params.dynamic_pos),
                       np.asarray(params.dynamic_neg), sim)
    meas = np.stack([y[s:s + nwin] for s in starts])
    val_rmse = float(np.sqrt(np.mean((sim - meas) ** 2)) * 1e3)
    return FrictionFit(
        params=params, static_rmse_N=static_rmse, dynamic_pos_rmse_N=rmse["pos"],
        dynamic_neg_rmse_N=rmse["neg"], validation_rmse_mm=val_rmse,
        envelope={"y": env_y, "F": env_F}, bins_pos=bins["pos"], bins_neg=bins["neg"],
        n_rest=int(s_mask.sum()), n_moving=int(pos_mask.sum() + neg_mask.sum()),
        static_samples={"y": ys_static, "F": Fs_static},
    )
