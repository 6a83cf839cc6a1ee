"""DVMPC configuration: a frozen, validated dataclass, and the published tests (SPEC 6.2)."""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, fields
from typing import Any, Mapping

import numpy as np

from pneumpc.errors import PneumpcConfigError

__all__ = ["DVMPCConfig", "PTESTS", "VTESTS", "preset"]

_SOLVER_NAMES = ("bnb", "exhaustive", "oracle")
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
        Moves in the horizon (each one mode) [-].
    Ndelta : int
        Steps each move is held [samples].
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
    sensor_lag_compensation : bool
        Not in the source (default False, SPEC 5.2 as published): start the
        prediction from pressures with the sensors' first-order RC filter
        (corner ``timing.pressure_filter_hz``) inverted,
        ``p = (p_meas[k] - a p_meas[k-1]) / (1 - a)``, ``a = exp(-2 pi f Ts)``.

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
        if not isinstance(self.sensor_lag_compensation, bool):
            raise PneumpcConfigError(
                f"sensor_lag_compensation = {self.sensor_lag_compensation!r} must be True or False")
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


def preset(name: str, **changes: Any) -> DVMPCConfig:
    """The published settings ``name`` (``"PTest1".."PTest6"``, ``"VTest1".."VTest6"``,
    case-insensitive), optionally changed, e.g. ``preset("PTest5", Nm=5, Ndelta=3)``."""
    table = {k.lower(): v for k, v in {**PTESTS, **VTESTS}.items()}
    key = str(name).lower()
    if key not in table:
        raise PneumpcConfigError(
            f"unknown DVMPC preset {name!r}; choose one of {', '.join([*PTESTS, *VTESTS])}"
        )
    return DVMPCConfig.from_dict(table[key]).replace(**changes) if changes else DVMPCConfig.from_dict(table[key])
