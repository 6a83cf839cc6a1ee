"""The plant interface: what a simulated rig and a real rig both provide (SPEC 3, 4).

A plant is stepped at the control period ``Ts``. At sample ``t_k`` the
caller hands it the mode commanded at ``t_k`` (and, for VC, the pump
switch ``S_p``); the plant advances to ``t_{k+1}`` and returns the
measurement a real rig would deliver then. Actuation delays
(``Timing.d_sw + Timing.d_hw`` samples) are the plant's business: a mode
commanded at ``t_k`` is physically in force from ``t_k + d*Ts``.

Implementations: :class:`pneumpc.plant.DPCPlant`, :class:`pneumpc.plant.VCPlant`
(simulated digital twins); a hardware backend implements the same class.
"""

from __future__ import annotations

import abc
from typing import ClassVar

from pneumpc.params import SystemParams
from pneumpc.signals import Measurement  # defined in the neutral module (SPEC 13)

__all__ = ["Measurement", "Plant"]


class Plant(abc.ABC):
    """A DPC or VC rig, simulated or real, stepped at ``Ts``."""

    circuit: ClassVar[str]  # "DPC" or "VC"
    params: SystemParams

    @abc.abstractmethod
    def reset(self, **initial: float) -> Measurement:
        """Put the rig in its initial state and return the first measurement."""

    @abc.abstractmethod
    def step(self, mode: int, pump_on: bool = False) -> Measurement:
        """Command ``mode`` (1..5) and, for VC, the pump switch at ``t_k``;
        advance to ``t_{k+1}`` and return the measurement there."""

    @property
    @abc.abstractmethod
    def time(self) -> float:
        """Current time ``t_k`` [s]."""

    def measure(self) -> Measurement:
        """The measurement at the current sample ``t_k``, without stepping (additive
        member: backends that do not provide it raise ``NotImplementedError``).

        Simulated plants return the reading that :meth:`reset` or the last
        :meth:`step` returned; a real rig reads its sensors.
        """
        raise NotImplementedError(
            f"{type(self).__name__} does not implement Plant.measure(); read the "
            f"sensors there and return a Measurement at the current sample")

    @abc.abstractmethod
    def energy(self) -> dict[str, float]:
        """Electrical energy used since reset [J].

        Keys: ``pump_A``, ``pump_B``, ``CV1``, ``CV2``, ``EV1``, ``EV2``,
        and the sums ``pump``, ``valve``, ``system``.
        """

    @abc.abstractmethod
    def true_state(self) -> dict[str, float]:
        """The unmeasured truth (simulated plants; a real rig returns what it can).

        Keys at least: ``t`` [s], ``y`` [m], ``v`` [m/s], ``pa``, ``pb``,
        ``pt`` [Pa], ``n_a``, ``n_b`` [RPM].
        """
