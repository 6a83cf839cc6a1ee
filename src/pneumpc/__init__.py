"""pneumpc: energy-saving position control of pneumatic actuators.

Component models (:mod:`pneumpc.models`), parameters with the published
defaults (:mod:`pneumpc.params`), digital-twin plants, discrete-valued MPC
controllers, experiments and identification. "SPEC n.m" cited throughout
the code is section n.m of ``docs/reference.md`` in the repository.
"""

from pneumpc import _numba_cache

_numba_cache.install()  # numba's cache keyed by the kernels' source (before any kernel compiles)

from pneumpc._version import __version__  # noqa: E402
from pneumpc.errors import PneumpcConfigError, PneumpcError, PneumpcInputError, SimulationError  # noqa: E402
from pneumpc.params import DEFAULT_PARAMS, SystemParams, load_params, save_params  # noqa: E402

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
