"""Carriage motion with Karnopp-style stick-slip, for the friction experiment and its validation.

One sub-step of ``M yddot = F_p - F_f`` (SPEC 2.2, 2.7), semi-implicit
Euler (velocity first, then position), hard stops at ``y_min`` and
``y_max``. Used by :func:`pneumpc.ident.experiments.simulate_friction_runs`
(the simple simulation, not the plant) and by the validation step of
:func:`pneumpc.ident.fit_friction`.

This is a second, simpler Karnopp implementation, and its stick rule is
**not** the plant's (``pneumpc.plant``, docs/decisions.md D-P3):

* breakaway: a stuck carriage moves when ``|F_p| > F_s(y)`` *and* one
  sub-step of ``(F_p - F_d(y, 0+-)) / M`` accelerates it in the direction
  of ``F_p``. For the published fits (``F_dp(y, 0+) > 0 > F_dn(y, 0-)``)
  that is the plant's threshold ``max(F_s, |F_d(y, 0+-)|)``; for fits with
  a dynamic friction of the wrong sign at 0+- it is not;
* sticking: a moving carriage sticks only when its velocity changes sign
  within a sub-step while ``|F_p| < F_s(y)``. The plant sticks when
  ``|F_p|`` is below ``max(F_s, |F_d(y, 0+-)|)`` at a reversal or when
  ``|v| < 1e-5 m/s``. Where ``F_s < |F_p| < |F_d(y, 0+-)|`` (y > 0.076 m
  for v > 0 with the published fits) the plant stays at rest, whereas this
  step chatters about v = 0 at the sub-step scale until ``|F_p|`` changes;
* reversals and stop contacts are detected at the sub-step (no event
  location inside an RK4 step as in the plant).

So data from the simple simulation and the fit's validation windows use
a slightly different stick rule from ``VCPlant``; the data sets made on
the plant (:func:`~pneumpc.ident.experiments.simulate_friction_runs_dvmpc`,
``simulate_friction_runs_plant``) use the plant's rule.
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
