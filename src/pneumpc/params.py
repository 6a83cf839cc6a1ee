"""Parameters of the rig and of its models, with the published defaults.

Every default of SPEC section 2 lives here, once, in a typed, immutable
dataclass. Each field carries its unit and its *source* in the field
metadata:

* ``given``      -- published by the research (SPEC tables);
* ``assumed``    -- not published; a defensible value chosen by us
  (see ``docs/assumptions.md``);
* ``calibrated`` -- not published; chosen so a published fact holds
  (see ``docs/assumptions.md`` and ``pneumpc.plant.calibration``).

``SystemParams`` groups all sections. It loads from and saves to TOML
(:func:`load_params`, :func:`save_params`), and every constructor validates
its values: an impossible value or an unknown key raises
:class:`~pneumpc.errors.PneumpcConfigError` naming the key, the value and
what is allowed.

All values are SI (Pa absolute, m, s, kg, K, W, J); motor speed is in RPM.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Iterable, Mapping

import tomli_w

from pneumpc.errors import PneumpcConfigError
from pneumpc.readings import DEFAULT_VARIANT, reading_changes

__all__ = [
    "Gas",
    "Geometry",
    "ValveParams",
    "ValveSet",
    "ARXParams",
    "PumpParams",
    "PumpSet",
    "FrictionParams",
    "Timing",
    "TankThresholds",
    "SystemParams",
    "DEFAULT_PARAMS",
    "reading_params",
    "VALVE_NAMES",
    "load_params",
    "save_params",
    "params_from_dict",
    "params_to_dict",
    "with_overrides",
    "field_info",
]

VALVE_NAMES: tuple[str, ...] = ("CV1", "CV2", "EV1", "EV2")
"""Valve names in the canonical index order used by compiled code."""


def _p(default: Any, unit: str, source: str, doc: str) -> Any:
    """A dataclass field with its unit, source and meaning in the metadata."""
    if isinstance(default, (list, tuple)):
        value = tuple(default)
        return field(default=value, metadata={"unit": unit, "source": source, "doc": doc})
    return field(default=default, metadata={"unit": unit, "source": source, "doc": doc})


def _sub(factory: Any, doc: str) -> Any:
    return field(default_factory=factory, metadata={"unit": "", "source": "", "doc": doc})


# --------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------


def _fail(obj: object, name: str, value: Any, allowed: str) -> None:
    section = type(obj).__name__
    raise PneumpcConfigError(
        f"{section}.{name} = {value!r} is not allowed: {allowed}."
    )


def _finite(obj: object, name: str) -> float:
    value = getattr(obj, name)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(obj, name, value, "it must be a number")
    if not math.isfinite(value):
        _fail(obj, name, value, "it must be finite")
    return float(value)


def _positive(obj: object, *names: str) -> None:
    for name in names:
        if _finite(obj, name) <= 0.0:
            _fail(obj, name, getattr(obj, name), "it must be > 0")


def _nonneg(obj: object, *names: str) -> None:
    for name in names:
        if _finite(obj, name) < 0.0:
            _fail(obj, name, getattr(obj, name), "it must be >= 0")


def _coeffs(obj: object, name: str, n: int | None = None) -> None:
    value = getattr(obj, name)
    if not isinstance(value, tuple):
        _fail(obj, name, value, "it must be a list of numbers")
    if n is not None and len(value) != n:
        _fail(obj, name, value, f"it must have exactly {n} coefficients, got {len(value)}")
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            _fail(obj, name, value, "every coefficient must be a finite number")


def _as_tuples(obj: object) -> None:
    """Frozen dataclasses: turn list inputs (e.g. from TOML) into tuples."""
    for f in fields(obj):  # type: ignore[arg-type]
        v = getattr(obj, f.name)
        if isinstance(v, list):
            object.__setattr__(obj, f.name, tuple(v))


# --------------------------------------------------------------------------
# sections
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class Gas:
    """Air and ambient constants (SPEC 2.1)."""

    K: float = _p(1.4, "-", "given", "ratio of specific heats of air")
    R: float = _p(287.0, "J/(kg K)", "given", "specific gas constant of air")
    T: float = _p(293.15, "K", "assumed", "air temperature in chambers and tank")
    T0: float = _p(293.15, "K", "assumed", "ISO 6358 reference temperature")
    T1: float = _p(293.15, "K", "assumed", "valve upstream temperature")
    P_atm: float = _p(101325.0, "Pa", "assumed", "atmospheric pressure (absolute)")
    rho0: float = _p(1.185, "kg/m^3", "assumed", "ISO 6358 reference air density at T0")
    n_tank: float = _p(
        1.0, "-", "calibrated",
        "polytropic index of the VC tank (1 = isothermal); K applies to the chambers",
    )

    def __post_init__(self) -> None:
        _positive(self, "R", "T", "T0", "T1", "P_atm", "rho0")
        if _finite(self, "K") <= 1.0:
            _fail(self, "K", self.K, "the ratio of specific heats must be > 1")
        if not 1.0 <= _finite(self, "n_tank") <= self.K:
            _fail(self, "n_tank", self.n_tank, f"a polytropic index must lie in [1, K = {self.K}]")


@dataclass(frozen=True)
class Geometry:
    """Cylinder, carriage, volumes and mass (SPEC 2.1).

    ``A_b`` is derived as ``A_a - A_rod``.
    """

    A_a: float = _p(math.pi * 0.012**2, "m^2", "given", "piston area, chamber A (24 mm bore)")
    A_rod: float = _p(math.pi * 0.003175**2, "m^2", "assumed", "rod area (6.35 mm rod)")
    L: float = _p(0.127, "m", "given", "stroke: travel of the carriage between the end stops")
    y_min: float = _p(0.0, "m", "given", "retracted hard stop y_a0 (SPEC 2.1 [resolved])")
    y_max: float = _p(0.12, "m", "given", "extended hard stop y_b0")
    V_a0: float = _p(5e-6, "m^3", "assumed", "dead volume of chamber A (tubes, fittings)")
    V_b0: float = _p(5e-6, "m^3", "assumed", "dead volume of chamber B (tubes, fittings)")
    V_t: float = _p(2.0e-3, "m^3", "given", "VC supply tank volume")
    V_t0: float = _p(1e-5, "m^3", "assumed", "dead volume of the tank tube")
    M: float = _p(1.0, "kg", "assumed", "moving mass (piston, rod, carriage, payload)")

    def __post_init__(self) -> None:
        _positive(self, "A_a", "A_rod", "L", "V_a0", "V_b0", "V_t", "V_t0", "M")
        _nonneg(self, "y_min")
        if self.A_rod >= self.A_a:
            _fail(self, "A_rod", self.A_rod, f"the rod area must be smaller than A_a = {self.A_a}")
        if _finite(self, "y_max") <= self.y_min:
            _fail(self, "y_max", self.y_max, f"it must be > y_min = {self.y_min}")
        if self.L <= self.y_max:
            _fail(self, "L", self.L, f"the stroke must exceed the travel limit y_max = {self.y_max}")

    @property
    def A_b(self) -> float:
        """Annular piston area of chamber B, ``A_a - A_rod`` [m^2]."""
        return self.A_a - self.A_rod


@dataclass(frozen=True)
class ValveParams:
    """One on/off valve: ISO 6358 flow (SPEC 2.4) and coil power (SPEC 2.5)."""

    c_choked: float = _p(2.64e-9, "m^3/(s Pa)", "given", "choked sonic conductance")
    c_unchoked: float = _p(2.34e-9, "m^3/(s Pa)", "given", "unchoked (subsonic) conductance")
    b: float = _p(0.50, "-", "given", "critical pressure ratio")
    power_W: float = _p(2.88, "W", "given", "steady-state coil power")

    def __post_init__(self) -> None:
        _positive(self, "c_choked", "c_unchoked")
        _nonneg(self, "power_W")
        b = _finite(self, "b")
        if not 0.0 < b < 1.0:
            _fail(self, "b", self.b, "the critical pressure ratio must lie in (0, 1)")


@dataclass(frozen=True)
class ValveSet:
    """The four valves of both circuits (SPEC 2.4, 2.5)."""

    CV1: ValveParams = _sub(lambda: ValveParams(2.64e-9, 2.34e-9, 0.50, 2.88), "charge valve of A")
    CV2: ValveParams = _sub(lambda: ValveParams(2.87e-9, 2.57e-9, 0.50, 4.56), "charge valve of B")
    EV1: ValveParams = _sub(lambda: ValveParams(3.35e-9, 2.00e-9, 0.54, 2.88), "exhaust valve of A")
    EV2: ValveParams = _sub(lambda: ValveParams(2.93e-9, 1.77e-9, 0.52, 2.64), "exhaust valve of B")
    coil_decay: float = _p(
        0.72, "-", "given", "per-sample decay of the coil power filter, exp(-Ts/30 ms)"
    )

    def __post_init__(self) -> None:
        d = _finite(self, "coil_decay")
        if not 0.0 <= d < 1.0:
            _fail(self, "coil_decay", self.coil_decay, "it must lie in [0, 1)")

    def by_name(self, name: str) -> ValveParams:
        """The valve called ``name`` ("CV1", "CV2", "EV1" or "EV2")."""
        key = str(name).upper()
        if key not in VALVE_NAMES:
            raise PneumpcConfigError(
                f"unknown valve {name!r}; choose one of {', '.join(VALVE_NAMES)}"
            )
        return getattr(self, key)


@dataclass(frozen=True)
class ARXParams:
    """Motor speed ARX model (SPEC 2.6), speed in RPM.

    ``n[k] = sum_i a[i] n[k-1-i] + sum_j b[j] u[k-delay-j]``
    """

    a: tuple[float, ...] = _p((1.7770, -0.7913), "-", "given", "autoregressive coefficients a1..a_na")
    b: tuple[float, ...] = _p((0.0143,), "-", "given", "input coefficients b0..b_{nb-1}")
    delay: int = _p(2, "samples", "given", "input delay")

    def __post_init__(self) -> None:
        _as_tuples(self)
        _coeffs(self, "a")
        _coeffs(self, "b")
        if len(self.a) < 1:
            _fail(self, "a", self.a, "at least one autoregressive coefficient is needed")
        if len(self.b) < 1:
            _fail(self, "b", self.b, "at least one input coefficient is needed")
        if isinstance(self.delay, bool) or not isinstance(self.delay, int) or self.delay < 0:
            _fail(self, "delay", self.delay, "it must be an integer >= 0")
        # poles: roots of z^na - a1 z^(na-1) - ... - a_na; a motor model must be stable
        import numpy as np

        poles = np.roots(np.concatenate([[1.0], -np.asarray(self.a, dtype=float)]))
        if poles.size and float(np.max(np.abs(poles))) >= 1.0:
            _fail(self, "a", list(self.a),
                  f"the ARX model must be stable (all poles inside the unit circle); "
                  f"its largest pole magnitude is {float(np.max(np.abs(poles))):.4g}")

    @property
    def dc_gain(self) -> float:
        """Steady-state gain ``sum(b) / (1 - sum(a))`` [-]."""
        return sum(self.b) / (1.0 - sum(self.a))


# Published pump polynomials (SPEC 2.6), term order 1, n, n^2, P, P^2, nP, n^2P, nP^2, n^2P^2.
PUMP_A_FLOW = (-1.74e-22, 2.34e-8, 8.82e-8, 1.04e-21, -1.04e-21, 2.57e-8, 5.66e-9, -5.76e-8, -4.57e-8)
PUMP_B_FLOW = (-4.06e-24, 5.78e-8, 5.00e-8, 2.75e-23, -3.10e-23, -8.80e-9, -5.77e-9, -2.25e-8, -1.52e-8)
PUMP_A_POWER = (-1.77e-24, 0.42, -0.11, 2.40e-23, 5.96e-24, 1.86, -0.48, -0.52, -0.36)
PUMP_B_POWER = (-5.88e-22, 0.26, 0.07, 3.80e-21, -1.43e-21, 2.52, -1.61, -1.38, 0.75)

# Calibrated normalisation bounds (docs/assumptions.md, pneumpc.models.pump.power_bound_for_peak).
N_MAX_RPM = 4700.0
P_MAX_PA = 500e3
POWER_MAX_W = 155.53466373319108  # pump A peaks at exactly 130 W over 0-4300 RPM, 101-450 kPa


@dataclass(frozen=True)
class PumpParams:
    """One VN-C4 piston pump with its brushed DC motor (SPEC 2.6)."""

    arx: ARXParams = _sub(ARXParams, "motor speed ARX")
    flow_coeffs: tuple[float, ...] = _p(PUMP_A_FLOW, "-", "given", "normalised mass-flow polynomial")
    power_coeffs: tuple[float, ...] = _p(PUMP_A_POWER, "-", "given", "normalised power polynomial")
    n_min: float = _p(0.0, "RPM", "assumed", "speed normalisation lower bound")
    n_max: float = _p(N_MAX_RPM, "RPM", "calibrated", "speed normalisation upper bound")
    P_min: float = _p(101325.0, "Pa", "assumed", "pressure normalisation lower bound")
    P_max: float = _p(P_MAX_PA, "Pa", "calibrated", "pressure normalisation upper bound")
    p_min: float = _p(0.0, "W", "assumed", "power normalisation lower bound")
    p_max: float = _p(POWER_MAX_W, "W", "calibrated", "power normalisation upper bound")
    speed_setpoint_rpm: float = _p(4300.0, "RPM", "given", "motor speed setpoint when the pump is on")
    stall_pressure: float = _p(530e3, "Pa", "given", "outlet pressure at which the pump stalls")

    def __post_init__(self) -> None:
        _as_tuples(self)
        _coeffs(self, "flow_coeffs", 9)
        _coeffs(self, "power_coeffs", 9)
        _positive(self, "speed_setpoint_rpm", "stall_pressure", "P_min")
        _nonneg(self, "p_min", "n_min")
        for lo, hi in (("n_min", "n_max"), ("P_min", "P_max"), ("p_min", "p_max")):
            if _finite(self, hi) <= _finite(self, lo):
                _fail(self, hi, getattr(self, hi), f"it must be > {lo} = {getattr(self, lo)}")


@dataclass(frozen=True)
class PumpSet:
    """Pump A (chamber A in DPC; the tank in VC) and pump B (chamber B in DPC)."""

    A: PumpParams = _sub(lambda: PumpParams(), "pump A")
    B: PumpParams = _sub(
        lambda: PumpParams(
            arx=ARXParams(a=(1.7790, -0.7994), b=(0.0204,), delay=2),
            flow_coeffs=PUMP_B_FLOW,
            power_coeffs=PUMP_B_POWER,
            stall_pressure=480e3,
        ),
        "pump B",
    )

    def by_name(self, name: str) -> PumpParams:
        """Pump ``"A"`` or ``"B"``."""
        key = str(name).upper()
        if key not in ("A", "B"):
            raise PneumpcConfigError(f"unknown pump {name!r}; choose 'A' or 'B'")
        return getattr(self, key)


@dataclass(frozen=True)
class FrictionParams:
    """Position-dependent friction fits (SPEC 2.7).

    ``static``: coefficients of y^2, y, 1 [N/m^2, N/m, N].
    ``dynamic_pos`` / ``dynamic_neg``: coefficients of y, v, y^2, y v, v^2, 1
    (SI units of N per the matching power of m and m/s).
    """

    static: tuple[float, ...] = _p((394.11, -1.08, 0.6), "N", "given", "static friction quadratic in y")
    dynamic_pos: tuple[float, ...] = _p(
        (-26.60, 18.83, 746.96, -1.96, 1.92, 0.50), "N", "given", "dynamic friction for v > 0"
    )
    dynamic_neg: tuple[float, ...] = _p(
        (-20.39, 9.37, -68.62, 53.61, -10.60, -0.73), "N", "given", "dynamic friction for v < 0"
    )

    def __post_init__(self) -> None:
        _as_tuples(self)
        _coeffs(self, "static", 3)
        _coeffs(self, "dynamic_pos", 6)
        _coeffs(self, "dynamic_neg", 6)


@dataclass(frozen=True)
class Timing:
    """Sampling and actuation delays (SPEC 3, 5.1)."""

    Ts: float = _p(0.01, "s", "given", "control period")
    d_sw: int = _p(1, "samples", "given", "software delay (read, solve, write)")
    d_hw: int = _p(1, "samples", "given", "hardware delay (valve drivers, solenoids)")
    encoder_resolution: float = _p(3.175e-6, "m", "given", "linear encoder resolution")
    pressure_filter_hz: float = _p(5.0, "Hz", "given", "RC filter corner of the pressure sensors")

    def __post_init__(self) -> None:
        _positive(self, "Ts", "encoder_resolution", "pressure_filter_hz")
        for name in ("d_sw", "d_hw"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                _fail(self, name, v, "it must be an integer number of samples >= 0")

    @property
    def delay(self) -> int:
        """Total actuation delay ``d = d_sw + d_hw`` [samples]."""
        return self.d_sw + self.d_hw


@dataclass(frozen=True)
class TankThresholds:
    """VC tank pre-charge target and pump hysteresis thresholds of S_p (SPEC 1).

    The parameters only; :class:`pneumpc.control.TankSupervisor` is the supervisor that
    applies them (the two had the same name before 0.3, DESIGN 6).
    """

    precharge_Pa: float = _p(200e3, "Pa", "given", "tank pressure reached before tracking starts")
    on_below_Pa: float = _p(150e3, "Pa", "given", "pump switches on when P_t falls below this")
    off_at_Pa: float = _p(200e3, "Pa", "given", "pump switches off when P_t reaches this")

    def __post_init__(self) -> None:
        _positive(self, "precharge_Pa", "on_below_Pa", "off_at_Pa")
        if self.off_at_Pa <= self.on_below_Pa:
            _fail(self, "off_at_Pa", self.off_at_Pa, f"it must be > on_below_Pa = {self.on_below_Pa}")


_SECTION_TYPES: dict[str, type] = {
    "gas": Gas, "geometry": Geometry, "valves": ValveSet, "pumps": PumpSet,
    "friction": FrictionParams, "timing": Timing, "tank": TankThresholds,
}


@dataclass(frozen=True)
class SystemParams:
    """Every parameter of SPEC 2 (and the timing of SPEC 3), grouped by section."""

    gas: Gas = _sub(Gas, "air and ambient constants")
    geometry: Geometry = _sub(Geometry, "cylinder geometry, volumes, mass")
    valves: ValveSet = _sub(ValveSet, "the four on/off valves")
    pumps: PumpSet = _sub(PumpSet, "the two pumps")
    friction: FrictionParams = _sub(FrictionParams, "friction fits")
    timing: Timing = _sub(Timing, "sampling and delays")
    tank: TankThresholds = _sub(TankThresholds, "VC tank supervisor")

    def __post_init__(self) -> None:
        for name, expected in _SECTION_TYPES.items():
            v = getattr(self, name)
            if not isinstance(v, expected):
                _fail(self, name, v, f"it must be a {expected.__name__} object")
        for name in ("CV1", "CV2", "EV1", "EV2"):
            if not isinstance(getattr(self.valves, name), ValveParams):
                _fail(self.valves, name, getattr(self.valves, name), "it must be a ValveParams object")
        for name in ("A", "B"):
            if not isinstance(getattr(self.pumps, name), PumpParams):
                _fail(self.pumps, name, getattr(self.pumps, name), "it must be a PumpParams object")
        # cross-section rules: the tank supervisor works between atmosphere and the
        # pump's stall pressure (SPEC 1, 2.6)
        p_atm, stall = self.gas.P_atm, self.pumps.A.stall_pressure
        t = self.tank
        if t.on_below_Pa <= p_atm:
            _fail(t, "on_below_Pa", t.on_below_Pa, f"it must be above atmosphere, gas.P_atm = {p_atm}")
        if not p_atm < t.precharge_Pa < stall:
            _fail(t, "precharge_Pa", t.precharge_Pa,
                  f"it must lie between gas.P_atm = {p_atm} and pump A's stall pressure "
                  f"pumps.A.stall_pressure = {stall}, or the pre-charge cannot finish")
        if t.off_at_Pa >= stall:
            _fail(t, "off_at_Pa", t.off_at_Pa,
                  f"it must be below pump A's stall pressure pumps.A.stall_pressure = {stall}")
        # static friction is a breakaway force magnitude: never negative on the travel
        c = self.friction.static
        g = self.geometry
        for y in (g.y_min + (g.y_max - g.y_min) * i / 100.0 for i in range(101)):
            if c[0] * y * y + c[1] * y + c[2] < 0.0:
                _fail(self.friction, "static", list(c),
                      f"F_s(y) must be >= 0 over [y_min, y_max]; it is negative at y = {y:.4g} m")


DEFAULT_PARAMS = SystemParams()
"""The published defaults of SPEC 2 with the calibrated pump bounds."""


# --------------------------------------------------------------------------
# dict / TOML conversion
# --------------------------------------------------------------------------


def params_to_dict(obj: Any) -> dict[str, Any]:
    """Nested plain-``dict`` form of a parameter dataclass (tuples become lists)."""
    out: dict[str, Any] = {}
    for f in fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            out[f.name] = params_to_dict(v)
        elif isinstance(v, tuple):
            out[f.name] = list(v)
        else:
            out[f.name] = v
    return out


def _build(cls: type, data: Mapping[str, Any], path: str, base: Any) -> Any:
    if not isinstance(data, Mapping):
        raise PneumpcConfigError(f"{path or 'parameters'} must be a table, got {data!r}")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        where = path or "the top level"
        raise PneumpcConfigError(
            f"unknown parameter key(s) {', '.join(repr(u) for u in unknown)} in {where}; "
            f"allowed keys are: {', '.join(known)}"
        )
    kwargs: dict[str, Any] = {}
    for name, f in known.items():
        current = getattr(base, name)
        if name not in data:
            kwargs[name] = current
            continue
        v = data[name]
        sub = f"{path}.{name}" if path else name
        if dataclasses.is_dataclass(current):
            kwargs[name] = _build(type(current), v, sub, current)
        elif isinstance(current, tuple):
            if not isinstance(v, (list, tuple)):
                raise PneumpcConfigError(f"{sub} = {v!r} must be a list of numbers")
            kwargs[name] = tuple(v)
        elif isinstance(current, int) and not isinstance(current, bool):
            if isinstance(v, float) and v.is_integer():
                v = int(v)
            kwargs[name] = v
        else:
            kwargs[name] = float(v) if isinstance(v, int) and not isinstance(v, bool) else v
    try:
        return cls(**kwargs)
    except PneumpcConfigError as exc:
        if not path:
            raise
        # name the section too: "ValveParams.b" alone does not say which valve
        raise PneumpcConfigError(f"{path}: {exc}") from None


def params_from_dict(data: Mapping[str, Any], base: SystemParams | None = None) -> SystemParams:
    """Build :class:`SystemParams` from a nested mapping, starting from ``base``.

    Keys absent from ``data`` keep the value of ``base`` (the defaults when
    ``base`` is None). Unknown keys raise :class:`PneumpcConfigError`.
    """
    return _build(SystemParams, data, "", base if base is not None else DEFAULT_PARAMS)


def load_params(path: str | Path, base: SystemParams | None = None) -> SystemParams:
    """Read parameters from a TOML file (missing keys keep ``base``/defaults)."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise PneumpcConfigError(f"parameter file {str(p)!r} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise PneumpcConfigError(f"parameter file {str(p)!r} is not valid TOML: {exc}") from None
    return params_from_dict(data, base)


