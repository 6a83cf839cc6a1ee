"""DVMPC configuration: a frozen, validated dataclass, and the published tests (SPEC 6.2)."""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, fields
from typing import Any, Mapping

import numpy as np

from pneumpc.errors import PneumpcConfigError
from pneumpc.readings import DEFAULT_VARIANT, reading_changes

__all__ = ["DVMPCConfig", "PTESTS", "VTESTS", "preset"]

_SOLVER_NAMES = ("bnb", "exhaustive", "oracle")
#: forms of the pump-speed model inside the prediction (docs/fidelity.md, D-V2)
PUMP_MODELS = ("arx", "arx-command", "lag", "setpoint")
#: largest accepted weight: every stage cost and every partial sum over a horizon must stay
#: far from float overflow (1.8e308) -- a weight near it turns finite energies into +inf
#: costs and erases the ordering the solvers compare (D-C7)
W_MAX = 1e100


def _is_int(v: Any) -> bool:
    """An integer (Python or NumPy), not a bool."""
    return isinstance(v, numbers.Integral) and not isinstance(v, (bool, np.bool_))


@dataclass(frozen=True)
class DVMPCConfig:
    """Settings of DVMPC3P / DVMPC3V (SPEC 5.1, 5.3).

    Attributes
    ----------
    Nm : int
        Moves in the horizon (each one mode) [-], >= 1.
    Ndelta : int
        Steps each move is held [samples], >= 1.
    Np : int or None
        Prediction horizon [samples]; derived as ``Nm * Ndelta`` when None,
        otherwise it must equal that product.
    w_bi : float
        DVMPC3P BITAE weight on ``(Np - i + 1) Ts |e|`` [m/s], >= 0.
    w_i : float
        DVMPC3V ITAE weight on ``i Ts |e|`` [m/s], >= 0.
    w_v : float
        Weight of valve coil energy ``E_v`` [m^2/J], >= 0.
    w_p : float
        DVMPC3P weight of pump energy ``E_p`` [m^2/J], >= 0.
    w_cv : float
        DVMPC3V weight of charge-valve energy ``E_cv`` [m^2/J], >= 0.
    solver : {"bnb", "exhaustive", "oracle"}
        Horizon solver: compiled branch and bound (default), the NumPy
        exhaustive reference, or the scalar test oracle.
    delay : int or None
        Delay steps ``d`` predicted with committed modes [samples]; None
        takes ``d_sw + d_hw`` from the parameters (SPEC 5.1).
    time_budget_ms : float or None
        Deadline-bounded solving (SPEC 13): the branch and bound stops at
        this budget per solve [ms] (a node budget calibrated at warm-up) and
        returns the best sequence found, never worse than the shifted
        previous plan; each solve records ``proven_optimal`` and its gap.
        None (default): exact, results as without it. Needs ``solver = "bnb"``.
    sensor_lag_compensation : bool
        Not in the source (default False, SPEC 5.2 as published): start the
        prediction from pressures with the sensors' first-order RC filter
        (corner ``timing.pressure_filter_hz``) inverted,
        ``p = (p_meas[k] - a p_meas[k-1]) / (1 - a)``, ``a = exp(-2 pi f Ts)``.
    pump_model : {"arx", "arx-command", "lag", "setpoint"}
        Pump-speed model of the prediction (SPEC 2.6, 5.2 step 4, 5.3
        [revised]; docs/fidelity.md). ``"arx"`` (the literal reading): the
        printed ARX fed with the pump command in force, so its delay stacks
        on the actuation delay ``d``. ``"arx-command"``: the same ARX with its
        delay counted from the command (``max(1, delay - d)`` samples after the
        command is in force). ``"lag"``: a first-order lag of time constant
        ``pump_tau_s``, ``pump_delay`` samples after the command is in force,
        unit gain. ``"setpoint"``: the speed equals the setpoint
        ``pump_delay`` samples after the command is in force.
    pump_tau_s : float
        Time constant of the ``"lag"`` pump model [s], > 0.
    pump_delay : int
        Dead time of the ``"lag"`` and ``"setpoint"`` pump models after the
        command is in force [samples], >= 1 (the speed used over an interval
        is the one at its start).
    predict_substeps : int
        Explicit-Euler steps of the predicted pressures per sample (SPEC 5.2
        step 1): 1 is the literal reading; more keep a small chamber from
        overshooting (flows recomputed each sub-step, position and velocity
        interpolated linearly within the sample) [-], 1..50.
    friction_rule : {"literal", "breakaway"}
        Friction of the prediction (SPEC 2.7 [resolved]): ``"literal"``, the
        static branch only at a velocity of exactly 0; ``"breakaway"``, also
        below ``stick_velocity_m_s`` (zero acceleration while the pneumatic
        force is below static friction).
    stick_velocity_m_s : float
        Velocity threshold of the breakaway rule [m/s], >= 0.

    Costs are in metres and joules (SPEC 5.3): the cost is in m^2 (``e^2``),
    so the weights carry the units above; the source quotes them as numbers.
    """

    Nm: int = 3
    Ndelta: int = 3
    Np: int | None = None
    w_bi: float = 0.0
    w_i: float = 0.0
    w_v: float = 0.0
    w_p: float = 0.0
    w_cv: float = 0.0
    solver: str = "bnb"
    delay: int | None = None
    sensor_lag_compensation: bool = False
    #: deadline-bounded solving (SPEC 13): branch-and-bound budget per solve [ms]; None = exact
    time_budget_ms: float | None = None
    pump_model: str = "arx"
    pump_tau_s: float = 0.05
    pump_delay: int = 1
    predict_substeps: int = 1
    friction_rule: str = "literal"
    stick_velocity_m_s: float = 1e-3

    def __post_init__(self) -> None:
        from pneumpc.control.solvers import SOLVERS

        for name in ("Nm", "Ndelta"):
            v = getattr(self, name)
            if not _is_int(v) or v < 1:
                raise PneumpcConfigError(f"{name} = {v!r} must be an integer >= 1")
            object.__setattr__(self, name, int(v))
        if self.Np is None:
            object.__setattr__(self, "Np", self.Nm * self.Ndelta)
        elif not _is_int(self.Np) or self.Np != self.Nm * self.Ndelta:
            raise PneumpcConfigError(
                f"Nm * Ndelta must equal Np; got Nm={self.Nm}, Ndelta={self.Ndelta}, Np={self.Np!r}"
            )
        else:
            object.__setattr__(self, "Np", int(self.Np))
        for name in ("w_bi", "w_i", "w_v", "w_p", "w_cv"):
            v = getattr(self, name)
            if (isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real)
                    or not math.isfinite(v) or v < 0):
                raise PneumpcConfigError(
                    f"{name} = {v!r} must be a finite number >= 0 (every stage cost must be "
                    f"non-negative, SPEC 5.3)"
                )
            if float(v) > W_MAX:
                raise PneumpcConfigError(
                    f"{name} = {v!r} is above the largest accepted weight {W_MAX:g}: a weight "
                    f"that large makes finite energies overflow to +inf costs, so candidates "
                    f"could no longer be compared (rescale all weights instead)"
                )
            object.__setattr__(self, name, float(v))
        if not isinstance(self.solver, str) or self.solver not in SOLVERS:
            raise PneumpcConfigError(
                f"solver = {self.solver!r} is unknown; give one of the strings "
                f"{', '.join(map(repr, _SOLVER_NAMES))}"
            )
        cap = SOLVERS[self.solver].max_nm
        if self.Nm > cap:
            hint = ("use solver='bnb' or a smaller Nm" if self.solver != "bnb"
                    else "use a smaller Nm (or a larger Ndelta for the same horizon)")
            raise PneumpcConfigError(
                f"Nm={self.Nm} gives 5**{self.Nm} = {5 ** self.Nm} candidate sequences, beyond "
                f"the {self.solver!r} solver's time/memory budget (Nm <= {cap}, "
                f"{5 ** cap} sequences); {hint}"
            )
        if isinstance(self.sensor_lag_compensation, np.bool_):
            object.__setattr__(self, "sensor_lag_compensation", bool(self.sensor_lag_compensation))
        tb = self.time_budget_ms
        if tb is not None:
            if (isinstance(tb, (bool, np.bool_)) or not isinstance(tb, numbers.Real)
                    or not math.isfinite(tb) or not 0.05 <= tb <= 1000.0):
                raise PneumpcConfigError(
                    f"time_budget_ms = {tb!r} must be None (exact) or a solve budget in "
                    f"milliseconds within [0.05, 1000] (SPEC 13)")
            if self.solver != "bnb":
                raise PneumpcConfigError(
                    f"time_budget_ms bounds the branch and bound; it needs solver = 'bnb', "
                    f"not {self.solver!r}")
            object.__setattr__(self, "time_budget_ms", float(tb))
        if not isinstance(self.sensor_lag_compensation, bool):
            raise PneumpcConfigError(
                f"sensor_lag_compensation = {self.sensor_lag_compensation!r} must be True or False")
        if not isinstance(self.pump_model, str) or self.pump_model not in PUMP_MODELS:
            raise PneumpcConfigError(
                f"pump_model = {self.pump_model!r} is unknown; give one of "
                f"{', '.join(map(repr, PUMP_MODELS))} (docs/fidelity.md)")
        tau = self.pump_tau_s
        if (isinstance(tau, (bool, np.bool_)) or not isinstance(tau, numbers.Real)
                or not math.isfinite(tau) or not 1e-4 <= tau <= 10.0):
            raise PneumpcConfigError(
                f"pump_tau_s = {tau!r} must be a time constant in seconds within [1e-4, 10] "
                f"(the published motor settles in about 0.5 s, SPEC 2.6)")
        object.__setattr__(self, "pump_tau_s", float(tau))
        if not _is_int(self.pump_delay) or not 1 <= self.pump_delay <= 6:
            raise PneumpcConfigError(
                f"pump_delay = {self.pump_delay!r} must be an integer 1..6 [samples after the "
                f"pump command is in force]")
        object.__setattr__(self, "pump_delay", int(self.pump_delay))
        if not _is_int(self.predict_substeps) or not 1 <= self.predict_substeps <= 50:
            raise PneumpcConfigError(
                f"predict_substeps = {self.predict_substeps!r} must be an integer 1..50 "
                f"(1 = the literal explicit Euler at Ts)")
        object.__setattr__(self, "predict_substeps", int(self.predict_substeps))
        if self.friction_rule not in ("literal", "breakaway"):
            raise PneumpcConfigError(
                f"friction_rule = {self.friction_rule!r} is unknown; give 'literal' or 'breakaway'")
        sv = self.stick_velocity_m_s
        if (isinstance(sv, (bool, np.bool_)) or not isinstance(sv, numbers.Real)
                or not math.isfinite(sv) or not 0.0 <= sv <= 0.1):
            raise PneumpcConfigError(
                f"stick_velocity_m_s = {sv!r} must be a velocity in m/s within [0, 0.1]")
        object.__setattr__(self, "stick_velocity_m_s", float(sv))
        if self.delay is not None:
            if not _is_int(self.delay) or self.delay < 0:
                raise PneumpcConfigError(f"delay = {self.delay!r} must be None or an integer >= 0")
            object.__setattr__(self, "delay", int(self.delay))

    def replace(self, **changes: Any) -> "DVMPCConfig":
        """A copy with ``changes`` applied (validated again; Np re-derived unless given)."""
        if "Np" not in changes and ("Nm" in changes or "Ndelta" in changes):
            changes["Np"] = None
        unknown = sorted(set(changes) - {f.name for f in fields(self)})
        if unknown:
            raise PneumpcConfigError(_unknown_msg(unknown))
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "DVMPCConfig":
        """Build from a mapping; unknown keys are errors."""
        unknown = sorted(set(data) - {f.name for f in fields(cls)})
        if unknown:
            raise PneumpcConfigError(_unknown_msg(unknown))
        return cls(**dict(data))

    def to_dict(self) -> dict[str, Any]:
        """Plain ``dict`` of every field."""
        return dataclasses.asdict(self)


