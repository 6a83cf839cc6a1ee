"""Calibration of the pump normalisation bounds on the VC plant (SPEC 2.6).

The published fact: charging the VC tank from atmosphere to 200 kPa with
pump A (setpoint 4300 RPM, all valves closed) took **6.43 s** and
**412.73 J** of pump electrical energy. :func:`precharge` runs exactly that
on :class:`~pneumpc.plant.VCPlant` and reports time, energy and residuals;
:func:`calibrate_p_max` searches ``P_max`` (for a given ``n_max`` and tank
index ``n_tank``) to minimise the worst of the two relative residuals, with
``p_max`` re-derived from the 130 W peak each time
(:func:`pneumpc.models.pump.power_bound_for_peak`).

Definition of the run (docs/plant.md): the pump command ``S_p = 1`` is
issued at ``t = 0`` with the tank at ``P_atm``; it passes the actuation
delay like every command. The reported time is the first sample at which
the *measured* (5 Hz-filtered) tank pressure reaches the target -- the
sample at which a supervisor would switch the pump off -- and the energy
is pump A's electrical energy up to that sample.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from scipy.optimize import minimize_scalar

from pneumpc.errors import PneumpcConfigError
from pneumpc.models.pump import power_bound_for_peak
from pneumpc.params import DEFAULT_PARAMS, SystemParams

__all__ = ["PUBLISHED_PRECHARGE", "PrechargeResult", "precharge", "calibrate_p_max",
           "params_with_bounds"]

#: SPEC 2.6 calibration fact: time [s] and pump energy [J], atmosphere -> 200 kPa
PUBLISHED_PRECHARGE = {"time_s": 6.43, "energy_J": 412.73, "target_Pa": 200e3}


@dataclass(frozen=True)
class PrechargeResult:
    """Outcome of a tank pre-charge on the VC plant.

    Attributes
    ----------
    time_s : float
        Time from the pump command to the first sample with measured ``P_t >= target`` [s].
    energy_J : float
        Pump A electrical energy up to that sample [J].
    time_true_s : float
        Time at which the *true* tank pressure first reached the target [s].
    residual_time, residual_energy : float
        Relative residuals ``simulated/published - 1`` [-].
    n_max, P_max, p_max, n_tank : float
        Bounds used [RPM, Pa, W] and the tank index [-].
    """

    time_s: float
    energy_J: float
    time_true_s: float
    residual_time: float
    residual_energy: float
    n_max: float
    P_max: float
    p_max: float
    n_tank: float

    @property
    def worst_residual(self) -> float:
        """``max(|residual_time|, |residual_energy|)`` [-]."""
        return max(abs(self.residual_time), abs(self.residual_energy))

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["worst_residual"] = self.worst_residual
        d["published"] = dict(PUBLISHED_PRECHARGE)
        return d


def params_with_bounds(params: SystemParams = DEFAULT_PARAMS, *, n_max: float | None = None,
                       P_max: float | None = None, n_tank: float | None = None) -> SystemParams:
    """``params`` with new normalisation bounds for both pumps and the tank index.

    ``p_max`` of both pumps is re-derived so pump A peaks at 130 W over the
    characterisation range (SPEC 2.6), exactly as the defaults are.
    """
    A = params.pumps.A
    if n_max is not None:
        A = dataclasses.replace(A, n_max=float(n_max))
    if P_max is not None:
        A = dataclasses.replace(A, P_max=float(P_max))
    p_max = power_bound_for_peak(A)
    A = dataclasses.replace(A, p_max=p_max)
    B = dataclasses.replace(params.pumps.B, n_max=A.n_max, P_max=A.P_max, p_max=p_max)
    gas = params.gas if n_tank is None else dataclasses.replace(params.gas, n_tank=float(n_tank))
    return dataclasses.replace(params, pumps=dataclasses.replace(params.pumps, A=A, B=B), gas=gas)


def precharge(params: SystemParams = DEFAULT_PARAMS, options: Any = None, *,
              target_Pa: float = PUBLISHED_PRECHARGE["target_Pa"],
              max_time_s: float = 60.0) -> PrechargeResult:
    """Pre-charge the VC tank from ``P_atm`` with pump A, all valves closed (mode M1).

    Parameters
    ----------
    params : SystemParams
        Parameters (the bounds under test).
    options : PlantOptions, optional
        Plant options; defaults.
    target_Pa : float
        Tank pressure to reach [Pa].
    max_time_s : float
        Give up after this long [s].

    Returns
    -------
    PrechargeResult
    """
    from pneumpc.plant.simulated import VCPlant

    plant = VCPlant(params, options, variant="literal")  # omitted options: the printed twin (SPEC 2.6)
    m = plant.reset()
    t_true = math.nan
    n = int(round(max_time_s / plant.Ts))
    for _ in range(n):
        m = plant.step(1, True)
        if math.isnan(t_true) and plant.true_state()["pt"] >= target_Pa:
            t_true = m.t
        if m.pt >= target_Pa:
            break
    else:
        raise PneumpcConfigError(
            f"the VC tank did not reach {target_Pa:g} Pa within {max_time_s:g} s "
            f"(P_t = {m.pt:.0f} Pa); the pump bounds are implausible")
    e = plant.energy()["pump_A"]
    pub = PUBLISHED_PRECHARGE
    A = params.pumps.A
    return PrechargeResult(
        time_s=m.t, energy_J=e, time_true_s=t_true,
        residual_time=m.t / pub["time_s"] - 1.0,
        residual_energy=e / pub["energy_J"] - 1.0,
        n_max=A.n_max, P_max=A.P_max, p_max=A.p_max, n_tank=params.gas.n_tank,
    )


def calibrate_p_max(n_max: float = 4700.0, n_tank: float = 1.0, *,
                    params: SystemParams = DEFAULT_PARAMS, options: Any = None,
                    bounds: tuple[float, float] = (350e3, 650e3)) -> PrechargeResult:
    """Search ``P_max`` minimising the worst pre-charge residual (SPEC 2.6).

    Parameters
    ----------
    n_max : float
        Speed normalisation bound [RPM] (4300 or 4700 per SPEC 2.6).
    n_tank : float
        Tank polytropic index [-] (1 isothermal .. K adiabatic).
    params, options
        Base parameters and plant options.
    bounds : (float, float)
        Search interval for ``P_max`` [Pa].

    Returns
    -------
    PrechargeResult
        At the best ``P_max`` (rounded to 0.1 kPa).
    """
    def worst(P_max: float) -> float:
        p = params_with_bounds(params, n_max=n_max, P_max=P_max, n_tank=n_tank)
        return precharge(p, options).worst_residual

    res = minimize_scalar(worst, bounds=bounds, method="bounded", options={"xatol": 100.0})
    best = round(float(res.x), -2)
    return precharge(params_with_bounds(params, n_max=n_max, P_max=best, n_tank=n_tank), options)
