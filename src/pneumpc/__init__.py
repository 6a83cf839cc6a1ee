"""pneumpc: energy-saving position control of pneumatic actuators.

Component models (:mod:`pneumpc.models`), parameters with the published
defaults (:mod:`pneumpc.params`), digital-twin plants, discrete-valued MPC
controllers, experiments and identification. See ``../shared/SPEC.md``
section numbers cited throughout the code.
"""

from pneumpc._version import __version__
from pneumpc.errors import PneumpcConfigError, PneumpcError, PneumpcInputError, SimulationError
from pneumpc.params import DEFAULT_PARAMS, SystemParams, load_params, save_params

__all__ = [
    "__version__",
    "DEFAULT_PARAMS",
    "SystemParams",
    "load_params",
    "save_params",
    "PneumpcError",
    "PneumpcConfigError",
    "PneumpcInputError",
    "SimulationError",
]
