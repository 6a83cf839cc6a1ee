"""Component models of SPEC 2: pure, vectorised functions in SI units.

The names of SPEC 10.1 are re-exported here and are a stable contract:
:func:`valve_mass_flow`, :func:`pump_mass_flow`, :func:`pump_power`,
:func:`static_friction`, :func:`friction_force`.

Modules, one per physical topic:

* :mod:`pneumpc.models.valve`    -- ISO 6358 valve flow, coil power (2.4, 2.5)
* :mod:`pneumpc.models.pump`     -- motor ARX, pump flow and power (2.6)
* :mod:`pneumpc.models.friction`-- static, dynamic, stick-slip friction (2.7)
* :mod:`pneumpc.models.cylinder`-- volumes, chamber pressures, force, motion (2.1, 2.2)
* :mod:`pneumpc.models.tank`     -- VC tank, prediction and plant forms (2.3)
* :mod:`pneumpc.models.packed`   -- parameters as flat arrays for compiled code
"""

from pneumpc.models.cylinder import (
    acceleration,
    dpa_dt,
    dpb_dt,
    pneumatic_force,
    volume_a,
    volume_b,
)
from pneumpc.models.friction import dynamic_friction, friction_force, static_friction
from pneumpc.models.pump import (
    arx_simulate,
    arx_step,
    power_bound_for_peak,
    pump_mass_flow,
    pump_power,
)
from pneumpc.models.tank import tank_dpdt_plant, tank_dpdt_prediction, tank_mass_flow
from pneumpc.models.valve import (
    coil_power_step,
    iso6358_flow,
    valve_energy,
    valve_mass_flow,
    valve_power_trace,
)

__all__ = [
    "valve_mass_flow",
    "pump_mass_flow",
    "pump_power",
    "static_friction",
    "friction_force",
    "dynamic_friction",
    "iso6358_flow",
    "coil_power_step",
    "valve_power_trace",
    "valve_energy",
    "arx_step",
    "arx_simulate",
    "power_bound_for_peak",
    "volume_a",
    "volume_b",
    "dpa_dt",
    "dpb_dt",
    "pneumatic_force",
    "acceleration",
    "tank_mass_flow",
    "tank_dpdt_plant",
    "tank_dpdt_prediction",
]
