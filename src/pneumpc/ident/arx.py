"""Motor speed ARX identification (SPEC 8, SPEC 2.6).

Model (the sign convention of :class:`~pneumpc.params.ARXParams`)::

    n[k] = a1 n[k-1] + ... + a_na n[k-na] + b0 u[k-d] + ... + b_{nb-1} u[k-d-nb+1]

For given orders ``(na, nb, d)`` the coefficients are the linear least
squares solution of the one-step equation (:func:`scipy.linalg.lstsq`).
Orders and delay are chosen by *validation fit*: every candidate on the
grid is fitted on the first part of the record and scored by its
9-step-ahead fit percentage on the rest; among the candidates within
``tol_fp`` percentage points of the best, the one with the fewest
coefficients (then the better score) wins. The reported fit percentages
are those of the chosen structure estimated on the first part and scored
on the rest (out-of-sample, the validation fit of SPEC 8); the returned
coefficients are then refitted on the whole record.

Fit percentage of a k-step-ahead prediction ``n^`` (SPEC 8)::

    FP = (1 - ||n - n^|| / ||n - mean(n)||) * 100 %

Estimators (SPEC 15, ``estimator=``):

``"ls"``
    Linear least squares on the one-step equation (SPEC 8). Unbiased only
    when the noise enters as ARX *equation* noise; with white noise on the
    measured speed (a speed encoder) the regressors ``n[k-i]`` carry the
    noise and the coefficients are biased, and the 9-step validation fit
    then prefers over-sized structures. Structures are scored by the
    9-step-ahead validation fit.
``"iv"``
    Instrumental variables (Soederstroem & Stoica, the auxiliary-model
    IV): the regressors' past speeds are replaced, as instruments, by the
    noise-free simulated output of the previous estimate; three passes
    starting from least squares. Consistent under output noise.
    Structures are scored by the validation *simulation* fit.
``"oe"`` (default)
    Output error: the IV estimate refined by
    :func:`scipy.optimize.least_squares` (Levenberg-Marquardt, analytic
    sensitivities) on the simulation error
    ``n - B/A u`` (the prediction-error method for the output-error model,
    maximum likelihood under white output noise; still consistent for the
    dynamics under equation noise, with a larger variance). Structures are
    scored by the validation simulation fit, which, unlike a k-step fit,
    does not reward modelling the noise.

The simulation used by ``"iv"``/``"oe"`` starts from the first measured
samples (the record need not start at rest).
"""

from __future__ import annotations

import itertools
import operator
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from scipy.linalg import lstsq

from pneumpc.errors import PneumpcConfigError, PneumpcInputError
from pneumpc.ident._data import as_frame, columns, sample_period
from pneumpc.params import ARXParams

__all__ = ["ARX_COLUMNS", "ESTIMATORS", "ARXFit", "fit_arx_orders", "fit_arx", "k_step_predict",
           "simulate_output", "fit_percentage"]

ARX_COLUMNS = ("time_s", "setpoint_rpm", "speed_rpm")
#: prediction horizons reported (SPEC 8)
HORIZONS = (1, 6, 9)
#: samples needed per estimated coefficient
SAMPLES_PER_COEFF = 10
#: estimator names and what they are (reported in params.json)
ESTIMATORS = {
    "ls": "linear least squares on the one-step ARX equation (biased under output noise)",
    "iv": "instrumental variables, auxiliary-model instruments (consistent under output noise)",
    "oe": "output error: IV start refined by scipy.optimize.least_squares on the simulation error",
}
#: instrumental-variable passes
IV_PASSES = 3


def _lag0(na: int, nb: int, delay: int) -> int:
    """First index k whose regressors all exist."""
    return max(na, delay + nb - 1, 0)


def _regressors(y: np.ndarray, u: np.ndarray, na: int, nb: int, delay: int) -> tuple[np.ndarray, np.ndarray]:
    k = np.arange(_lag0(na, nb, delay), y.size)
    cols = [y[k - i] for i in range(1, na + 1)] + [u[k - delay - j] for j in range(nb)]
    return np.column_stack(cols), k


