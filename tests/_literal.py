"""The plants, controllers and presets of the literal reading, for tests of the printed models.

Since SPEC 17.3 the Python API defaults to the default reading (``rig``, D-WF6); these
opt in to ``variant="literal"`` so hand values, conservation checks and controller tests
keep testing the published equations and settings (SPEC 2, 4, 5).
"""

from __future__ import annotations

from pneumpc.control import DVMPC3P as _DVMPC3P, DVMPC3V as _DVMPC3V, preset as _preset
from pneumpc.plant import DPCPlant as _DPCPlant, VCPlant as _VCPlant

__all__ = ["DPCPlant", "VCPlant", "DVMPC3P", "DVMPC3V", "preset"]


class DPCPlant(_DPCPlant):
    """:class:`pneumpc.plant.DPCPlant` of the literal reading."""

    def __init__(self, params=None, options=None, **kw):
        super().__init__(params, options, **{"variant": "literal", **kw})


class VCPlant(_VCPlant):
    """:class:`pneumpc.plant.VCPlant` of the literal reading."""

    def __init__(self, params=None, options=None, **kw):
        super().__init__(params, options, **{"variant": "literal", **kw})


class DVMPC3P(_DVMPC3P):
    """:class:`pneumpc.control.DVMPC3P` of the literal reading."""

    def __init__(self, config, params=None, **kw):
        super().__init__(config, params, **{"variant": "literal", **kw})


class DVMPC3V(_DVMPC3V):
    """:class:`pneumpc.control.DVMPC3V` of the literal reading."""

    def __init__(self, config, params=None, **kw):
        super().__init__(config, params, **{"variant": "literal", **kw})


def preset(name, **changes):
    """:func:`pneumpc.control.preset` of the literal reading."""
    return _preset(name, variant="literal", **changes)
