"""The rig's Modbus register map (SPEC 13): coils, input registers, their encoding.

The one definition both sides use: the Modbus client
(:class:`pneumpc.rig.io.ModbusIO`), the virtual rig's server
(:mod:`pneumpc.rig.server`) and ``pneumpc rig registers``. Coils 0-5 are the
outputs (0 CV1, 1 CV2, 2 EV1, 3 EV2, 4 pump A on, 5 pump B on; VC: 4 is the
tank pump); the sensors are input registers (function code 4, device id 1).
This is where a configurable map (SPEC 17) goes.
"""

from __future__ import annotations

import math

__all__ = ["REGISTERS", "N_REGISTERS", "N_COILS", "DEVICE_ID", "encode_registers",
           "decode_registers", "NO_READING_U32", "NO_READING_I32"]

#: Modbus device (unit) id of the rig
DEVICE_ID = 1
#: output coils 0..5 (SPEC 13 order: CV1, CV2, EV1, EV2, pump A, pump B)
N_COILS = 6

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