def save_params(params: SystemParams, path: str | Path) -> None:
    """Write all parameters to a TOML file that :func:`load_params` reads back unchanged."""
    try:
        Path(path).write_text(tomli_w.dumps(params_to_dict(params)))
    except OSError as exc:
        raise PneumpcConfigError(
            f"cannot write the parameter file {str(path)!r}: {exc.strerror or exc}; "
            "choose a path in an existing, writable folder"
        ) from None


def _parse_scalar(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def with_overrides(
    params: SystemParams, overrides: Mapping[str, Any] | Iterable[str] | str
) -> SystemParams:
    """Return a copy with dotted-key overrides applied, e.g. ``{"geometry.M": 2.0}``.

    ``overrides`` is a mapping of dotted keys to values, or command-line
    ``"KEY=VALUE"`` strings (one string or a sequence of them, split at the
    first ``=``). String values are parsed as TOML literals (``"2.0"``,
    ``"[1, 2]"``, ``"nan"``); anything else stays a string and is rejected
    by validation.
    """
    if isinstance(overrides, str):
        overrides = [overrides]
    if not isinstance(overrides, Mapping):
        pairs: dict[str, Any] = {}
        for item in overrides:
            if not isinstance(item, str) or "=" not in item:
                raise PneumpcConfigError(
                    f"override {item!r} must have the form KEY=VALUE, e.g. geometry.M=2.0"
                )
            k, _, v = item.partition("=")
            pairs[k.strip()] = v.strip()
        overrides = pairs
    nested: dict[str, Any] = {}
    for key, value in overrides.items():
        parts = str(key).split(".")
        node = nested
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise PneumpcConfigError(f"override {key!r} conflicts with another override")
        node[parts[-1]] = _parse_scalar(value) if isinstance(value, str) else value
    return params_from_dict(nested, params)


def field_info(obj: Any, prefix: str = "") -> list[dict[str, Any]]:
    """Flat list of ``{key, value, unit, source, doc}`` for every leaf parameter."""
    rows: list[dict[str, Any]] = []
    for f in fields(obj):
        v = getattr(obj, f.name)
        key = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(v):
            rows.extend(field_info(v, key + "."))
        else:
            rows.append(
                {
                    "key": key,
                    "value": list(v) if isinstance(v, tuple) else v,
                    "unit": f.metadata.get("unit", ""),
                    "source": f.metadata.get("source", ""),
                    "doc": f.metadata.get("doc", ""),
                }
            )
    return rows


@functools.lru_cache(maxsize=8)
def reading_params(variant: str = DEFAULT_VARIANT) -> SystemParams:
    """The rig's parameters under reading ``variant`` (SPEC 10.2, 16, 17.3): :data:`DEFAULT_PARAMS`
    (the printed SPEC 2 values) with the ``params.*`` keys of that reading
    (:mod:`pneumpc.readings`; ``"rig"``, the default, is the calibrated twin: dead volumes and
    moving mass of D-K3). What the plants and controllers use when no ``params`` is given."""
    changes = reading_changes(variant, "params")
    return with_overrides(DEFAULT_PARAMS, changes) if changes else DEFAULT_PARAMS
