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
from pneumpc.signals import OUTPUTS_OFF, Measurement, Outputs

__all__ = ["TwinRig", "TwinEvent", "REGISTERS", "N_REGISTERS", "encode_registers",
           "decode_registers", "NO_READING_U32", "NO_READING_I32"]

NO_READING_U32 = 0xFFFFFFFF
NO_READING_I32 = -(2 ** 31)

#: input-register map (function code 4, device id 1): name -> (address, words, type, scale, unit)
#: 32-bit values are two registers, high word first; value = raw * scale (SI)
REGISTERS: dict[str, tuple[int, int, str, float, str]] = {
    "k": (0, 2, "u32", 1.0, "twin sample counter since the session started [-]"),
    "y": (2, 2, "i32", 1e-9, "position, encoder-quantised [m] (raw: nm)"),
    "pa": (4, 2, "u32", 1.0, "chamber A pressure, absolute, RC-filtered [Pa]"),
    "pb": (6, 2, "u32", 1.0, "chamber B pressure, absolute, RC-filtered [Pa]"),
    "pt": (8, 2, "u32", 1.0, "tank pressure, absolute [Pa] (DPC: no reading)"),
    "n_a": (10, 2, "i32", 0.01, "motor speed, pump A [RPM] (raw: 0.01 RPM)"),
    "n_b": (12, 2, "i32", 0.01, "motor speed, pump B [RPM] (raw: 0.01 RPM)"),
    "e_pump_A": (14, 2, "u32", 1e-3, "pump A electrical energy since the session started [J] (raw: mJ)"),
    "e_pump_B": (16, 2, "u32", 1e-3, "pump B energy [J] (raw: mJ)"),
    "e_CV1": (18, 2, "u32", 1e-3, "CV1 coil energy [J] (raw: mJ)"),
    "e_CV2": (20, 2, "u32", 1e-3, "CV2 coil energy [J] (raw: mJ)"),
    "e_EV1": (22, 2, "u32", 1e-3, "EV1 coil energy [J] (raw: mJ)"),
    "e_EV2": (24, 2, "u32", 1e-3, "EV2 coil energy [J] (raw: mJ)"),
    "y_true": (26, 2, "i32", 1e-9, "twin diagnostics: true position [m] (raw: nm)"),
    "v_true": (28, 2, "i32", 1e-6, "twin diagnostics: true velocity [m/s] (raw: um/s)"),
    "status": (30, 1, "u16", 1.0, "bit 0 watchdog tripped since the last write, bit 1 a writer "
                                  "is active, bit 2 a fault is active"),
    "watchdog_trips": (31, 1, "u16", 1.0, "watchdog trips since the server started [-]"),
    "applied": (32, 1, "u16", 1.0, "outputs in force at the actuators, bit i = coil i (after "
                                   "delay and faults)"),
    "circuit": (33, 1, "u16", 1.0, "0 = DPC, 1 = VC"),
    "Ts": (34, 1, "u16", 1e-6, "sample period of the twin [s] (raw: us)"),
    "watchdog": (35, 1, "u16", 1e-3, "watchdog time-out [s] (raw: ms)"),
}
N_REGISTERS = 36


def _u32(v: float, scale: float) -> tuple[int, int]:
    if not math.isfinite(v):
        r = NO_READING_U32
    else:
        r = int(min(max(round(v / scale), 0), NO_READING_U32 - 1))
    return (r >> 16) & 0xFFFF, r & 0xFFFF


def _i32(v: float, scale: float) -> tuple[int, int]:
    if not math.isfinite(v):
        r = NO_READING_I32
    else:
        r = int(min(max(round(v / scale), NO_READING_I32 + 1), 2 ** 31 - 1))
    r &= 0xFFFFFFFF
    return (r >> 16) & 0xFFFF, r & 0xFFFF


def encode_registers(values: dict[str, float]) -> list[int]:
    """The :data:`N_REGISTERS` input registers for ``values`` (SI; missing or NaN = no reading)."""
    regs = [0] * N_REGISTERS
    for name, (addr, words, typ, scale, _) in REGISTERS.items():
        v = float(values.get(name, math.nan))
        if typ == "u32":
            regs[addr:addr + 2] = _u32(v, scale)
        elif typ == "i32":
            regs[addr:addr + 2] = _i32(v, scale)
        else:
            regs[addr] = int(round(v / scale)) & 0xFFFF if math.isfinite(v) else 0
    return regs


def decode_registers(regs: "list[int]") -> dict[str, float]:
    """SI values of the input registers (NaN where the rig has no reading)."""
    out: dict[str, float] = {}
    for name, (addr, words, typ, scale, _) in REGISTERS.items():
        if words == 2:
            raw = (int(regs[addr]) << 16) | int(regs[addr + 1])
            if typ == "u32":
                out[name] = math.nan if raw == NO_READING_U32 else raw * scale
            else:
                raw = raw - (1 << 32) if raw & 0x80000000 else raw
                out[name] = math.nan if raw == NO_READING_I32 else raw * scale
        else:
            out[name] = int(regs[addr]) * scale
    return out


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
