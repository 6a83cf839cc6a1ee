"""Readings of the source: ``rig`` (the default) and ``literal`` (SPEC 5.3 [revised], 10.2, 11).

The source prints the controller and the component models, but not every
detail that decides how the published settings behave: how the actuation
delay stacks on the pump's ARX delay, the form of the pump model inside the
prediction, dead volumes, payload, leak, noise. The **literal** reading
takes the printed text at its word (the state of pneumpc 0.1.0); on the twin
five of the six published DPC settings then stall, which the rig never did
(SPEC 11). The **rig** reading is the configuration chosen by the fidelity
study (``studies/fidelity.toml``, ``docs/fidelity.md``) so that the
published settings behave as they did on the rig. Every key it changes, and
the source text it rests on, is listed in :data:`RIG_CHANGES` and recorded in
``docs/decisions.md`` (D-V entries). The published weights and horizons are
never changed by a variant.

A variant is a bundle of ordinary configuration keys: ``variant = "rig"``
sets each key of :data:`RIG_CHANGES` to its rig value, ``variant =
"literal"`` sets the same keys to the literal (0.1.0 default) values. It is
applied before every other key (so ``--variant literal --set KEY=VALUE``
changes the literal reading), and it is an ordinary key of studies.

This module is data only (DESIGN 2: no import circle); the functions that
apply a variant, :func:`pneumpc.experiments.config.apply_variant` and
:func:`~pneumpc.experiments.config.variant_values`, live with the configuration.
"""

from __future__ import annotations

from typing import Any, Mapping

__all__ = ["VARIANTS", "DEFAULT_VARIANT", "RIG_CHANGES"]

#: the variants, in the order the report shows them
VARIANTS: tuple[str, ...] = ("rig", "literal")
#: what ``pneumpc run`` / ``reproduce`` use when no ``--variant`` is given
DEFAULT_VARIANT = "rig"

#: the keys the rig reading changes, with their rig values (each one a D-V entry in
#: docs/decisions.md with the source text it rests on; chosen by studies/fidelity.toml)
RIG_CHANGES: Mapping[str, Any] = {
    # D-V1: the prediction's pump responds as the rig's prediction evidently did ("the
    # initial pump mass flow was relatively large for small steps"; PTest5/6 left M1 with
    # M2, SPEC 11): a first-order lag one sample after the command is in force, its time
    # constant chosen by studies/fidelity-tau.toml (the plant keeps the printed ARX)
    "controller.pump_model": "lag",
    "controller.pump_tau_s": 0.007,
    "controller.pump_delay": 1,
    # D-V2: the prediction sticks below 1 mm/s while the pneumatic force is below static
    # friction, as the plant does (SPEC 2.7 [resolved] revisited by the fidelity study)
    "controller.friction_rule": "breakaway",
    # D-V3: pressure sensors are not noise-free: 100 Pa std, the order of the source's
    # reported pressure-prediction errors (MEANAE 0.03-0.21 kPa, SPEC 2.6)
    "plant.noise_p": 100.0,
}
