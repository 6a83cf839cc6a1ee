"""Readings of the source: ``rig`` (default), ``rig-0.2`` and ``literal`` (SPEC 5.3 [revised], 10.2, 11, 16).

The data lives in the base layer, :mod:`pneumpc.readings` (so that the plants,
the controllers and :func:`pneumpc.control.preset` default to the default
reading, SPEC 17.3, D-WF6); this module keeps the names where 0.2 and 0.3 put them.
"""

from __future__ import annotations

from pneumpc.readings import (  # noqa: F401 - re-exported
    CALIBRATED_CHANGES, DEFAULT_VARIANT, READINGS, RIG_02_CHANGES, RIG_CHANGES, VARIANT_KEYS, VARIANTS,
    reading_changes,
)

__all__ = ["VARIANTS", "DEFAULT_VARIANT", "RIG_CHANGES", "RIG_02_CHANGES", "CALIBRATED_CHANGES",
           "READINGS", "VARIANT_KEYS", "reading_changes"]