def _simulate(theta: np.ndarray, y: np.ndarray, u: np.ndarray, na: int, nb: int, delay: int) -> np.ndarray:
    """Noise-free output ``B/A u`` [RPM]; the first ``_lag0`` samples are the measured ones (start state)."""
    from scipy.signal import lfilter, lfiltic

    k0 = _lag0(na, nb, delay)
    a, b = theta[:na], theta[na:]
    num = np.concatenate([np.zeros(delay), b])
    den = np.concatenate([[1.0], -a])
    out = np.empty(y.size)
    out[:k0] = y[:k0]
    if k0 == 0:
        out[:] = lfilter(num, den, u)
        return out
    # state at k0 from the measured past: outputs y[k0-1], y[k0-2], ..., inputs u[k0-1], ...
    zi = lfiltic(num, den, y=y[k0 - 1::-1][:na], x=u[k0 - 1::-1][:num.size - 1])
    out[k0:], _ = lfilter(num, den, u[k0:], zi=zi)
    return out


def simulate_output(y: np.ndarray, u: np.ndarray, model: ARXParams) -> np.ndarray:
    """Simulated speed ``n^ = B/A u`` [RPM] from the first measured samples on (SPEC 15).

    Unlike :func:`k_step_predict` no measured speed is used after the start.
    """
    na, nb = len(model.a), len(model.b)
    theta = np.concatenate([model.a, model.b]).astype(float)
    return _simulate(theta, np.asarray(y, float), np.asarray(u, float), na, nb, model.delay)


def _stabilised(theta: np.ndarray, na: int, rmax: float = 0.995) -> np.ndarray:
    """``theta`` with poles outside ``rmax`` pulled radially onto it (a start for the simulation)."""
    poles = np.roots(np.concatenate([[1.0], -theta[:na]]))
    mag = np.abs(poles)
    if poles.size == 0 or np.all(mag < rmax):
        return theta
    poles = np.where(mag >= rmax, poles / np.where(mag > 0, mag, 1.0) * rmax, poles)
    out = theta.copy()
    out[:na] = -np.real(np.poly(poles))[1:]
    return out


def _iv(y: np.ndarray, u: np.ndarray, na: int, nb: int, delay: int, theta: np.ndarray) -> np.ndarray:
    """Auxiliary-model instrumental variables, ``IV_PASSES`` passes from ``theta``."""
    phi, k = _regressors(y, u, na, nb, delay)
    for _ in range(IV_PASSES):
        x = _simulate(_stabilised(theta, na), y, u, na, nb, delay)
        if not np.all(np.isfinite(x)):
            break
        z, _ = _regressors(x, u, na, nb, delay)
        new, *_ = lstsq(z.T @ phi, z.T @ y[k])
        if not np.all(np.isfinite(new)):
            break
        theta = new
    return theta


def _oe(y: np.ndarray, u: np.ndarray, na: int, nb: int, delay: int, theta0: np.ndarray) -> np.ndarray:
    """Minimise the simulation error ``y - B/A u`` (:func:`scipy.optimize.least_squares`, LM).

    The Jacobian is the filtered sensitivity of the simulation:
    ``d n^/d a_i = q^-i n^ / A`` and ``d n^/d b_j = q^-(d+j) u / A``
    (the start samples, held at the measured ones, are left out of it).
    """
    from scipy.optimize import least_squares
    from scipy.signal import lfilter

    k0 = _lag0(na, nb, delay)
    n = y.size
    scale = float(np.std(y)) or 1.0
    big = np.full(n - k0, 1e3)  # residual of a diverging simulation: far worse than any fit

    def resid(th: np.ndarray) -> np.ndarray:
        with np.errstate(over="ignore", invalid="ignore"):
            r = (_simulate(th, y, u, na, nb, delay)[k0:] - y[k0:]) / scale
        if not np.all(np.isfinite(r)) or np.max(np.abs(r)) > 1e3:
            return big
        return r

    def jac(th: np.ndarray) -> np.ndarray:
        den = np.concatenate([[1.0], -th[:na]])
        with np.errstate(over="ignore", invalid="ignore"):
            fy = lfilter([1.0], den, _simulate(th, y, u, na, nb, delay))
            fu = lfilter([1.0], den, u)
        J = np.zeros((n - k0, na + nb))
        for i in range(1, na + 1):
            J[:, i - 1] = fy[k0 - i:n - i]
        for j in range(nb):
            J[:, na + j] = fu[k0 - delay - j:n - delay - j]
        J /= scale
        return J if np.all(np.isfinite(J)) else np.zeros_like(J)

    start = _stabilised(theta0, na)
    sol = least_squares(resid, start, jac=jac, method="lm", x_scale="jac", xtol=1e-12, ftol=1e-12,
                        gtol=1e-12, max_nfev=100 * (na + nb))
    return sol.x if np.all(np.isfinite(sol.x)) else start


