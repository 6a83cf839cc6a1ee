"""The component kernels of :mod:`pneumpc.models`, compiled again for inlining into the plant.

A call from the compiled sub-step loop into a separately compiled (cached)
kernel cannot be inlined by LLVM and pays the full calling convention for
its array arguments (~50-200 ns per call), which dominated the plant's
time. Each kernel's *own Python source* is therefore compiled again with
``numba.njit(inline="always")`` (Numba-IR inlining), with the kernels it
calls bound to their inlined twins. No formula is re-implemented: editing
a formula in :mod:`pneumpc.models` changes the plant too. The same
technique serves the controllers' prediction (``pneumpc.control._inline``,
decision D-C6); it is repeated here so the plant does not depend on the
controller package.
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


def _inline(fn: Any, **nested: Any) -> Any:
    """``njit(inline="always")`` of ``fn``'s Python source, with the global names in
    ``nested`` (kernels it calls) bound to their inlined twins."""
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
volume_a_nb = _inline(_cyl.volume_a)
volume_b_nb = _inline(_cyl.volume_b)
dpa_dt_nb = _inline(_cyl.dpa_dt)
dpb_dt_nb = _inline(_cyl.dpb_dt)
pneumatic_force_nb = _inline(_cyl.pneumatic_force)
acceleration_nb = _inline(_cyl.acceleration)
