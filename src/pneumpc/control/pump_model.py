"""The pump-speed model the prediction uses (SPEC 2.6, 5.2 step 4, 5.3 [revised]).

The prediction predicts the motor speeds with an ARX fed by the pump command
*in force* at each index (after the actuation delay ``d``). The forms of
:data:`pneumpc.control.config.PUMP_MODELS` are all expressed as such an ARX,
so every transcription of the prediction (compiled, NumPy, scalar oracle,
CasADi) reads the same numbers from the parameters and none of them needs a
code path of its own:

* ``"arx"`` -- the printed ARX as it is (its delay stacks on ``d``; literal);
* ``"arx-command"`` -- the printed ARX with its delay counted from the
  command: ``max(1, delay - d)`` samples after the command is in force;
* ``"lag"`` -- ``n[j] = a n[j-1] + (1 - a) u[j - e]``, ``a = exp(-Ts/tau)``,
  ``e = pump_delay``;
* ``"setpoint"`` -- ``n[j] = u[j - e]``.

An in-force delay below one sample cannot be represented: the speed used
over an interval is the one at its start, computed before the mode of that
interval is known to the tree search.
"""

from __future__ import annotations

import dataclasses
import math

from pneumpc.params import ARXParams, SystemParams

__all__ = ["prediction_params", "prediction_arx"]


def prediction_arx(arx: ARXParams, form: str, d: int, Ts: float, tau_s: float,
                   delay: int) -> ARXParams:
    """The ARX (speed in RPM, input = command in force) of pump-model ``form``.

    Parameters
    ----------
    arx : ARXParams
        The printed motor ARX (SPEC 2.6).
    form : str
        One of ``"arx"``, ``"arx-command"``, ``"lag"``, ``"setpoint"``.
    d : int
        Actuation delay of the prediction [samples].
    Ts : float
        Sample period [s].
    tau_s : float
        Time constant of ``"lag"`` [s].
    delay : int
        In-force dead time of ``"lag"`` / ``"setpoint"`` [samples], >= 1.
    """
    if form == "arx":
        return arx
    if form == "arx-command":
        return dataclasses.replace(arx, delay=max(1, arx.delay - d))
    if form == "lag":
        a = math.exp(-Ts / tau_s)
        return ARXParams(a=(a,), b=(1.0 - a,), delay=delay)
    if form == "setpoint":
        return ARXParams(a=(0.0,), b=(1.0,), delay=delay)
    raise ValueError(f"unknown pump model {form!r}")  # DVMPCConfig validates it first


def prediction_params(params: SystemParams, form: str, d: int, tau_s: float,
                      delay: int) -> SystemParams:
    """``params`` with both pumps' ARX replaced by the prediction's pump model."""
    if form == "arx":
        return params
    Ts = params.timing.Ts
    pumps = params.pumps
    new = {name: dataclasses.replace(
        getattr(pumps, name),
        arx=prediction_arx(getattr(pumps, name).arx, form, d, Ts, tau_s, delay))
        for name in ("A", "B")}
    return dataclasses.replace(params, pumps=dataclasses.replace(pumps, **new))
