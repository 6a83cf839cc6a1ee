"""Plant simulators (digital twins of the DPC and VC rigs) and the plant interface (SPEC 3, 4).

* :class:`Plant`, :class:`Measurement` -- the interface a simulated or a real
  rig implements (:mod:`pneumpc.plant.base`);
* :class:`DPCPlant`, :class:`VCPlant` -- the simulated rigs, configured by
  :class:`PlantOptions` (:mod:`pneumpc.plant.simulated`, :mod:`pneumpc.plant.options`);
* :func:`run_open_loop` -- drive a plant with a fixed mode schedule
  (:mod:`pneumpc.plant.openloop`);
* :mod:`pneumpc.plant.calibration` -- the VC tank pre-charge calibration (SPEC 2.6).
"""

from pneumpc.plant.base import Measurement, Plant
from pneumpc.plant.options import ROD_LEAK_CONDUCTANCE, PlantOptions, reading_options
from pneumpc.readings import DEFAULT_VARIANT
from pneumpc.plant.simulated import DPCPlant, SimulatedPlant, VCPlant

__all__ = [
    "Plant",
    "Measurement",
    "PlantOptions",
    "reading_options",
    "ROD_LEAK_CONDUCTANCE",
    "SimulatedPlant",
    "DPCPlant",
    "VCPlant",
    "make_plant",
    "run_open_loop",
    "parse_schedule",
    "OpenLoopResult",
]


def make_plant(circuit: str, params=None, options=None, *, seed: int | None = 0,
               variant: str = DEFAULT_VARIANT):
    """``DPCPlant`` or ``VCPlant`` by name ("DPC" / "VC", case-insensitive); ``seed`` is the
    measurement-noise seed of :meth:`~pneumpc.plant.simulated.SimulatedPlant.reset`.
    ``params`` / ``options`` left out are those of reading ``variant`` (default ``"rig"``, as
    ``pneumpc run``; ``variant="literal"`` for the printed models, SPEC 17.3)."""
    from pneumpc.errors import PneumpcConfigError

    c = str(circuit).upper()
    cls = {"DPC": DPCPlant, "VC": VCPlant}.get(c)
    if cls is None:
        raise PneumpcConfigError(f"unknown circuit {circuit!r}; choose 'DPC' or 'VC'")
    return cls(params, options, seed=seed, variant=variant)


def __getattr__(name):  # lazy: open-loop tools pull in pandas/matplotlib
    if name in ("run_open_loop", "parse_schedule", "OpenLoopResult"):
        from pneumpc.plant import openloop

        return getattr(openloop, name)
    raise AttributeError(f"module 'pneumpc.plant' has no attribute {name!r}")
