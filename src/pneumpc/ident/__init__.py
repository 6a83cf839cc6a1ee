"""System identification of the rig's component models from measured data (SPEC 8).

Each procedure returns a result object whose ``params`` is exactly the
structure the models consume (:class:`~pneumpc.params.ValveParams`,
:class:`~pneumpc.params.ARXParams`, :class:`~pneumpc.params.PumpParams`,
:class:`~pneumpc.params.FrictionParams`), so identify -> simulate ->
control is a straight line; ``to_dict()`` is the JSON report,
``to_params_dict()`` the matching section of ``SystemParams`` (TOML form,
loadable with :func:`pneumpc.params.load_params`), ``plot()`` the fit
against the data.

* :func:`fit_valve_pair` -- C_choked, C_unchoked, b of a charge and an exhaust valve
* :func:`fit_arx`        -- motor ARX orders, delay and coefficients
* :func:`fit_pump`       -- pump flow and power surfaces
* :func:`fit_friction`   -- static envelope and dynamic friction surfaces
* :func:`fit_twin`       -- calibrate twin configuration keys to a closed-loop log (SPEC 15)

:mod:`pneumpc.ident.experiments` simulates the identification experiments
of SPEC 6.4 to produce realistic data with known parameters.
"""

from pneumpc.ident.arx import ARXFit, fit_arx, fit_arx_orders, fit_percentage, k_step_predict
from pneumpc.ident.friction import FrictionFit, fit_friction
from pneumpc.ident.pump import PumpFit, fit_pump
from pneumpc.ident.twin import TwinFit, fit_twin
from pneumpc.ident.valve import ValveFit, ValvePairFit, fit_valve, fit_valve_pair

__all__ = [
    "fit_valve_pair",
    "fit_valve",
    "fit_arx",
    "fit_arx_orders",
    "k_step_predict",
    "fit_percentage",
    "fit_pump",
    "fit_friction",
    "fit_twin",
    "ValveFit",
    "ValvePairFit",
    "ARXFit",
    "PumpFit",
    "FrictionFit",
    "TwinFit",
]