def fit_arx_orders(y: np.ndarray, u: np.ndarray, na: int, nb: int, delay: int,
                   estimator: str = "ls") -> ARXParams:
    """ARX coefficients for fixed orders (SPEC 8, SPEC 15).

    Parameters
    ----------
    y : ndarray
        Measured speed ``n[k]`` [RPM].
    u : ndarray
        Speed setpoint ``u[k]`` [RPM].
    na, nb, delay : int
        Autoregressive order, number of input coefficients, input delay [samples].
    estimator : {"ls", "iv", "oe"}
        Least squares (SPEC 8), instrumental variables or output error
        (module docstring).

    Returns
    -------
    ARXParams
    """
    na, nb, delay = _check_structure((na, nb, delay))
    estimator = _check_estimator(estimator)
    k0 = _lag0(na, nb, delay)
    n = y.size
    need = SAMPLES_PER_COEFF * (na + nb)
    if n - k0 < need:
        raise PneumpcInputError(
            f"too few samples for ARX orders na={na}, nb={nb}, delay={delay}: {n} sample(s) give "
            f"{max(n - k0, 0)} equation(s), at least {need} ({SAMPLES_PER_COEFF} per coefficient) "
            "are needed; record longer or lower the orders"
        )
    phi, k = _regressors(y, u, na, nb, delay)
    theta, *_ = lstsq(phi, y[k])
    if not np.all(np.isfinite(theta)):
        raise PneumpcInputError("the ARX least squares has no finite solution; is the input constant?")
    if estimator in ("iv", "oe"):
        theta = _iv(y, u, na, nb, delay, theta)
    if estimator == "oe":
        theta = _oe(y, u, na, nb, delay, theta)
    try:
        return ARXParams(a=tuple(float(v) for v in theta[:na]),
                         b=tuple(float(v) for v in theta[na:]), delay=int(delay))
    except PneumpcConfigError as exc:  # ARXParams refuses unstable models
        raise UnstableARXError(
            f"ARX orders na={na}, nb={nb}, delay={delay} fit an unstable motor model ({exc}); "
            "choose other orders or record a richer input"
        ) from None


def _check_estimator(estimator: Any) -> str:
    if not isinstance(estimator, str) or estimator.lower() not in ESTIMATORS:
        raise PneumpcInputError(
            f"ARX estimator must be one of {', '.join(ESTIMATORS)} ('oe' under speed-sensor noise, "
            f"'ls' for the SPEC 8 least squares); got {estimator!r}")
    return estimator.lower()


class UnstableARXError(PneumpcInputError):
    """The least-squares ARX fit for the requested orders is unstable."""


