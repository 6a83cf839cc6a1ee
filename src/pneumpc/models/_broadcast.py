"""Broadcasting front doors for the compiled scalar kernels.

Each physical formula is written once, as a scalar ``numba.njit`` kernel
that the plant's sub-step loop and the controller's prediction call
directly. The public, user-facing functions take scalars, lists or arrays,
broadcast them with NumPy rules and map the same kernel over them, so
there is exactly one implementation of each equation.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np


def broadcast_apply(loop: Callable[..., None], *args: Any, extra: tuple = ()) -> Any:
    """Broadcast ``args`` to one shape and fill an output with ``loop``.

    ``loop(*flat_args, *extra, out)`` must be a compiled function that writes
    ``out[i]`` from the i-th element of each flat argument. Returns a Python
    float when every argument is a scalar, otherwise an array of the
    broadcast shape.
    """
    arrays = [np.asarray(a, dtype=np.float64) for a in args]
    b = np.broadcast_arrays(*arrays)
    shape = b[0].shape
    flat = [np.ascontiguousarray(x).reshape(-1) for x in b]
    out = np.empty(flat[0].size, dtype=np.float64)
    loop(*flat, *extra, out)
    if shape == ():
        return float(out[0])
    return out.reshape(shape)
