"""Position-dependent friction of cylinder and guide (SPEC 2.7).

The stick-slip rule here is the one the *controller's prediction* uses
("v = 0" means exactly zero, SPEC 2.7 [resolved]). The plant applies its
own Karnopp rule on top of the same force functions
(:mod:`pneumpc.plant`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from pneumpc.models._broadcast import broadcast_apply
from pneumpc.params import DEFAULT_PARAMS, FrictionParams

__all__ = [
    "static_friction_kernel",
    "dynamic_friction_kernel",
    "friction_force_kernel",
    "static_friction",
    "dynamic_friction",
    "friction_force",
]


@njit(cache=True)
def static_friction_kernel(y, c):  # pragma: no cover - compiled
    """Static (breakaway) friction ``F_s(y) = c0 y^2 + c1 y + c2`` [N] (SPEC 2.7)."""
    return c[0] * y * y + c[1] * y + c[2]


@njit(cache=True)
def dynamic_friction_kernel(y, v, pos, neg):  # pragma: no cover - compiled
    """Dynamic friction [N] for ``v != 0`` (SPEC 2.7).

    ``F_d = c0 y + c1 v + c2 y^2 + c3 y v + c4 v^2 + c5`` with the ``pos``
    coefficients for ``v > 0`` and ``neg`` for ``v < 0``; 0 at ``v == 0``.
    """
    if v > 0.0:
        c = pos
    elif v < 0.0:
        c = neg
    else:
        return 0.0
    return c[0] * y + c[1] * v + c[2] * y * y + c[3] * y * v + c[4] * v * v + c[5]


@njit(cache=True)
def friction_force_kernel(y, v, f_pneumatic, static, pos, neg):  # pragma: no cover - compiled
    """Friction force [N] with the stick-slip rule of SPEC 2.7.

    At ``v == 0`` friction balances the pneumatic force up to ``F_s(y)``
    (stuck) and is ``+-F_s(y)`` beyond it (breakaway); for ``v != 0`` the
    dynamic fit of the direction of motion applies. The result is
    subtracted in Newton's law.
    """
    if v == 0.0:
        fs = static_friction_kernel(y, static)
        if f_pneumatic >= fs:
            return fs
        if f_pneumatic <= -fs:
            return -fs
        return f_pneumatic
    return dynamic_friction_kernel(y, v, pos, neg)


@njit(cache=True)
def _static_loop(y, c, out):  # pragma: no cover
    for i in range(out.size):
        out[i] = static_friction_kernel(y[i], c)


@njit(cache=True)
def _dynamic_loop(y, v, pos, neg, out):  # pragma: no cover
    for i in range(out.size):
        out[i] = dynamic_friction_kernel(y[i], v[i], pos, neg)


@njit(cache=True)
def _force_loop(y, v, fp, static, pos, neg, out):  # pragma: no cover
    for i in range(out.size):
        out[i] = friction_force_kernel(y[i], v[i], fp[i], static, pos, neg)


def _fr(friction: FrictionParams | None) -> FrictionParams:
    return friction if friction is not None else DEFAULT_PARAMS.friction


def static_friction(y: Any, friction: FrictionParams | None = None) -> Any:
    """Static friction ``F_s(y)`` (SPEC 2.7, SPEC 10.1).

    Parameters
    ----------
    y : numeric
        Carriage position [m].
    friction : FrictionParams, optional
        Fits; published ones by default.

    Returns
    -------
    numeric
        Breakaway force magnitude [N].
    """
    return broadcast_apply(_static_loop, y, extra=(np.asarray(_fr(friction).static),))


def dynamic_friction(y: Any, v: Any, friction: FrictionParams | None = None) -> Any:
    """Dynamic friction ``F_dp`` (v > 0) or ``F_dn`` (v < 0) (SPEC 2.7).

    Parameters
    ----------
    y : numeric
        Carriage position [m].
    v : numeric
        Carriage velocity [m/s]; 0 gives 0.
    friction : FrictionParams, optional
        Fits; published ones by default.

    Returns
    -------
    numeric
        Friction force, subtracted in Newton's law [N].
    """
    f = _fr(friction)
    return broadcast_apply(
        _dynamic_loop, y, v, extra=(np.asarray(f.dynamic_pos), np.asarray(f.dynamic_neg))
    )


def friction_force(
    y: Any, v: Any, f_pneumatic: Any, friction: FrictionParams | None = None
) -> Any:
    """Friction force with the full stick-slip rule of SPEC 2.7 (SPEC 10.1).

    Parameters
    ----------
    y : numeric
        Carriage position [m].
    v : numeric
        Carriage velocity [m/s]; exactly 0 selects the static branch.
    f_pneumatic : numeric
        Pneumatic force ``F_p`` [N].
    friction : FrictionParams, optional
        Fits; published ones by default.

    Returns
    -------
    numeric
        ``F_f`` [N], subtracted in ``M yddot = F_p - F_f``.
    """
    f = _fr(friction)
    return broadcast_apply(
        _force_loop, y, v, f_pneumatic,
        extra=(np.asarray(f.static), np.asarray(f.dynamic_pos), np.asarray(f.dynamic_neg)),
    )
