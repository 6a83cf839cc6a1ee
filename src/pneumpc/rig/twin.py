"""The digital twin as a rig: six outputs in, sensor readings out, watchdog, faults (SPEC 13).

:class:`TwinRig` wraps a simulated plant (:mod:`pneumpc.plant.simulated`)
and drives it *per output* (CV1, CV2, EV1, EV2, pump A, pump B), not per
mode, so actuator faults (a valve stuck open beside a closed one) and any
coil pattern a client writes can be played. It is stepped one period at a
time by its owner -- the in-process ``sim`` backend at each read, the
virtual rig's ticker thread in real time -- and never looks at a clock.

Delays. :class:`~pneumpc.plant.SimulatedPlant` puts ``d_sw + d_hw`` samples
between a commanded mode and its effect. Behind an I/O boundary the
software delay is real (the loop writes a decision at the next deadline), so
the twin applies the **hardware delay only**: the outputs sampled at the
start of a period reach the valves ``delay_samples`` periods later. The
in-process backend samples exactly at the loop's deadlines and uses
``delay_samples = d_hw`` (its runs equal ``pneumpc run``). The free-running
virtual rig holds each published reading for one period and samples the
coils once per period at a phase unrelated to the client's, which adds one
period of latency on its own (reading age plus sampling wait = Ts), so it
uses ``d_hw - 1`` (docs/decisions.md, D-R2).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pneumpc.rig.faults import Fault, apply_sensor_faults
# the register map lives in rig/registers.py (client and server import it from there);
# re-exported here for callers of 0.2
from pneumpc.rig.registers import (
    N_REGISTERS, NO_READING_I32, NO_READING_U32, REGISTERS, decode_registers, encode_registers,
)
from pneumpc.signals import OUTPUTS_OFF, Measurement, Outputs

__all__ = ["TwinRig", "TwinEvent", "REGISTERS", "N_REGISTERS", "encode_registers",
           "decode_registers", "NO_READING_U32", "NO_READING_I32"]

@dataclass
class TwinEvent:
    """Something the rig did on its own: ``kind`` ("watchdog", "fault-on", "fault-off",
    "session"), the twin sample ``k`` and the wall time ``wall_s`` [s] (owner's clock)."""

    kind: str
    k: int
    wall_s: float
    detail: str = ""


@dataclass
class _FaultState:
    held: dict[str, float] = field(default_factory=dict)
    active: set = field(default_factory=set)


class TwinRig:
    """A simulated rig behind six outputs (see the module docstring).

    Parameters
    ----------
    circuit : str
        "DPC" or "VC".
    params : SystemParams
        Rig parameters.
    options : PlantOptions, optional
        Simulator options.
    faults : sequence of Fault
        Faults to inject (times from the first write).
    delay_samples : int, optional
        Periods between sampling the outputs and their effect (default
        ``timing.d_hw``).
    seed : int
        Seed of the plant's measurement noise and of the fault noise.
    """

    def __init__(self, circuit: str, params: Any, options: Any = None, *,
                 faults: "tuple[Fault, ...] | list[Fault]" = (), delay_samples: int | None = None,
                 seed: int = 0) -> None:
        from pneumpc.plant import _kernel as kn
        from pneumpc.plant import make_plant

        self.circuit = circuit
        self.params = params
        self.plant = make_plant(circuit, params, options)
        self.Ts = float(params.timing.Ts)
        self.delay = int(params.timing.d_hw if delay_samples is None else delay_samples)
        if self.delay < 0:
            raise ValueError(f"delay_samples = {delay_samples!r} must be >= 0")
        self.faults = tuple(faults)
        self.seed = int(seed)
        self._kn = kn
        self._leak0 = float(self.plant._opts[kn.O_LEAK_C])
        # plant.pump_command_path = "direct" (D-V1): the pump setpoint bypasses the valves'
        # delay line and the ARX delay counts from the command. Behind the boundary the
        # command arrives d_sw samples late (the real software delay), so the twin's ARX
        # delay is the plant's minus d_sw.
        self._direct = bool(getattr(self.plant, "_direct", False))
        if self._direct:
            pk = self.plant._pk
            d_sw = int(params.timing.d_sw)
            if int(np.min(pk.arx_delay)) - d_sw < 1:
                raise ValueError(
                    f"the pump ARX delay {int(np.min(pk.arx_delay))} must exceed d_sw = {d_sw} "
                    f"for a rig with plant.pump_command_path = 'direct'")
            self.plant._pk = pk._replace(arx_delay=pk.arx_delay - d_sw)
        self.events: list[TwinEvent] = []
        self.reset()
        self.tick()       # load the compiled kernel now, not inside a real-time period
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> Measurement:
        """At rest again; the session clock restarts at the next first write."""
        p = self.plant
        meas = p.reset(seed=self.seed)
        p._opts[self._kn.O_LEAK_C] = self._leak0
        self._fifo: deque[Outputs] = deque([OUTPUTS_OFF] * self.delay)
        self._sampled = OUTPUTS_OFF          # coils sampled at the start of the next period
        self.coils = OUTPUTS_OFF             # as last written (or forced off by the watchdog)
        self.applied = OUTPUTS_OFF
        self.k = 0
        self.k_first: int | None = None      # twin sample of the first write
        self._fs = _FaultState()
        self._rng = np.random.default_rng(self.seed + 1)
        self.e0 = p.energy()
        self.reading = meas
        self.published = self._publish(meas)
        return self.published

    @property
    def fault_time(self) -> float:
        """Time since the first write [s] (NaN before it)."""
        return math.nan if self.k_first is None else (self.k - self.k_first) * self.Ts

    def write(self, outputs: Outputs) -> None:
        """The coils as a client wrote them (effective from the next sampling)."""
        if self.k_first is None:
            self.k_first = self.k
        self.coils = outputs

    def force_off(self) -> None:
        """Every coil off (watchdog, safe state)."""
        self.coils = OUTPUTS_OFF

    def active_faults(self) -> list[Fault]:
        """Faults acting now."""
        t = self.fault_time
        return [f for f in self.faults if math.isfinite(t) and f.active(t)]

    # ------------------------------------------------------------------ period
    def tick(self, wall_s: float = math.nan) -> Measurement:
        """Advance one period with the outputs sampled at its start; sample the coils for the
        next one; return the reading published at the new sample."""
        kn = self._kn
        p = self.plant
        t = self.fault_time
        active = [f for f in self.faults if math.isfinite(t) and f.active(t)]
        names = {f.spec for f in active}
        for f in self.faults:
            if f.spec in names and f.spec not in self._fs.active:
                self.events.append(TwinEvent("fault-on", self.k, wall_s, f.spec))
            elif f.spec not in names and f.spec in self._fs.active:
                self.events.append(TwinEvent("fault-off", self.k, wall_s, f.spec))
        self._fs.active = names
        # outputs in force during this period: sampled `delay` periods ago
        self._fifo.append(self._sampled)
        o = self._fifo.popleft()
        bits = list(o.as_tuple())
        if self._direct:         # pumps follow the coils sampled now (their delay is the ARX's)
            bits[4], bits[5] = self._sampled.pump_a, self._sampled.pump_b
        leak = self._leak0
        for f in active:
            if f.kind in ("stuck-open", "stuck-closed"):
                bits[("CV1", "CV2", "EV1", "EV2").index(f.target)] = f.kind == "stuck-open"
            elif f.kind == "pump-fail":
                bits[4 if f.target == "A" else 5] = False
            elif f.kind == "leak":
                leak = self._leak0 * f.value
        self.applied = Outputs(*bits)
        p._opts[kn.O_LEAK_C] = leak
        nxt = self._fifo[0] if (self._fifo and not self._direct) else None
        self._advance(self.applied, nxt)
        meas = p._measure() if hasattr(p, "_measure") else p.measure()
        p._meas = meas
        self.reading = meas
        self.k += 1
        self._sampled = self.coils
        self.published = self._publish(meas)
        return self.published

    def _speeds(self, o: Outputs) -> tuple[float, float]:
        n_a, n_b = self.plant._n_set
        if self.circuit == "DPC":
            return (n_a if o.pump_a else 0.0, n_b if o.pump_b else 0.0)
        return (n_a if o.pump_a else 0.0, 0.0)

    def _advance(self, o: Outputs, nxt: Outputs | None) -> None:
        """One period of the plant with these outputs in force (SimulatedPlant.step, per output)."""
        from pneumpc.errors import SimulationError

        kn = self._kn
        p = self.plant
        u_a, u_b = self._speeds(o)
        u_na, u_nb = self._speeds(nxt) if nxt is not None else (math.nan, math.nan)
        x = p._x
        p._x_prev[:] = x
        pk = p._pk
        status = kn.advance_period(
            x, p._n_hist, p._u_hist, u_a, u_b, u_na, u_nb,
            int(o.cv1), int(o.cv2), int(o.ev1), int(o.ev2),
            p._coil, p._e_valve, pk.gas, pk.geom, pk.valves, pk.coil_decay,
            pk.pump_flow, pk.pump_power, pk.pump_bounds, pk.arx_a, pk.arx_b, pk.arx_delay,
            pk.fr_static, pk.fr_pos, pk.fr_neg, pk.Ts, p._opts, p.n_sub, p.sub_step, p._x_fail,
        )
        if status != kn.OK:
            raise SimulationError(f"the twin blew up at sample {self.k} with outputs {o}")
        p._k += 1

    # ------------------------------------------------------------------ sensors
    def _publish(self, meas: Measurement) -> Measurement:
        """The reading with the sensor faults acting now."""
        return apply_sensor_faults(meas, self.fault_time, self.faults, self._fs.held, self._rng)

    def energy(self) -> dict[str, float]:
        """Energy since the last reset [J] (the plant's meters)."""
        e = self.plant.energy()
        return {k: e[k] - self.e0[k] for k in e}

    def truth(self) -> dict[str, float]:
        """True position [m] and velocity [m/s] now."""
        s = self.plant.true_state()
        return {"y": float(s["y"]), "v": float(s["v"])}

    def register_values(self, *, status: int = 0, trips: int = 0,
                        watchdog_s: float = math.nan) -> dict[str, float]:
        """The values of the input registers (SI) for :func:`encode_registers`."""
        m = self.published
        e = self.energy()
        tr = self.truth()
        applied = sum(int(b) << i for i, b in enumerate(self.applied.as_tuple()))
        return {
            "k": float(self.k), "y": m.y, "pa": m.pa, "pb": m.pb, "pt": m.pt,
            "n_a": m.n_a, "n_b": m.n_b,
            "e_pump_A": e["pump_A"], "e_pump_B": e["pump_B"], "e_CV1": e["CV1"],
            "e_CV2": e["CV2"], "e_EV1": e["EV1"], "e_EV2": e["EV2"],
            "y_true": tr["y"], "v_true": tr["v"],
            "status": float(status | (4 if self._fs.active else 0)), "watchdog_trips": float(trips),
            "applied": float(applied), "circuit": 0.0 if self.circuit == "DPC" else 1.0,
            "Ts": self.Ts, "watchdog": watchdog_s,
        }