def k_step_predict(y: np.ndarray, u: np.ndarray, model: ARXParams, k: int) -> np.ndarray:
    """k-step-ahead predictions ``n^[t | t-k]`` [RPM] (NaN where history is missing).

    ``n^[t | t-k]`` uses measured speeds up to ``t-k``, predicted ones after,
    and the measured inputs throughout.
    """
    a = np.asarray(model.a)
    b = np.asarray(model.b)
    na, nb, d = a.size, b.size, model.delay
    n = y.size
    k0 = _lag0(na, nb, d)
    exo = np.full(n, np.nan)
    idx = np.arange(k0, n)
    exo[idx] = sum(b[j] * u[idx - d - j] for j in range(nb))
    preds = [y.astype(float)]  # P_0 = measurements
    for j in range(1, k + 1):
        pj = np.full(n, np.nan)
        t = np.arange(k0 + j - 1, n) if j > 1 else idx
        t = t[t >= k0]
        acc = exo[t].copy()
        for i in range(1, na + 1):
            acc += a[i - 1] * preds[max(j - i, 0)][t - i]
        pj[t] = acc
        preds.append(pj)
    return preds[k]


def fit_percentage(y: np.ndarray, yhat: np.ndarray) -> float:
    """``(1 - ||y - y^|| / ||y - mean y||) * 100`` over samples where ``y^`` exists [%]."""
    m = np.isfinite(yhat)
    if m.sum() < 2:
        return float("nan")
    yy = y[m]
    den = np.linalg.norm(yy - yy.mean())
    if den == 0:
        return float("nan")
    return float((1.0 - np.linalg.norm(yy - yhat[m]) / den) * 100.0)


@dataclass(frozen=True)
class ARXFit:
    """Result of the ARX identification (SPEC 8).

    Attributes
    ----------
    params : ARXParams
        The chosen structure refitted on the whole record, ready for
        :func:`pneumpc.models.arx_simulate`.
    fp : dict
        Out-of-sample fit percentage [%] for k = 1, 6, 9: the chosen
        structure estimated on the estimation part only
        (``params_estimation``) and scored on the validation part.
    params_estimation : ARXParams
        The chosen structure estimated on the estimation part (the model ``fp`` scores).
    candidates : list of dict
        Every (na, nb, delay) tried with its validation FP for k = 9
        (``fp_val_9``) and of the simulation (``fp_val_sim``) [%].
    split : int
        First sample of the validation part.
    estimator : str
        Which estimator ran (:data:`ESTIMATORS`).
    fp_sim : float
        Out-of-sample fit percentage of the simulation ``B/A u`` on the
        validation part (the selection score of "iv"/"oe") [%].
    """

    params: ARXParams
    fp: dict[int, float]
    candidates: list[dict[str, Any]] = field(repr=False)
    split: int = 0
    time_s: np.ndarray = field(default=None, repr=False)  # type: ignore[assignment]
    speed_rpm: np.ndarray = field(default=None, repr=False)  # type: ignore[assignment]
    setpoint_rpm: np.ndarray = field(default=None, repr=False)  # type: ignore[assignment]
    params_estimation: ARXParams | None = None
    estimator: str = "ls"
    fp_sim: float = float("nan")

    @property
    def na(self) -> int:
        return len(self.params.a)

    @property
    def nb(self) -> int:
        return len(self.params.b)

    def to_dict(self) -> dict[str, Any]:
        """JSON form: ``na, nb, delay, a, b, fp_1, fp_6, fp_9`` (FP in %, out-of-sample)."""
        return {
            "na": self.na, "nb": self.nb, "delay": self.params.delay,
            "a": list(self.params.a), "b": list(self.params.b),
            "estimator": self.estimator,
            "estimator_description": ESTIMATORS[self.estimator],
            "selection_score": ("fp_val_9 (9-step-ahead validation fit)" if self.estimator == "ls"
                                else "fp_val_sim (validation simulation fit)"),
            **{f"fp_{k}": self.fp[k] for k in HORIZONS},
            "fp_sim": self.fp_sim,
            "fp_model": "estimated on the estimation part, scored on the validation part (out-of-sample)",
            "estimation_model": ({"a": list(self.params_estimation.a), "b": list(self.params_estimation.b)}
                                 if self.params_estimation is not None else None),
            "dc_gain": self.params.dc_gain,
            "validation_start_s": float(self.time_s[self.split]) if self.time_s is not None else None,
            "candidates": self.candidates,
        }

    def to_params_dict(self, pump: str = "A") -> dict[str, Any]:
        """The ``[pumps.<pump>.arx]`` section of SystemParams."""
        return {"pumps": {pump: {"arx": {"a": list(self.params.a), "b": list(self.params.b),
                                         "delay": self.params.delay}}}}

    def plot(self, ax: Any = None) -> Any:
        """Measured speed and the 1-, 6-, 9-step-ahead predictions on the validation part.

        The predictions are those ``fp`` scores: the estimation-part model's.
        """
        import matplotlib.pyplot as plt

        if ax is None:
            fig, ax = plt.subplots(figsize=(10, 4.5), constrained_layout=True)
        else:
            fig = ax.figure
        t, y, u = self.time_s, self.speed_rpm, self.setpoint_rpm
        sl = slice(self.split, min(self.split + 1500, y.size))
        ax.plot(t[sl], u[sl], color="0.85", lw=1, label="setpoint")
        ax.plot(t[sl], y[sl], color="k", lw=1.2, label="measured")
        scored = self.params_estimation if self.params_estimation is not None else self.params
        for k in HORIZONS:
            yh = k_step_predict(y, u, scored, k)
            ax.plot(t[sl], yh[sl], lw=0.9, label=f"{k}-step ahead (FP {self.fp[k]:.1f} %)")
        ys = simulate_output(y, u, scored)
        ax.plot(t[sl], ys[sl], lw=0.9, ls="--", label=f"simulation (FP {self.fp_sim:.1f} %)")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("motor speed [RPM]")
        ax.set_title(f"ARX na={self.na}, nb={self.nb}, delay={self.params.delay} ({self.estimator}): "
                     f"validation part, model estimated on the estimation part")
        ax.legend(fontsize=8)
        return fig


