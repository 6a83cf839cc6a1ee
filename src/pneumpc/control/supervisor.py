"""VC tank supervisor: pre-charge, then the 150/200 kPa pump hysteresis S_p (SPEC 1, 6.1).

The supervisor belongs to the circuit, not to the MPC: it reads the
*measured* tank pressure each sample and commands the pump switch. The
DVMPC3V prediction runs its own copy of the same hysteresis (SPEC 5.2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

from pneumpc.errors import SimulationError
from pneumpc.params import DEFAULT_PARAMS, TankSupervisor as TankSupervisorParams
from pneumpc.signals import Measurement

if TYPE_CHECKING:  # the supervisor needs no simulator at run time (DESIGN 1)
    from pneumpc.plant.base import Plant

__all__ = ["TankSupervisor", "PrechargeResult"]


@dataclass(frozen=True)
class PrechargeResult:
    """Outcome of :meth:`TankSupervisor.precharge`.

    Attributes
    ----------
    time_s : float
        Pre-charge duration [s].
    energy_J : float
        System electrical energy used by it [J] (``plant.energy()["system"]``).
    steps : int
        Samples stepped.
    measurement : Measurement
        The measurement at the end, where tracking starts.
    """

    time_s: float
    energy_J: float
    steps: int
    measurement: Measurement


class TankSupervisor:
    """Tank pre-charge and the pump hysteresis switch S_p of the VC circuit.

    Parameters
    ----------
    tank : pneumpc.params.TankSupervisor, optional
        Thresholds [Pa]: pre-charge target, switch-on below, switch-off at.
    max_precharge_s : float
        Give up pre-charging after this long [s] (a stalled or leaking pump).
    """

    def __init__(self, tank: TankSupervisorParams = DEFAULT_PARAMS.tank,
                 max_precharge_s: float = 120.0) -> None:
        self.tank = tank
        self.max_precharge_s = float(max_precharge_s)
        self.pump_on = False

    def reset(self, pump_on: bool = False) -> None:
        """Set the switch state (off after a pre-charge)."""
        self.pump_on = bool(pump_on)

    def update(self, pt_measured: float) -> bool:
        """S_p for this sample from the measured tank pressure [Pa]: on below
        ``on_below_Pa``, off at ``off_at_Pa`` or above, else unchanged."""
        if math.isfinite(pt_measured):
            if pt_measured < self.tank.on_below_Pa:
                self.pump_on = True
            elif pt_measured >= self.tank.off_at_Pa:
                self.pump_on = False
        return self.pump_on

    def precharge(self, plant: "Plant", meas: Measurement,
                  on_command: Callable[[Measurement, int, bool], None] | None = None
                  ) -> PrechargeResult:
        """Step ``plant`` with M1 and the pump on until the measured tank
        pressure reaches ``precharge_Pa`` (SPEC 1: before tracking starts).

        ``on_command(meas, mode, pump_on)``, if given, is called at every sample
        with the measurement and the command applied then (``1, True``), e.g.
        :meth:`DVMPCController.observe`, so a controller's memory of the applied
        inputs matches what is in the plant's delay line when tracking starts.

        Raises
        ------
        SimulationError
            If the target is not reached within ``max_precharge_s``.
        """
        Ts = plant.params.timing.Ts
        e0 = plant.energy()["system"]
        steps = 0
        limit = int(round(self.max_precharge_s / Ts))
        while not (meas.pt >= self.tank.precharge_Pa):
            if steps >= limit:
                raise SimulationError(
                    f"tank pre-charge did not reach {self.tank.precharge_Pa / 1e3:g} kPa within "
                    f"{self.max_precharge_s:g} s (last measured {meas.pt / 1e3:.1f} kPa); check "
                    f"the pump parameters or raise max_precharge_s",
                    last_good_state=meas,
                )
            if on_command is not None:
                on_command(meas, 1, True)
            meas = plant.step(1, True)
            steps += 1
        self.pump_on = False
        # a whole number of samples, rounded to 1 ns so 635 * 0.01 reads 6.35
        return PrechargeResult(time_s=round(steps * Ts, 9), energy_J=plant.energy()["system"] - e0,
                               steps=steps, measurement=meas)
