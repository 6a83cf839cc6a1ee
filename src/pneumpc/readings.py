"""Readings of the source: ``rig`` (default), ``rig-0.2`` and ``literal`` (SPEC 5.3 [revised], 10.2, 11, 16).

The source prints the controller and the component models, but not every
detail that decides how the published settings behave: how the actuation
delay stacks on the pump's ARX delay, the form of the pump model inside the
prediction, dead volumes, payload, leak, noise. The **literal** reading
takes the printed text at its word (the state of pneumpc 0.1.0); on the twin
five of the six published DPC settings then stall, which the rig never did
(SPEC 11). The **rig-0.2** reading (pneumpc 0.2's default) changes the
prediction so the published settings move, chosen by the fidelity study
(``studies/fidelity.toml``; D-V entries in ``docs/decisions.md``). The
**rig** reading (the default since 0.3) is the twin calibrated on every
published short-test number (SPEC 16; ``studies/calibrate.toml``,
``docs/fidelity.md``; D-K entries). The published weights and horizons are
never changed by a variant.

A variant is a bundle of ordinary configuration keys (:data:`READINGS`):
every variant sets every key of :data:`VARIANT_KEYS`, to its own value or,
where it lists none, to the literal (0.1.0 default) value. It is applied
before every other key (so ``--variant literal --set KEY=VALUE`` changes
the literal reading), and it is an ordinary key of studies.

This module is data only (DESIGN 2: no import circle), in the base layer so
that the Python API's building blocks default to the default reading as the
command line does (SPEC 17.3, D-WF6): :func:`pneumpc.control.preset`, the
plants (:func:`pneumpc.plant.make_plant`, ``DPCPlant``, ``VCPlant``) and the
DVMPC controllers take ``variant=`` (default :data:`DEFAULT_VARIANT`), and
:func:`reading_changes` gives one section's keys of a reading. The functions
that apply a variant to an experiment, :func:`pneumpc.experiments.config.apply_variant`
and :func:`~pneumpc.experiments.config.variant_values`, live with the
configuration; :mod:`pneumpc.experiments.variants` re-exports this module.
"""

from __future__ import annotations

from typing import Any, Mapping

__all__ = ["VARIANTS", "DEFAULT_VARIANT", "RIG_CHANGES", "RIG_02_CHANGES", "CALIBRATED_CHANGES",
           "READINGS", "VARIANT_KEYS", "reading_changes"]

#: the variants, in the order the report shows them
VARIANTS: tuple[str, ...] = ("rig", "rig-0.2", "literal")
#: what ``pneumpc run`` / ``reproduce`` use when no ``--variant`` is given
DEFAULT_VARIANT = "rig"

#: the keys the 0.2 rig reading changes, with their values (each one a D-V entry in
#: docs/decisions.md with the source text it rests on; chosen by studies/fidelity.toml);
#: ``--variant rig-0.2`` since 0.3
RIG_02_CHANGES: Mapping[str, Any] = {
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
    # the overshoot of a dwell that never settles, as 0.2 measured it (D-K6)
    "metrics.os_unsettled": "last",
}

#: the calibrated reading (SPEC 16, since 0.3): the keys chosen by ``make calibrate``
#: (studies/calibrate.toml) on the twelve published short tests, each a D-K entry in
#: docs/decisions.md with the source text it rests on and its plausible range
CALIBRATED_CHANGES: Mapping[str, Any] = {
    # the prediction (what the rig's controller could have known, SPEC 16.1)
    "controller.pump_model": "lag",          # D-V1, kept
    "controller.pump_tau_s": 0.01645120090245515,   # D-K5
    "controller.pump_delay": 1,              # D-V1, kept
    "controller.friction_rule": "literal",   # D-K5: the source's rule (SPEC 2.7)
    "controller.delay": 1,                   # D-K4: the prediction counts one delay step
    # the twin (SPEC 16.1); full precision: the cell count is sensitive to the last digits (D-K7)
    "plant.motor_time_scale": 1.75,          # D-K1: stage 1, the source's motor-fit table
    "plant.noise_n": 10.0,                   # D-K1
    "plant.noise_p": 100.0,                  # D-V3, kept
    "plant.static_friction_scale": 0.6717420382072271,   # D-K2
    "plant.dynamic_friction_scale": 0.6233548174459429,  # D-K2
    "plant.pump_flow_scale": 1.0104561946502262,   # D-K3
    "plant.valve_conductance_scale": 0.9855983320122385,  # D-K3
    "plant.rod_leak_conductance": 7.996987772797896e-13,  # D-K3 [m^3/(s Pa)]
    "plant.piston_leak_conductance": 6.199438398283951e-13,  # D-K3 [m^3/(s Pa)]
    "params.geometry.V_a0": 7.3220474988495474e-06,  # D-K3 [m^3]
    "params.geometry.V_b0": 4.592939376991754e-06,  # D-K3 [m^3]
    "params.geometry.M": 0.6410292026057655,    # D-K3 [kg], at the low edge of its range
    "metrics.os_unsettled": "none",          # D-K6: as the source's tables
}

#: every reading's keys and values; a key a reading does not list takes its literal value
READINGS: Mapping[str, Mapping[str, Any]] = {
    "rig": CALIBRATED_CHANGES,
    "rig-0.2": RIG_02_CHANGES,
    # the printed reading is pneumpc 0.1.0 bit for bit, its overshoot rule included (D-K6)
    "literal": {"metrics.os_unsettled": "last"},
}
#: every key some reading changes (a variant sets all of them)
VARIANT_KEYS: tuple[str, ...] = tuple(dict.fromkeys(k for r in READINGS.values() for k in r))
#: 0.2 name kept for scripts: the keys of the 0.2 rig reading
RIG_CHANGES = RIG_02_CHANGES


def reading_changes(variant: str, section: str) -> dict[str, Any]:
    """The keys reading ``variant`` sets under ``section`` (``"controller"``, ``"plant"``,
    ``"params"``, ``"metrics"``), without the section prefix: e.g.
    ``reading_changes("rig", "params")`` is ``{"geometry.V_a0": ..., "geometry.M": ...}``.
    Keys the reading does not list keep the dataclass defaults (the literal reading).

    Raises
    ------
    PneumpcConfigError
        An unknown ``variant``.
    """
    if variant not in READINGS:
        from pneumpc.errors import PneumpcConfigError

        raise PneumpcConfigError(
            f"variant = {variant!r} is unknown; choose one of {', '.join(map(repr, VARIANTS))} "
            "(SPEC 10.2, 16: 'rig' is the calibrated twin, the default; 'literal' the printed reading)")
    head = section + "."
    return {k[len(head):]: v for k, v in READINGS[variant].items() if k.startswith(head)}
