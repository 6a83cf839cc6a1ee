"""The component kernels of :mod:`pneumpc.models`, compiled again for inlining.

The plant's sub-step loop and the controllers' prediction call each formula
of SPEC 2 exactly as written in :mod:`pneumpc.models` -- the *same Python
source*. But a call from one compiled function into a separately compiled
(and cached) kernel cannot be inlined by LLVM, and every such call pays the
full calling convention for its array arguments (~50-200 ns per call),
which dominated both hot loops. Here each kernel's Python function is
compiled again with ``numba.njit(inline="always")`` (Numba-IR inlining),
with the kernels it calls itself bound to their inlined twins, so a caller
compiles to one straight piece of code (docs/decisions.md D-C6, D-P6).
No formula is re-implemented: edit one in :mod:`pneumpc.models` and both
hot loops pick it up.

Caching: numba's own on-disk cache of a *caller* is keyed on the caller's
source file only, not on the model files inlined into it. pneumpc therefore
keys the cache of all its kernels by a hash of every numba-using source file
(:mod:`pneumpc._numba_cache`, installed by ``import pneumpc``): editing a
formula in :mod:`pneumpc.models` recompiles the plant and the prediction on
their next call, with nothing to touch or delete.
"""

from __future__ import annotations

import types
from typing import Any

from numba import njit

from pneumpc.models import cylinder as _cyl
from pneumpc.models import friction as _fr
from pneumpc.models import pump as _pump
from pneumpc.models import tank as _tank
from pneumpc.models import valve as _valve

__all__ = [
    "iso6358_flow", "coil_power_step", "poly9", "pump_flow_kernel", "pump_power_kernel",
    "arx_step", "static_friction_kernel", "dynamic_friction_kernel", "friction_force_kernel",
    "tank_dpdt_plant_nb", "tank_dpdt_prediction_nb", "tank_mass_flow_nb", "volume_a_nb",
    "volume_b_nb", "dpa_dt_nb", "dpb_dt_nb", "pneumatic_force_nb", "acceleration_nb",
]


def _inline(fn: Any, **nested: Any) -> Any:
    """``njit(inline="always")`` of ``fn`` (a dispatcher or a Python function), with the
    global names in ``nested`` (kernels it calls) bound to their inlined twins."""
    py = getattr(fn, "py_func", fn)
    glb = dict(py.__globals__)
    glb.update(nested)
    clone = types.FunctionType(py.__code__, glb, py.__name__, py.__defaults__, py.__closure__)
    clone.__doc__ = py.__doc__
    return njit(inline="always")(clone)


iso6358_flow = _inline(_valve.iso6358_flow)
coil_power_step = _inline(_valve.coil_power_step)
poly9 = _inline(_pump.poly9)
pump_flow_kernel = _inline(_pump.pump_flow_kernel, poly9=poly9)
pump_power_kernel = _inline(_pump.pump_power_kernel, poly9=poly9)
arx_step = _inline(_pump.arx_step)
static_friction_kernel = _inline(_fr.static_friction_kernel)
dynamic_friction_kernel = _inline(_fr.dynamic_friction_kernel)
friction_force_kernel = _inline(_fr.friction_force_kernel,
                                static_friction_kernel=static_friction_kernel,
                                dynamic_friction_kernel=dynamic_friction_kernel)
tank_dpdt_plant_nb = _inline(_tank.tank_dpdt_plant)
tank_dpdt_prediction_nb = _inline(_tank.tank_dpdt_prediction_nb)
tank_mass_flow_nb = _inline(_tank.tank_mass_flow)
volume_a_nb = _inline(_cyl.volume_a)
volume_b_nb = _inline(_cyl.volume_b)
dpa_dt_nb = _inline(_cyl.dpa_dt)
dpb_dt_nb = _inline(_cyl.dpb_dt)
pneumatic_force_nb = _inline(_cyl.pneumatic_force)
acceleration_nb = _inline(_cyl.acceleration)
