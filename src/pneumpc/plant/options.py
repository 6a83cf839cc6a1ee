"""Options of the simulated plants: integrator, fidelity switches, mismatch knobs (SPEC 4).

Physical parameters of the rig live in :class:`pneumpc.params.SystemParams`;
``PlantOptions`` holds what only the *simulator* needs: the sub-step, the
plant-only physics (leakage, thermal model, laminar end-zone of the valve
flow), measurement noise and model-mismatch scale factors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

from pneumpc.errors import PneumpcConfigError
from pneumpc.params import _fail, _finite, _nonneg, _p, _positive
from pneumpc.readings import DEFAULT_VARIANT, reading_changes

__all__ = ["PlantOptions", "ROD_LEAK_CONDUCTANCE", "TANK_LEAK_CONDUCTANCE_STUDY", "reading_options"]

#: Rod-seal leak conductance of chamber B [m^3/(s Pa)] (assumed; docs/plant.md):
#: with all valves closed at Pb ~ 300 kPa and F_p at the friction limit the payload
#: creeps by stick-slip at ~30-100 um/s (measured, docs/plant.md).
ROD_LEAK_CONDUCTANCE = 5.0e-13

#: VC tank leak conductance used by the duty-cycle study [m^3/(s Pa)] (assumed;
#: docs/decisions.md, "Studies: tank leak"): the closed, isothermal 2 L tank (plus
#: tube) at 200 kPa then loses ~1.2 kPa per minute (time constant
#: (V_t + V_t0) / (R T rho0 C) ~ 2.8 h), a tight but real set of push-in fittings,
#: a pressure-sensor port and two valve seats. The plant default is 0 (no tank
#: leak), which keeps every earlier result.
TANK_LEAK_CONDUCTANCE_STUDY = 2.0e-12


@dataclass(frozen=True)
class PlantOptions:
    """Simulator options (all SI). Defaults give the standard digital twin."""

    sub_step_s: float = _p(0.5e-3, "s", "assumed",
                           "fixed RK4 sub-step; must divide Ts and be <= min(Ts, 1 ms)")
    speed_interpolation: str = _p("linear", "-", "assumed",
                                  "motor speed between samples: 'linear' or 'hold'")
    laminar_ratio: float = _p(0.999, "-", "assumed",
                              "ISO 6358 flow is linearised to 0 for p_low/p_high above this "
                              "(1.0 = pure ISO 6358)")
    choke_blend: float = _p(0.01, "-", "assumed",
                            "ISO 6358 choked/unchoked jump at r = b spread over b < r < b + this "
                            "(C1 smooth step); 0 keeps the SPEC 2.4 jump (located as an event)")
    rod_leak_conductance: float = _p(ROD_LEAK_CONDUCTANCE, "m^3/(s Pa)", "assumed",
                                     "chamber B rod-seal leak to atmosphere (0 = none)")
    rod_leak_b: float = _p(0.5, "-", "assumed", "critical pressure ratio of the rod-seal leak")
    tank_leak_conductance: float = _p(0.0, "m^3/(s Pa)", "assumed",
                                      "VC tank leak to atmosphere (fittings, sensor port), an "
                                      "ISO 6358 orifice like the rod leak; 0 = none (default). "
                                      "TANK_LEAK_CONDUCTANCE_STUDY is the duty-cycle study's value")
    tank_leak_b: float = _p(0.5, "-", "assumed", "critical pressure ratio of the tank leak")
    piston_leak_conductance: float = _p(0.0, "m^3/(s Pa)", "assumed",
                                        "piston-seal leak between A and B (0 = none)")
    piston_leak_b: float = _p(0.5, "-", "assumed", "critical pressure ratio of the piston leak")
    thermal: bool = _p(False, "-", "assumed",
                       "per-volume gas temperature with wall heat transfer (energy balance)")
    chamber_heat_transfer: float = _p(0.1, "W/K", "assumed",
                                      "wall heat-transfer coefficient x area, each chamber "
                                      "(thermal model; inf = isothermal)")
    tank_heat_transfer: float = _p(1.0, "W/K", "assumed",
                                   "wall heat-transfer coefficient x area, VC tank (thermal model)")
    stick_velocity: float = _p(1e-5, "m/s", "assumed",
                               "Karnopp threshold: below it (or on a sign change) the carriage "
                               "sticks while |F_p| < F_s")
    noise_y: float = _p(0.0, "m", "assumed", "std of Gaussian position noise (before quantisation)")
    noise_p: float = _p(0.0, "Pa", "assumed", "std of Gaussian pressure-sensor noise")
    noise_n: float = _p(0.0, "RPM", "assumed", "std of Gaussian motor-speed noise")
    pump_flow_scale: float = _p(1.0, "-", "assumed", "mismatch: factor on both pumps' mass flow")
    friction_scale: float = _p(1.0, "-", "assumed", "mismatch: factor on all friction forces")
    mass_scale: float = _p(1.0, "-", "assumed", "mismatch: factor on the moving mass M")
    valve_conductance_scale: float = _p(1.0, "-", "assumed",
                                        "mismatch: factor on the four valves' conductances")
    motor_time_scale: float = _p(1.0, "-", "assumed",
                                 "calibration (SPEC 16.1, 16.5): the plant's motor speed response "
                                 "runs this many times faster than the printed ARX (each pole z -> "
                                 "z^s, unit DC gain and the input delay kept); plausible 0.5-3")
    static_friction_scale: float = _p(1.0, "-", "assumed",
                                      "calibration (SPEC 16.1): factor on the static friction "
                                      "F_s(y), on top of friction_scale; plausible 0.5-1.5")
    dynamic_friction_scale: float = _p(1.0, "-", "assumed",
                                       "calibration (SPEC 16.1): factor on the dynamic friction "
                                       "F_dp, F_dn, on top of friction_scale; plausible 0.5-1.5")
    valve_extra_delay: int = _p(0, "samples", "assumed",
                                "calibration (SPEC 16.1): samples the valves act later than the "
                                "d_sw + d_hw the controller knows of; plausible 0-1")
    pump_extra_delay: int = _p(0, "samples", "assumed",
                               "calibration (SPEC 16.1): samples the pump speed setpoint acts later "
                               "than its path (pump_command_path) says; plausible 0-1")
    pump_command_path: str = _p("stacked", "-", "assumed",
                                "how the actuation delay applies to the pump speed setpoint: "
                                "'stacked' (through the valves' delay line, then the ARX delay; "
                                "literal) or 'direct' (the ARX delay counted from the command, "
                                "D-V1)")

    def __post_init__(self) -> None:
        _positive(self, "sub_step_s", "pump_flow_scale", "mass_scale",
                  "valve_conductance_scale", "motor_time_scale")
        _nonneg(self, "static_friction_scale", "dynamic_friction_scale")
        if not 0.25 <= self.motor_time_scale <= 4.0:
            _fail(self, "motor_time_scale", self.motor_time_scale,
                  "it must lie in [0.25, 4] (a motor 4x slower or faster than its fitted ARX)")
        for name in ("valve_extra_delay", "pump_extra_delay"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 5:
                _fail(self, name, v, "it must be a whole number of samples in 0..5")
        _nonneg(self, "rod_leak_conductance", "piston_leak_conductance", "tank_leak_conductance",
                "noise_y", "noise_p",
                "noise_n", "friction_scale", "stick_velocity")
        if self.sub_step_s > 1e-3 * (1 + 1e-12):
            _fail(self, "sub_step_s", self.sub_step_s,
                  "the plant integrates at >= 1 kHz (SPEC 4): use a sub-step <= 0.001 s")
        if self.pump_command_path not in ("stacked", "direct"):
            _fail(self, "pump_command_path", self.pump_command_path, "use 'stacked' or 'direct'")
        if self.speed_interpolation not in ("linear", "hold"):
            _fail(self, "speed_interpolation", self.speed_interpolation, "use 'linear' or 'hold'")
        cb = _finite(self, "choke_blend")
        if not 0.0 <= cb <= 0.1:
            _fail(self, "choke_blend", cb, "it must lie in [0, 0.1]")
        r = _finite(self, "laminar_ratio")
        if not 0.0 < r <= 1.0:
            _fail(self, "laminar_ratio", r, "it must lie in (0, 1]")
        for name in ("rod_leak_b", "piston_leak_b", "tank_leak_b"):
            b = _finite(self, name)
            if not 0.0 < b < 1.0:
                _fail(self, name, b, "a critical pressure ratio must lie in (0, 1)")
        if not isinstance(self.thermal, bool):
            _fail(self, "thermal", self.thermal, "it must be true or false")
        for name in ("chamber_heat_transfer", "tank_heat_transfer"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v) or v < 0:
                _fail(self, name, v, "it must be a number >= 0 (inf allowed: isothermal)")

    def replace(self, **changes: Any) -> "PlantOptions":
        """A copy with ``changes`` applied (unknown names raise PneumpcConfigError)."""
        known = {f.name for f in fields(self)}
        bad = sorted(set(changes) - known)
        if bad:
            raise PneumpcConfigError(
                f"unknown plant option(s) {', '.join(map(repr, bad))}; "
                f"allowed: {', '.join(sorted(known))}"
            )
        data = {f.name: getattr(self, f.name) for f in fields(self)}
        data.update(changes)
        return PlantOptions(**data)

    def steps_per_sample(self, Ts: float) -> int:
        """Number of sub-steps per control period; raises if ``sub_step_s`` does not fit ``Ts``."""
        h = self.sub_step_s
        if h > Ts * (1 + 1e-12):
            raise PneumpcConfigError(
                f"PlantOptions.sub_step_s = {h!r} s is larger than the control period "
                f"Ts = {Ts!r} s; choose a sub-step <= Ts that divides it (e.g. {Ts / 20:g})"
            )
        n = round(Ts / h)
        if n < 1 or abs(n * h - Ts) > 1e-9 * Ts:
            raise PneumpcConfigError(
                f"PlantOptions.sub_step_s = {h!r} s does not divide Ts = {Ts!r} s into whole "
                f"sub-steps; choose Ts/N, e.g. {Ts / max(1, round(Ts / h)):g}"
            )
        return int(n)


def reading_options(variant: str = DEFAULT_VARIANT) -> PlantOptions:
    """The simulator options of reading ``variant`` (SPEC 10.2, 16, 17.3): ``PlantOptions()``
    (the literal twin) with that reading's ``plant.*`` keys (:mod:`pneumpc.readings`; ``"rig"``,
    the default, is the calibrated twin). What the plants use when no ``options`` is given."""
    return PlantOptions().replace(**reading_changes(variant, "plant"))
