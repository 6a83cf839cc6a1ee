"""The ``rig`` section of an experiment: a real rig's safety settings (SPEC 17.2).

Used only by ``pneumpc rig run`` (:mod:`pneumpc.rig.runner`); the simulated
runs ignore it. The defaults change nothing for the published experiments:
no soft limits, a start check that the virtual rig at rest passes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pneumpc.errors import PneumpcConfigError

__all__ = ["RigOptions"]


@dataclass(frozen=True)
class RigOptions:
    """Safety settings of a run on a rig (SPEC 17.2; ``--set rig.KEY=VALUE``).

    Attributes
    ----------
    soft_limits_m : tuple of float
        ``[lo, hi]`` [m]: a measured position outside it puts every output
        off and stops the run (reason in metrics.json ``stopped``, the data
        kept); the setpoint must lie inside it. Empty (the default): no soft
        limits, only the hard stops.
    start_check : bool
        Before the run, check that every sensor reads a plausible value and
        that the carriage is at the setpoint's start (default true).
    start_tolerance_m : float
        Largest distance between the measured position and the setpoint at
        t = 0 that the start check accepts [m], > 0 and <= 0.1 (default 0.002).
    move_speed_m_s : float
        Speed of the setpoint ramp of ``--move-to-start`` [m/s], > 0.0001 and
        <= 0.5 (default 0.02).
    move_timeout_s : float
        ``--move-to-start`` gives up after this long, outputs off [s], > 0.1
        and <= 600 (default 15).
    """

    soft_limits_m: tuple[float, ...] = ()
    start_check: bool = True
    start_tolerance_m: float = 0.002
    move_speed_m_s: float = 0.02
    move_timeout_s: float = 15.0

    def __post_init__(self) -> None:
        lim = tuple(self.soft_limits_m)
        if lim:
            ok = len(lim) == 2 and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                       and math.isfinite(v) for v in lim) and lim[0] < lim[1]
            if not ok:
                raise PneumpcConfigError(
                    f"rig.soft_limits_m = {list(lim)!r} must be [lo, hi] in metres with lo < hi, "
                    f"e.g. [0.005, 0.11], or [] for none")
            object.__setattr__(self, "soft_limits_m", (float(lim[0]), float(lim[1])))
        if not isinstance(self.start_check, bool):
            raise PneumpcConfigError(f"rig.start_check = {self.start_check!r} must be true or false")
        for name, lo, hi in (("start_tolerance_m", 0.0, 0.1), ("move_speed_m_s", 1e-4, 0.5),
                             ("move_timeout_s", 0.1, 600.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo < v <= hi:
                unit = name.rsplit("_", 1)[1] if not name.endswith("m_s") else "m/s"
                raise PneumpcConfigError(f"rig.{name} = {v!r} must be a number in ({lo:g}, {hi:g}] "
                                         f"[{unit}]")

    def replace(self, **kw: object) -> "RigOptions":
        """A copy with ``kw`` changed (validated)."""
        import dataclasses

        return dataclasses.replace(self, **kw)
