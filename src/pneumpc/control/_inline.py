"""The component kernels of :mod:`pneumpc.models`, compiled for inlining into the prediction.

The prediction calls each formula of SPEC 2 exactly as written in
:mod:`pneumpc.models` -- the *same Python source* -- but a call from one
compiled function into a separately compiled (and cached) kernel cannot be
inlined by LLVM, and every such call pays the full calling convention for
its array arguments (and a reference-count round trip for each slice):
~50-200 ns per call, i.e. most of the prediction's time. Here each kernel's
Python function is compiled again with ``numba.njit(inline="always")``
(Numba-IR inlining), with the kernels it calls itself replaced by their
inlined twins, so the whole step compiles to one straight piece of code
(docs/decisions.md D-C6). No formula is re-implemented: edit a formula in
:mod:`pneumpc.models` and this module picks it up.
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
    "iso6358_flow", "poly9", "pump_flow_kernel", "pump_power_kernel", "arx_step",
    "static_friction_kernel", "dynamic_friction_kernel", "friction_force_kernel",
    "tank_dpdt_prediction", "tank_mass_flow", "dpa_dt", "dpb_dt", "pneumatic_force",
    "acceleration",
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
poly9 = _inline(_pump.poly9)
pump_flow_kernel = _inline(_pump.pump_flow_kernel, poly9=poly9)
pump_power_kernel = _inline(_pump.pump_power_kernel, poly9=poly9)
arx_step = _inline(_pump.arx_step)
static_friction_kernel = _inline(_fr.static_friction_kernel)
dynamic_friction_kernel = _inline(_fr.dynamic_friction_kernel)
friction_force_kernel = _inline(_fr.friction_force_kernel,
                                static_friction_kernel=static_friction_kernel,
                                dynamic_friction_kernel=dynamic_friction_kernel)
tank_dpdt_prediction = _inline(_tank.tank_dpdt_prediction_nb)
tank_mass_flow = _inline(_tank.tank_mass_flow)
dpa_dt = _inline(_cyl.dpa_dt)
dpb_dt = _inline(_cyl.dpb_dt)
pneumatic_force = _inline(_cyl.pneumatic_force)
acceleration = _inline(_cyl.acceleration)
