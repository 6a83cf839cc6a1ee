"""VC tank supervisor: pre-charge target and the 150/200 kPa pump hysteresis S_p (SPEC 1, 6.1).

The supervisor belongs to the circuit, not to the MPC: it reads the
*measured* tank pressure each sample and commands the pump switch. The
DVMPC3V prediction runs its own copy of the same hysteresis (SPEC 5.2).

The pre-charge itself (M1, pump on, until the measured tank pressure reaches
``tank.precharge_Pa``) is a phase of :class:`pneumpc.loop.ControlLoop`, the
one place a sample is decided (DESIGN 1); this class only holds its
thresholds, its time limit and the switch state.
"""

from __future__ import annotations

import math

from pneumpc.params import DEFAULT_PARAMS, TankThresholds

__all__ = ["TankSupervisor"]


class TankSupervisor:
    """Tank pre-charge thresholds and the pump hysteresis switch S_p of the VC circuit.

    Parameters
    ----------
    tank : pneumpc.params.TankThresholds, optional
        Thresholds [Pa]: pre-charge target, switch-on below, switch-off at.
    max_precharge_s : float
        Give up pre-charging after this long [s] (a stalled or leaking pump).
    """

    def __init__(self, tank: TankThresholds = DEFAULT_PARAMS.tank,
                 max_precharge_s: float = 120.0) -> None:
        self.tank = tank
        self.max_precharge_s = float(max_precharge_s)
        self.pump_on = False

    def reset(self, pump_on: bool = False) -> None:
        """Set the switch state (off after a pre-charge)."""
        self.pump_on = bool(pump_on)

    def charged(self, pt_measured: float) -> bool:
        """True once the measured tank pressure [Pa] reached the pre-charge target
        (False for NaN: a missing reading never ends the pre-charge)."""
        return bool(pt_measured >= self.tank.precharge_Pa)

    def update(self, pt_measured: float) -> bool:
        """S_p for this sample from the measured tank pressure [Pa]: on below
        ``on_below_Pa``, off at ``off_at_Pa`` or above, else unchanged."""
        if math.isfinite(pt_measured):
            if pt_measured < self.tank.on_below_Pa:
                self.pump_on = True
            elif pt_measured >= self.tank.off_at_Pa:
                self.pump_on = False
        return self.pump_on