def _check_structure(s: tuple[Any, ...]) -> tuple[int, int, int]:
    """(na, nb, delay) as Python ints; integers only (not 2.0), na >= 1, nb >= 1, delay >= 0."""
    try:
        vals = tuple(operator.index(v) for v in s)
    except TypeError:
        vals = ()
    if len(vals) != 3 or vals[0] < 1 or vals[1] < 1 or vals[2] < 0:
        raise PneumpcInputError(
            f"ARX orders must be three integers na >= 1, nb >= 1, delay >= 0; got {s!r}")
    return vals  # type: ignore[return-value]


def fit_arx(
    data: Any,
    *,
    orders: tuple[int, int, int] | None = None,
    na_range: Sequence[int] = range(1, 5),
    nb_range: Sequence[int] = range(1, 4),
    delay_range: Sequence[int] = range(0, 6),
    validation_fraction: float = 0.3,
    tol_fp: float = 0.1,
    estimator: str = "oe",
) -> ARXFit:
    """Identify the motor ARX from a speed record (SPEC 8).

    Parameters
    ----------
    data : path, DataFrame or mapping
        Columns ``time_s`` [s], ``setpoint_rpm`` [RPM], ``speed_rpm`` [RPM].
    orders : (na, nb, delay), optional
        Fix the structure instead of selecting it.
    na_range, nb_range, delay_range : sequences of int
        Candidate structures for the selection.
    validation_fraction : float
        Trailing fraction of the record used for validation [-].
    tol_fp : float
        Candidates within this many FP percentage points of the best count
        as equally good; the simplest of them is chosen [%].
    estimator : {"oe", "iv", "ls"}
        How the coefficients are estimated and the structures scored
        (module docstring): ``"oe"`` (default) and ``"iv"`` hold under
        white noise on the measured speed, ``"ls"`` is the SPEC 8 least
        squares (9-step validation fit).

    Returns
    -------
    ARXFit
    """
    estimator = _check_estimator(estimator)
    frame = as_frame(data)
    cols = columns(frame, ARX_COLUMNS, "arx")
    t = cols["time_s"]
    sample_period(t, "arx")
    y, u = cols["speed_rpm"], cols["setpoint_rpm"]
    if not 0.05 <= validation_fraction <= 0.5:
        raise PneumpcInputError(f"validation_fraction must lie in [0.05, 0.5], got {validation_fraction}")
    if np.ptp(u) == 0:
        raise PneumpcInputError("setpoint_rpm is constant; the ARX needs an exciting input (e.g. PRBS 0/4300 RPM)")
    n = y.size
    split = int(round(n * (1.0 - validation_fraction)))
    try:
        structures = [tuple(orders)] if orders is not None else list(
            itertools.product(na_range, nb_range, delay_range))
    except TypeError:
        raise PneumpcInputError(
            f"orders must be a sequence (na, nb, delay) and na_range, nb_range, delay_range sequences "
            f"of integers; got orders={orders!r}") from None
    structures = [_check_structure(s) for s in structures]
    if not structures:
        raise PneumpcInputError("na_range, nb_range and delay_range must not be empty")
    max_lag = max(_lag0(*s) for s in structures)
    max_coef = max(s[0] + s[1] for s in structures)
    need_val = max(HORIZONS) + max_lag + 20
    if n - split < need_val:
        raise PneumpcInputError(
            f"too few samples: {n} in all leave {n - split} for validation, at least {need_val} are "
            f"needed for the requested orders (max lag {max_lag}, {max(HORIZONS)}-step predictions)"
        )
    # fit on the estimation part; a structure that is too big for the data raises here
    y_est, u_est = y[:split], u[:split]
    if split - max_lag < SAMPLES_PER_COEFF * max_coef:
        raise PneumpcInputError(
            f"too few samples for the requested orders: the estimation part has {split} sample(s), "
            f"at least {SAMPLES_PER_COEFF * max_coef + max_lag} are needed for {max_coef} coefficients "
            f"(max lag {max_lag}); record longer or lower the orders"
        )
    cands = []
    fitted = {}
    for na, nb, d in structures:
        try:
            m = fit_arx_orders(y_est, u_est, na, nb, d, estimator)
        except UnstableARXError:  # not a motor model: never selected
            cands.append({"na": na, "nb": nb, "delay": d, "fp_val_9": float("nan"),
                          "fp_val_sim": float("nan")})
            continue
        fitted[(na, nb, d)] = m
        yh = k_step_predict(y, u, m, max(HORIZONS))
        yh[:split] = np.nan
        ys = simulate_output(y, u, m)
        ys[:split] = np.nan
        cands.append({"na": na, "nb": nb, "delay": d, "fp_val_9": fit_percentage(y, yh),
                      "fp_val_sim": fit_percentage(y, ys)})
    score_key = "fp_val_9" if estimator == "ls" else "fp_val_sim"
    scores = np.array([c[score_key] for c in cands], dtype=float)
    if not np.isfinite(scores).any():
        raise PneumpcInputError("no ARX structure produced a finite validation fit; check the data")
    best = np.nanmax(scores)
    near = [i for i, sc in enumerate(scores) if np.isfinite(sc) and sc >= best - tol_fp]
    pick = min(near, key=lambda i: (cands[i]["na"] + cands[i]["nb"], -scores[i]))
    c = cands[pick]
    # validation fit (SPEC 8): the model estimated on the first part only, scored on the rest
    est = fitted[(c["na"], c["nb"], c["delay"])]
    fp = {}
    for k in HORIZONS:
        yh = k_step_predict(y, u, est, k)
        yh[:split] = np.nan
        fp[k] = fit_percentage(y, yh)
    # final fit on the whole record
    model = fit_arx_orders(y, u, c["na"], c["nb"], c["delay"], estimator)
    return ARXFit(params=model, fp=fp, candidates=cands, split=split, time_s=t, speed_rpm=y,
                  setpoint_rpm=u, params_estimation=est, estimator=estimator,
                  fp_sim=c["fp_val_sim"])