def _unknown_msg(unknown: list[str]) -> str:
    allowed = ", ".join(f.name for f in fields(DVMPCConfig))
    return f"unknown DVMPC config key(s) {', '.join(map(repr, unknown))}; allowed keys are: {allowed}"


#: DVMPC3P parameter studies on DPC (SPEC 6.2)
PTESTS: dict[str, dict[str, Any]] = {
    "PTest1": dict(Np=6, Nm=1, Ndelta=6, w_bi=1.0, w_v=0.0, w_p=0.0),
    "PTest2": dict(Np=6, Nm=2, Ndelta=3, w_bi=1.0, w_v=0.0, w_p=0.0),
    "PTest3": dict(Np=6, Nm=3, Ndelta=2, w_bi=0.7, w_v=0.0, w_p=0.0),
    "PTest4": dict(Np=9, Nm=3, Ndelta=3, w_bi=1.0, w_v=0.0, w_p=0.0),
    "PTest5": dict(Np=6, Nm=3, Ndelta=2, w_bi=0.45, w_v=1.7e-4, w_p=9.0e-5),
    "PTest6": dict(Np=9, Nm=3, Ndelta=3, w_bi=0.50, w_v=1.8e-3, w_p=1.3e-4),
}
#: DVMPC3V parameter studies on VC (SPEC 6.2)
VTESTS: dict[str, dict[str, Any]] = {
    "VTest1": dict(Np=6, Nm=1, Ndelta=6, w_i=1.0, w_v=0.0, w_cv=0.0),
    "VTest2": dict(Np=6, Nm=2, Ndelta=3, w_i=1.0, w_v=0.0, w_cv=0.0),
    "VTest3": dict(Np=6, Nm=3, Ndelta=2, w_i=1.0, w_v=0.0, w_cv=0.0),
    "VTest4": dict(Np=9, Nm=3, Ndelta=3, w_i=1.0, w_v=0.0, w_cv=0.0),
    "VTest5": dict(Np=6, Nm=3, Ndelta=2, w_i=1.0, w_v=1.0e-12, w_cv=4.0e-3),
    "VTest6": dict(Np=9, Nm=3, Ndelta=3, w_i=1.0, w_v=0.0, w_cv=1.5e-3),
}


def preset(name: str, *, variant: str = DEFAULT_VARIANT, **changes: Any) -> DVMPCConfig:
    """The published settings ``name`` (``"PTest1".."PTest6"``, ``"VTest1".."VTest6"``,
    case-insensitive) under reading ``variant``, optionally changed, e.g.
    ``preset("PTest5", Nm=5, Ndelta=3)``.

    ``variant`` (SPEC 17.3, D-WF6): ``"rig"`` (default, as ``pneumpc run``) adds the
    prediction keys of the calibrated reading (``controller.*`` of
    :data:`pneumpc.readings.CALIBRATED_CHANGES`: pump model, delay, friction rule);
    ``"literal"`` is the printed table alone (pneumpc 0.1.0). The published weights and
    horizons are never changed by a reading; ``changes`` apply last.
    """
    table = {k.lower(): v for k, v in {**PTESTS, **VTESTS}.items()}
    key = str(name).lower()
    if key not in table:
        raise PneumpcConfigError(
            f"unknown DVMPC preset {name!r}; choose one of {', '.join([*PTESTS, *VTESTS])}"
        )
    cfg = DVMPCConfig.from_dict({**table[key], **reading_changes(variant, "controller")})
    return cfg.replace(**changes) if changes else cfg
