"""Valve identification: C_choked, C_unchoked and b of one valve pair (SPEC 8, 6.4).

The test rig: a supply tank behind a regulator, the charge valve under
test, a receiver tank of known volume ``V``, the exhaust valve under test
to atmosphere. Each cycle charges the receiver (charge valve open), then
exhausts it (exhaust valve open).

Procedure (SPEC 8), for each valve separately:

1. flow estimate from the fixed-volume relation
   ``mdot = V / (kappa R T) dp/dt`` (``kappa`` = K, adiabatic, by default);
2. for every ``b`` on the grid 0.20, 0.21, ..., 0.80: split the samples into
   choked (``r <= b``) and unchoked (``r > b``); least squares of the flow
   estimate on each branch of ISO 6358 (SPEC 2.4) gives the initial
   conductances; Nelder-Mead (:func:`scipy.optimize.minimize`) then
   minimises the RMS error of the receiver pressure predicted by
   integrating ``dp/dt = kappa R T mdot / V`` from the measured start of each
   phase (measured supply pressure as input);
3. keep the ``b`` with the lowest RMS pressure error (RMSPE) on the
   training cycles; report the RMSPE on the validation cycles.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from numba import njit
from scipy.optimize import minimize
from scipy.signal import butter, sosfiltfilt

from pneumpc.errors import PneumpcInputError
from pneumpc.ident._data import as_frame, check_kappa, check_volume, columns, sample_period
from pneumpc.models.valve import iso6358_flow
from pneumpc.params import DEFAULT_PARAMS, Gas, ValveParams

__all__ = [
    "VALVE_COLUMNS",
    "B_GRID",
    "ValveFit",
    "ValvePairFit",
    "fit_valve",
    "fit_valve_pair",
    "predict_receiver",
]

VALVE_COLUMNS = ("time_s", "p_supply_Pa", "p_receiver_Pa", "charge", "exhaust")
#: the critical-pressure-ratio grid of SPEC 8
B_GRID = np.round(np.arange(0.20, 0.80 + 1e-9, 0.01), 2)
#: samples needed on each branch (choked / informative unchoked) for a b to count
MIN_BRANCH_SAMPLES = 20
#: unchoked samples with r above this carry almost no flow (receiver at equilibrium)
R_INFORMATIVE = 0.995
#: the two-branch fit must beat a choked-only fit by this fraction of RMSPE
MIN_UNCHOKED_GAIN = 0.05
#: integration sub-steps per sample in the pressure prediction
N_SUB = 4
#: the valves each role of the test rig can be (SPEC 1: CV1, CV2 charge; EV1, EV2 exhaust)
CHARGE_VALVES = ("CV1", "CV2")
EXHAUST_VALVES = ("EV1", "EV2")


@njit(cache=True)
def _predict(starts, stops, p_sup, p_meas, charge, cc, cu, b, gain, rho0, T0, T1,
             p_atm, ts, nsub, out):  # pragma: no cover - compiled
    """Receiver pressure predicted over each phase [starts[i], stops[i]] (inclusive).

    RK4 on ``dp/dt = gain * mdot`` with ``gain = kappa R T / V``; the supply
    pressure is interpolated linearly between samples. Charge phases flow
    from the supply into the receiver, exhaust phases from the receiver to
    ``p_atm`` (SPEC 2.4).
    """
    h = ts / nsub
    for s in range(starts.size):
        i0 = starts[s]
        i1 = stops[s]
        p = p_meas[i0]
        out[i0] = p
        for k in range(i0, i1):
            for j in range(nsub):
                f0 = j / nsub
                fm = (j + 0.5) / nsub
                f1 = (j + 1.0) / nsub
                if charge:
                    ps0 = p_sup[k] + f0 * (p_sup[k + 1] - p_sup[k])
                    psm = p_sup[k] + fm * (p_sup[k + 1] - p_sup[k])
                    ps1 = p_sup[k] + f1 * (p_sup[k + 1] - p_sup[k])
                    k1 = gain * iso6358_flow(ps0, p, cc, cu, b, rho0, T0, T1)
                    k2 = gain * iso6358_flow(psm, p + 0.5 * h * k1, cc, cu, b, rho0, T0, T1)
                    k3 = gain * iso6358_flow(psm, p + 0.5 * h * k2, cc, cu, b, rho0, T0, T1)
                    k4 = gain * iso6358_flow(ps1, p + h * k3, cc, cu, b, rho0, T0, T1)
                else:
                    k1 = -gain * iso6358_flow(p, p_atm, cc, cu, b, rho0, T0, T1)
                    k2 = -gain * iso6358_flow(p + 0.5 * h * k1, p_atm, cc, cu, b, rho0, T0, T1)
                    k3 = -gain * iso6358_flow(p + 0.5 * h * k2, p_atm, cc, cu, b, rho0, T0, T1)
                    k4 = -gain * iso6358_flow(p + h * k3, p_atm, cc, cu, b, rho0, T0, T1)
                p = p + h * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0
            out[k + 1] = p


@dataclass(frozen=True)
class ValveFit:
    """Result of identifying one valve (SPEC 8).

    Attributes
    ----------
    role : str
        ``"charge"`` or ``"exhaust"``.
    params : ValveParams
        The fitted valve, ready for :func:`pneumpc.models.valve_mass_flow`
        (``power_W`` is not identified and keeps the value passed in).
    rmspe_train_kPa, rmspe_val_kPa : float
        RMS receiver-pressure error on the training / validation cycles
        [kPa]; NaN when no validation cycle was given.
    b_grid, rmspe_by_b_kPa : ndarray
        The b grid and the best training RMSPE at each b [kPa] (NaN where
        the data do not populate both branches).
    """

    role: str
    params: ValveParams
    rmspe_train_kPa: float
    rmspe_val_kPa: float
    b_grid: np.ndarray = field(repr=False)
    rmspe_by_b_kPa: np.ndarray = field(repr=False)

    def to_dict(self) -> dict[str, float]:
        """The JSON form: ``c_choked, c_unchoked`` [m^3/(s Pa)], ``b`` [-], RMSPEs [kPa]."""
        return {
            "c_choked": self.params.c_choked,
            "c_unchoked": self.params.c_unchoked,
            "b": self.params.b,
            "rmspe_train_kPa": self.rmspe_train_kPa,
            "rmspe_val_kPa": self.rmspe_val_kPa,
        }


@dataclass(frozen=True)
class ValvePairFit:
    """Both valves of one test rig, with the data needed to plot the fit.

    ``time_s``, ``p_receiver_Pa`` (measured) and ``charge_pred_Pa`` /
    ``exhaust_pred_Pa`` (predicted, NaN outside the phases) are per sample.
    """

    charge: ValveFit
    exhaust: ValveFit
    charge_name: str
    exhaust_name: str
    time_s: np.ndarray = field(repr=False)
    p_receiver_Pa: np.ndarray = field(repr=False)
    p_supply_Pa: np.ndarray = field(repr=False)
    charge_pred_Pa: np.ndarray = field(repr=False)
    exhaust_pred_Pa: np.ndarray = field(repr=False)
    train_cycles: tuple[int, ...] = ()
    val_cycles: tuple[int, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """``{"charge": {...}, "exhaust": {...}}`` as written to params.json."""
        return {
            "charge": {"valve": self.charge_name, **self.charge.to_dict()},
            "exhaust": {"valve": self.exhaust_name, **self.exhaust.to_dict()},
            "train_cycles": list(self.train_cycles),
            "val_cycles": list(self.val_cycles),
        }

    def to_params_dict(self) -> dict[str, Any]:
        """The ``[valves.<name>]`` sections of SystemParams (TOML form)."""
        out = {}
        for name, fit in ((self.charge_name, self.charge), (self.exhaust_name, self.exhaust)):
            out[name] = {"c_choked": fit.params.c_choked, "c_unchoked": fit.params.c_unchoked,
                         "b": fit.params.b}
        return {"valves": out}

    def plot(self, ax: Any = None) -> Any:
        """Measured and predicted receiver pressure [kPa], and RMSPE versus b."""
        import matplotlib.pyplot as plt

        if ax is None:
            fig, axes = plt.subplots(2, 1, figsize=(9, 7), constrained_layout=True)
        else:
            axes = np.atleast_1d(ax)
            fig = axes[0].figure
        a0 = axes[0]
        a0.plot(self.time_s, self.p_receiver_Pa / 1e3, color="0.6", lw=1, label="measured")
        a0.plot(self.time_s, self.p_supply_Pa / 1e3, color="0.8", lw=0.8, ls="--", label="supply")
        a0.plot(self.time_s, self.charge_pred_Pa / 1e3, lw=1.2,
                label=f"{self.charge_name} predicted (RMSPE train {self.charge.rmspe_train_kPa:.2f}, "
                      f"val {self.charge.rmspe_val_kPa:.2f} kPa)")
        a0.plot(self.time_s, self.exhaust_pred_Pa / 1e3, lw=1.2,
                label=f"{self.exhaust_name} predicted (RMSPE train {self.exhaust.rmspe_train_kPa:.2f}, "
                      f"val {self.exhaust.rmspe_val_kPa:.2f} kPa)")
        a0.set_xlabel("time [s]")
        a0.set_ylabel("receiver pressure [kPa abs]")
        a0.legend(fontsize=8)
        if len(axes) > 1:
            a1 = axes[1]
            a1.plot(self.charge.b_grid, self.charge.rmspe_by_b_kPa, "o-", ms=3, label=self.charge_name)
            a1.plot(self.exhaust.b_grid, self.exhaust.rmspe_by_b_kPa, "s-", ms=3, label=self.exhaust_name)
            a1.set_xlabel("critical pressure ratio b [-]")
            a1.set_ylabel("training RMSPE [kPa]")
            a1.set_yscale("log")
            a1.legend()
        return fig


def _runs(flag: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges [first, last] of consecutive samples with flag == 1."""
    d = np.diff(np.concatenate([[0], flag.astype(np.int8), [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist()))


def _phases(flag: np.ndarray, cycles: Sequence[int], n: int, role: str) -> tuple[np.ndarray, np.ndarray]:
    runs = _runs(flag)
    starts, stops = [], []
    for c in cycles:
        if not 1 <= c <= len(runs):
            raise PneumpcInputError(
                f"cycle {c} was requested but the data has {len(runs)} {role} phase(s) "
                f"(runs of {role} = 1); choose cycles between 1 and {len(runs)}"
            )
        first, last = runs[c - 1]
        stop = min(last + 1, n - 1)  # the pressure after the last open interval
        if stop - first < 10:
            raise PneumpcInputError(
                f"{role} phase of cycle {c} is only {stop - first} sample(s) long; "
                "each phase needs at least 10 samples (SPEC 6.4 uses 15 s)"
            )
        starts.append(first)
        stops.append(stop)
    return np.asarray(starts, dtype=np.int64), np.asarray(stops, dtype=np.int64)


def _mask(starts: np.ndarray, stops: np.ndarray, n: int, include_start: bool = False) -> np.ndarray:
    m = np.zeros(n, dtype=bool)
    for a, z in zip(starts, stops):
        m[a if include_start else a + 1: z + 1] = True
    return m


def _branch_factors(p_up: np.ndarray, p_dn: np.ndarray, b: float, gas: Gas) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Choked mask and the ISO 6358 factors multiplying C_choked / C_unchoked."""
    r = np.clip(p_dn / p_up, 0.0, 1.0)
    k = p_up * gas.rho0 * np.sqrt(gas.T0 / gas.T1)
    choked = r <= b
    x = (r - b) / (1.0 - b)
    f_un = k * np.sqrt(np.clip(1.0 - x * x, 0.0, None))
    return choked, k, f_un


def fit_valve(
    t: np.ndarray,
    p_supply: np.ndarray,
    p_receiver: np.ndarray,
    open_flag: np.ndarray,
    role: str,
    *,
    volume: float,
    train_cycles: Sequence[int] = (1, 2),
    val_cycles: Sequence[int] = (3,),
    gas: Gas | None = None,
    kappa: float | None = None,
    power_W: float = 2.88,
    b_grid: np.ndarray = B_GRID,
) -> tuple[ValveFit, np.ndarray]:
    """Identify one valve from a receiver-tank test (SPEC 8).

    Parameters
    ----------
    t : ndarray
        Sample times, uniform [s].
    p_supply, p_receiver : ndarray
        Supply and receiver pressures [Pa, absolute].
    open_flag : ndarray
        1 while the valve under test is commanded open, else 0 [-].
    role : {"charge", "exhaust"}
        Charge valves flow from the supply into the receiver, exhaust valves
        from the receiver to ``gas.P_atm``.
    volume : float
        Receiver volume including its tube [m^3].
    train_cycles, val_cycles : sequence of int
        1-based phase numbers used to fit and to validate.
    gas : Gas, optional
        Constants (K, R, T, rho0, T0, T1, P_atm); SPEC 2.1 defaults.
    kappa : float, optional
        Index of the fixed-volume relation, in [1, ``gas.K``] [-]; ``gas.K``
        (adiabatic) by default.
    power_W : float
        Coil power carried into the result [W] (not identified).

    Returns
    -------
    (ValveFit, ndarray)
        The fit and the predicted receiver pressure over all requested
        phases [Pa] (NaN elsewhere).
    """
    if role not in ("charge", "exhaust"):
        raise PneumpcInputError(f"role must be 'charge' or 'exhaust', got {role!r}")
    g = gas if gas is not None else DEFAULT_PARAMS.gas
    kap = g.K if kappa is None else check_kappa(kappa, g.K)
    volume = check_volume(volume, "receiver")
    t = np.asarray(t, dtype=float)
    n = t.size
    ts = sample_period(t, "valve")  # the checked (median) period, not t[1] - t[0]
    flag = np.asarray(open_flag) > 0.5
    tr0, tr1 = _phases(flag, train_cycles, n, role)
    if val_cycles:
        va0, va1 = _phases(flag, val_cycles, n, role)
    else:
        va0 = va1 = np.zeros(0, dtype=np.int64)
    gain = kap * g.R * g.T / volume
    m_tr = _mask(tr0, tr1, n)
    m_va = _mask(va0, va1, n)

    # flow estimate from the fixed-volume relation (SPEC 8), lightly smoothed derivative
    sos = butter(2, min(10.0, 0.4 / ts), fs=1.0 / ts, output="sos")
    dpdt = np.gradient(sosfiltfilt(sos, p_receiver), ts)
    mdot_est = dpdt / gain
    if role == "charge":
        p_up, p_dn, sign = p_supply, p_receiver, 1.0
    else:
        p_up, p_dn, sign = p_receiver, np.full(n, g.P_atm), -1.0
    # samples where the flow estimate reflects the valve: inside training phases
    m_fit = _mask(tr0, tr1, n, include_start=True)
    for a, z in zip(tr0, tr1):
        m_fit[z] = False  # the closing sample's derivative straddles the closing
    r_meas = np.clip(p_dn / np.maximum(p_up, 1.0), 0.0, 1.0)

    def rmspe(pred: np.ndarray, mask: np.ndarray) -> float:
        e = pred[mask] - p_receiver[mask]
        return float(np.sqrt(np.mean(e * e))) if e.size else float("nan")

    p_sup = np.ascontiguousarray(p_supply, dtype=np.float64)
    p_rec = np.ascontiguousarray(p_receiver, dtype=np.float64)
    charge = role == "charge"
    work = np.full(n, np.nan)

    def predict(cc: float, cu: float, b: float, starts: np.ndarray, stops: np.ndarray) -> np.ndarray:
        work[:] = np.nan
        _predict(starts, stops, p_sup, p_rec, charge, cc, cu, b, gain, g.rho0, g.T0, g.T1,
                 g.P_atm, ts, N_SUB, work)
        return work

    scores = np.full(b_grid.size, np.nan)
    sols: list[tuple[float, float] | None] = [None] * b_grid.size
    n_choked = np.zeros(b_grid.size, dtype=int)
    n_unch = np.zeros(b_grid.size, dtype=int)
    for i, b in enumerate(b_grid):
        choked, f_ch, f_un = _branch_factors(np.maximum(p_up, 1.0), p_dn, float(b), g)
        mc = m_fit & choked
        mu = m_fit & ~choked & (r_meas < R_INFORMATIVE)
        n_choked[i], n_unch[i] = int(mc.sum()), int(mu.sum())
        if n_choked[i] < MIN_BRANCH_SAMPLES or n_unch[i] < MIN_BRANCH_SAMPLES:
            continue
        y = sign * mdot_est
        cc0 = float(np.dot(y[mc], f_ch[mc]) / np.dot(f_ch[mc], f_ch[mc]))
        cu0 = float(np.dot(y[mu], f_un[mu]) / np.dot(f_un[mu], f_un[mu]))
        if not cc0 > 0:
            cc0 = 1e-9
        if not cu0 > 0:
            cu0 = cc0

        def cost(x: np.ndarray, b: float = float(b), cc0: float = cc0, cu0: float = cu0) -> float:
            if x[0] <= 0 or x[1] <= 0:
                return 1e12
            return rmspe(predict(cc0 * x[0], cu0 * x[1], b, tr0, tr1), m_tr)

        res = minimize(cost, np.ones(2), method="Nelder-Mead",
                       options={"xatol": 2e-4, "fatol": 0.05, "maxiter": 400,
                                "initial_simplex": np.array([[1.0, 1.0], [1.1, 1.0], [1.0, 1.1]])})
        scores[i] = float(res.fun)
        sols[i] = (cc0 * float(res.x[0]), cu0 * float(res.x[1]))

    feasible = np.isfinite(scores)
    if not feasible.any():
        if n_unch.max() < MIN_BRANCH_SAMPLES:
            rmax = float(np.max(r_meas[m_fit & (r_meas < R_INFORMATIVE)], initial=0.0))
            raise PneumpcInputError(
                f"{role} valve: the data never leave the choked regime (the pressure ratio "
                f"p_down/p_up stays at or below {rmax:.3f} while the valve is open, below the "
                f"b grid's {b_grid[0]:.2f}), so C_unchoked cannot be identified; record "
                f"phases long enough for the receiver to approach "
                f"{'the supply pressure' if charge else 'atmosphere'}"
            )
        raise PneumpcInputError(
            f"{role} valve: the data never reach the choked regime (pressure ratio above "
            f"{b_grid[-1]:.2f} throughout), so C_choked and b cannot be identified; "
            + ("use a higher supply pressure (at least 2.5x the receiver's start)" if charge
               else "start the exhaust from a higher receiver pressure (at least 2.5x atmosphere)")
        )
    best = int(np.nanargmin(scores))
    # a best b at the edge of what the data populate means the unchoked branch is not seen
    if best + 1 < b_grid.size and n_unch[best + 1] < MIN_BRANCH_SAMPLES:
        raise PneumpcInputError(
            f"{role} valve: the best fit puts b = {b_grid[best]:.2f} at the largest pressure "
            f"ratio the data reach with flow, i.e. the data are consistent with choked flow "
            f"throughout; C_unchoked cannot be identified. Record phases long enough for the "
            f"receiver to approach {'the supply pressure' if charge else 'atmosphere'}"
        )
    # identifiability of the unchoked branch: it must explain the data clearly better
    # than a model that is choked over the whole range the data reach
    b_all = min(float(np.max(r_meas[m_fit])) + 1e-3, 0.999)
    _, f_all, _ = _branch_factors(np.maximum(p_up, 1.0), p_dn, b_all, g)
    y_all = (sign * mdot_est)[m_fit]
    c_all = float(np.dot(y_all, f_all[m_fit]) / np.dot(f_all[m_fit], f_all[m_fit]))
    c_all = c_all if c_all > 0 else sols[best][0]  # type: ignore[index]
    res1 = minimize(lambda x: rmspe(predict(c_all * x[0], c_all * x[0], b_all, tr0, tr1), m_tr)
                    if x[0] > 0 else 1e12, np.ones(1), method="Nelder-Mead",
                    options={"xatol": 2e-4, "fatol": 0.05, "maxiter": 200})
    if scores[best] > (1.0 - MIN_UNCHOKED_GAIN) * float(res1.fun):
        raise PneumpcInputError(
            f"{role} valve: C_unchoked cannot be identified: a valve that stays choked up to the "
            f"largest pressure ratio in the data (r = {b_all:.3f}) fits as well (RMSPE "
            f"{res1.fun / 1e3:.2f} kPa) as the best two-branch fit ({scores[best] / 1e3:.2f} kPa at "
            f"b = {b_grid[best]:.2f}); record phases long enough for the receiver to approach "
            f"{'the supply pressure' if charge else 'atmosphere'}"
        )
    cc, cu = sols[best]  # type: ignore[misc]
    b = float(b_grid[best])
    pred = predict(cc, cu, b, np.concatenate([tr0, va0]), np.concatenate([tr1, va1])).copy()
    fit = ValveFit(
        role=role,
        params=ValveParams(c_choked=cc, c_unchoked=cu, b=b, power_W=power_W),
        rmspe_train_kPa=rmspe(pred, m_tr) / 1e3,
        rmspe_val_kPa=rmspe(pred, m_va) / 1e3 if va0.size else float("nan"),
        b_grid=np.asarray(b_grid, dtype=float),
        rmspe_by_b_kPa=scores / 1e3,
    )
    return fit, pred


def _check_flags(arr: np.ndarray, name: str) -> None:
    bad = np.flatnonzero((arr != 0) & (arr != 1))
    if bad.size:
        raise PneumpcInputError(
            f"column {name!r} must hold 0 (closed) or 1 (open); data row {int(bad[0])} has "
            f"{arr[bad[0]]!r} ({bad.size} such row(s))"
        )


def fit_valve_pair(
    data: Any,
    *,
    volume: float = 574e-6,
    train_cycles: Sequence[int] = (1, 2),
    val_cycles: Sequence[int] = (3,),
    charge_name: str = "CV1",
    exhaust_name: str = "EV1",
    gas: Gas | None = None,
    kappa: float | None = None,
) -> ValvePairFit:
    """Identify the charge and the exhaust valve of one receiver-tank test (SPEC 8, 6.4).

    Parameters
    ----------
    data : path, DataFrame or mapping
        Columns ``time_s`` [s], ``p_supply_Pa``, ``p_receiver_Pa`` [Pa abs],
        ``charge``, ``exhaust`` [0/1]; uniform sampling.
    volume : float
        Receiver volume, finite and > 0 [m^3]; 574 mL by default (SPEC 6.4).
    train_cycles, val_cycles : sequence of int
        1-based cycle numbers (cycle i = the i-th charge and i-th exhaust phase).
    charge_name, exhaust_name : str
        Which of CV1/CV2 and EV1/EV2 the results are for (TOML section
        names, case-insensitive); anything else is refused.
    gas : Gas, optional
        Gas constants; SPEC 2.1 defaults.
    kappa : float, optional
        Index of the fixed-volume relation, in [1, ``gas.K``] (1 isothermal,
        1.4 adiabatic for air) [-]; K by default (SPEC 8).

    Returns
    -------
    ValvePairFit
    """
    g = gas if gas is not None else DEFAULT_PARAMS.gas
    if kappa is not None:
        check_kappa(kappa, g.K)
    check_volume(volume, "receiver")
    names = {}
    for role, name, allowed in (("charge", charge_name, CHARGE_VALVES),
                                ("exhaust", exhaust_name, EXHAUST_VALVES)):
        if not isinstance(name, str) or name.upper() not in allowed:
            raise PneumpcInputError(
                f"{role}_name must name a{'' if role == 'charge' else 'n'} {role} valve, one of "
                f"{', '.join(allowed)}; got {name!r}")
        names[role] = name.upper()
    frame = as_frame(data)
    cols = columns(frame, VALVE_COLUMNS, "valve")
    t = cols["time_s"]
    sample_period(t, "valve")
    for name in ("charge", "exhaust"):
        _check_flags(cols[name], name)
    both = np.flatnonzero((cols["charge"] > 0.5) & (cols["exhaust"] > 0.5))
    if both.size:
        raise PneumpcInputError(
            f"charge and exhaust are both 1 at data row {int(both[0])} ({both.size} row(s)); "
            "the procedure needs one valve open at a time"
        )
    if np.any(cols["p_supply_Pa"] <= 0) or np.any(cols["p_receiver_Pa"] <= 0):
        raise PneumpcInputError("pressures must be absolute and > 0 Pa (did you pass gauge pressure or kPa?)")
    vs = DEFAULT_PARAMS.valves
    fits = {}
    preds = {}
    for role in ("charge", "exhaust"):
        power = vs.by_name(names[role]).power_W
        fits[role], preds[role] = fit_valve(
            t, cols["p_supply_Pa"], cols["p_receiver_Pa"], cols[role], role,
            volume=volume, train_cycles=train_cycles, val_cycles=val_cycles,
            gas=gas, kappa=kappa, power_W=power,
        )
    return ValvePairFit(
        charge=fits["charge"], exhaust=fits["exhaust"],
        charge_name=names["charge"], exhaust_name=names["exhaust"],
        time_s=t, p_receiver_Pa=cols["p_receiver_Pa"], p_supply_Pa=cols["p_supply_Pa"],
        charge_pred_Pa=preds["charge"], exhaust_pred_Pa=preds["exhaust"],
        train_cycles=tuple(train_cycles), val_cycles=tuple(val_cycles),
    )


def predict_receiver(
    t: np.ndarray, p_supply: np.ndarray, p_receiver: np.ndarray, open_flag: np.ndarray,
    valve: ValveParams, role: str, *, volume: float, gas: Gas | None = None,
    kappa: float | None = None,
) -> np.ndarray:
    """Receiver pressure predicted over every open phase of ``open_flag`` [Pa] (NaN elsewhere)."""
    g = gas if gas is not None else DEFAULT_PARAMS.gas
    kap = g.K if kappa is None else check_kappa(kappa, g.K)
    volume = check_volume(volume, "receiver")
    t = np.asarray(t, dtype=float)
    ts = sample_period(t, "valve")
    n = t.size
    runs = _runs(np.asarray(open_flag) > 0.5)
    starts = np.array([a for a, _ in runs], dtype=np.int64)
    stops = np.array([min(z + 1, n - 1) for _, z in runs], dtype=np.int64)
    out = np.full(n, np.nan)
    _predict(starts, stops, np.ascontiguousarray(p_supply, dtype=float),
             np.ascontiguousarray(p_receiver, dtype=float), role == "charge",
             valve.c_choked, valve.c_unchoked, valve.b, kap * g.R * g.T / volume,
             g.rho0, g.T0, g.T1, g.P_atm, ts, N_SUB, out)
    return out
