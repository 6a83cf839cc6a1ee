"""Carriage motion with Karnopp-style stick-slip, for the friction experiment and its validation.

One sub-step of ``M yddot = F_p - F_f`` (SPEC 2.2, 2.7) with the plant's
rule of SPEC 2.7 [resolved]: a stuck carriage stays stuck until
``|F_p| > F_s(y)``; a moving one sticks when its velocity changes sign
while ``|F_p| < F_s(y)``; hard stops at ``y_min`` and ``y_max`` stop it.
Semi-implicit Euler (velocity first, then position).
"""

from __future__ import annotations

from numba import njit

from pneumpc.models.friction import dynamic_friction_kernel, static_friction_kernel


@njit(cache=True)
def mech_step(y, v, stuck, fp, h, M, y_min, y_max, static, pos, neg):  # pragma: no cover - compiled
    """Advance (y [m], v [m/s], stuck) by ``h`` [s] under pneumatic force ``fp`` [N]."""
    if stuck:
        fs = static_friction_kernel(y, static)
        if fp > fs and y < y_max:
            d = 1.0
        elif fp < -fs and y > y_min:
            d = -1.0
        else:
            return y, 0.0, True
        ff = dynamic_friction_kernel(y, d * 1e-12, pos, neg)
        a = (fp - ff) / M
        v_new = h * a
        if v_new * d <= 0.0:  # dynamic friction at 0+ exceeds the force: no slip
            return y, 0.0, True
    else:
        ff = dynamic_friction_kernel(y, v, pos, neg)
        a = (fp - ff) / M
        v_new = v + h * a
        if v_new * v <= 0.0:  # velocity changes sign within the sub-step
            fs = static_friction_kernel(y, static)
            if -fs < fp < fs:
                return y, 0.0, True
            if v_new == 0.0:
                v_new = 1e-9 if fp > 0 else -1e-9
    y_new = y + h * v_new
    if y_new <= y_min:
        return y_min, 0.0, True
    if y_new >= y_max:
        return y_max, 0.0, True
    return y_new, v_new, False
