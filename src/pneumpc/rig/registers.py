"""The rig's Modbus register map (SPEC 13, 17.2): coils, input registers, their encoding.

The one definition both sides use: the Modbus client
(:class:`pneumpc.rig.io.ModbusIO`), the virtual rig's server
(:mod:`pneumpc.rig.server`) and ``pneumpc rig registers``.

:class:`RegisterMap` is the configurable map of SPEC 17.2 (``--map FILE``, a
TOML file; :func:`load_map`, :func:`map_to_toml`): the device (unit) id, a
table per sensor (``type`` int16/uint16/int32/uint32/float32, ``address``,
``words``, word ``order`` big/little, ``scale`` and ``offset`` with
``SI = raw * scale + offset``), a table per output with its coil
``address``, and optionally an emergency-stop input (a discrete input, a
coil or a bit of an input register, with its active level).
:data:`DEFAULT_MAP` is the virtual rig's fixed layout of SPEC 13: coils
0-5 are the outputs (0 CV1, 1 CV2, 2 EV1, 3 EV2, 4 pump A on, 5 pump B on;
VC: 4 is the tank pump); the sensors are input registers (function code 4,
device id 1), 32-bit values high word first. ``pneumpc rig registers
--export map.toml`` writes it.
"""

from __future__ import annotations

import math
import struct
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from pneumpc.errors import PneumpcConfigError

__all__ = ["REGISTERS", "N_REGISTERS", "N_COILS", "DEVICE_ID", "encode_registers",
           "decode_registers", "NO_READING_U32", "NO_READING_I32", "RegisterMap", "SensorRegister",
           "EStopInput", "DEFAULT_MAP", "load_map", "map_from_dict", "map_to_toml", "TYPES",
           "SIGNALS", "OUTPUT_KEYS"]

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

#: register types of a map: name -> (words, struct code, no-reading raw value)
TYPES: dict[str, tuple[int, str, Any]] = {
    "int16": (1, "h", -(2 ** 15)),
    "uint16": (1, "H", 0xFFFF),
    "int32": (2, "i", NO_READING_I32),
    "uint32": (2, "I", NO_READING_U32),
    "float32": (2, "f", math.nan),
}
_SHORT = {"u32": "uint32", "i32": "int32", "u16": "uint16"}
#: the signals a map can give (name -> meaning); SI after scale and offset
SIGNALS: dict[str, str] = {name: doc for name, (_, _, _, _, doc) in REGISTERS.items()}
#: the six outputs in SPEC 13 coil order (the keys of a map's ``[outputs]``)
OUTPUT_KEYS = ("CV1", "CV2", "EV1", "EV2", "pump_A", "pump_B")
#: sensors every map needs; the circuit adds pt (VC) or n_a, n_b (DPC)
_REQUIRED = ("y", "pa", "pb")
_ESTOP_SOURCES = ("discrete_input", "coil", "input_register")


@dataclass(frozen=True)
class SensorRegister:
    """One signal in input registers (function code 4).

    Attributes
    ----------
    name : str
        The signal (a key of :data:`SIGNALS`).
    type : str
        ``int16``, ``uint16``, ``int32``, ``uint32`` or ``float32``.
    address : int
        First register (0-based protocol address).
    words : int
        Registers it occupies (1 for 16-bit types, 2 for 32-bit ones).
    order : str
        Word order of a 32-bit value: ``big`` (high word first) or ``little``.
    scale : float
        SI units per raw count ([m], [Pa], [RPM], [J], [s] per count).
    offset : float
        Added after scaling, in SI units: ``SI = raw * scale + offset``.
    doc : str
        What it is (informational).
    """

    name: str
    type: str
    address: int
    words: int
    order: str = "big"
    scale: float = 1.0
    offset: float = 0.0
    doc: str = ""

    @property
    def end(self) -> int:
        """One past the last register."""
        return self.address + self.words

    def encode(self, value: float) -> list[int]:
        """The registers for SI ``value`` (NaN: the type's no-reading value)."""
        _, code, none = TYPES[self.type]
        v = float(value)
        if code == "f":
            raw: Any = (v - self.offset) / self.scale if math.isfinite(v) else math.nan
        elif not math.isfinite(v):
            raw = none
        else:
            bits = 16 * self.words
            lo, hi = (0, 2 ** bits - 2) if code in "HI" else (-(2 ** (bits - 1)) + 1, 2 ** (bits - 1) - 1)
            raw = int(min(max(round((v - self.offset) / self.scale), lo), hi))
        words = list(struct.unpack(f">{self.words}H", struct.pack(f">{code}", raw)))
        return words[::-1] if self.order == "little" else words

    def decode(self, words: "list[int]") -> float:
        """The SI value of its registers (NaN for the no-reading value)."""
        _, code, none = TYPES[self.type]
        w = list(words)[::-1] if self.order == "little" else list(words)
        raw = struct.unpack(f">{code}", struct.pack(f">{self.words}H", *w))[0]
        if code == "f":
            return raw * self.scale + self.offset if math.isfinite(raw) else math.nan
        if raw == none:
            return math.nan
        return raw * self.scale + self.offset


@dataclass(frozen=True)
class EStopInput:
    """The emergency-stop input of a map (SPEC 17.2).

    Attributes
    ----------
    source : str
        ``discrete_input`` (function code 2), ``coil`` (function code 1) or
        ``input_register`` (function code 4, one bit of a register).
    address : int
        Its protocol address.
    active : int
        The level that means "stop": 1 (active high, e.g. a normally open
        contact) or 0 (active low: a normally closed contact, so a broken
        wire also stops).
    bit : int
        The bit (0-15) of an ``input_register`` source; 0 otherwise.
    """

    source: str
    address: int
    active: int = 1
    bit: int = 0


@dataclass(frozen=True)
class RegisterMap:
    """A rig's Modbus map: device id, sensors, output coils, e-stop input (SPEC 17.2).

    Attributes
    ----------
    device_id : int
        Modbus device (unit) id, 0..247.
    sensors : tuple of SensorRegister
        The signals read from input registers.
    outputs : tuple of int
        Coil address of each output in SPEC 13 order (:data:`OUTPUT_KEYS`);
        -1 where the rig has none (VC: pump B).
    estop : EStopInput or None
        The emergency-stop input, if the rig has one.
    """

    device_id: int = DEVICE_ID
    sensors: tuple[SensorRegister, ...] = ()
    outputs: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
    estop: EStopInput | None = None
    _by_name: dict[str, SensorRegister] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_by_name", {s.name: s for s in self.sensors})

    def __contains__(self, name: str) -> bool:
        return name in self._by_name

    def sensor(self, name: str) -> SensorRegister | None:
        """The sensor named ``name`` (None if the map has none)."""
        return self._by_name.get(name)

    @property
    def n_registers(self) -> int:
        """One past the highest input register the map uses (the server's register space)."""
        ends = [s.end for s in self.sensors]
        if self.estop is not None and self.estop.source == "input_register":
            ends.append(self.estop.address + 1)
        return max(ends, default=0)

    @property
    def n_coils(self) -> int:
        """One past the highest coil the map uses."""
        ends = [a + 1 for a in self.outputs if a >= 0]
        if self.estop is not None and self.estop.source == "coil":
            ends.append(self.estop.address + 1)
        return max(ends, default=0)

    def blocks(self) -> list[tuple[int, int]]:
        """``(address, count)`` of the input-register reads that cover every sensor and the
        e-stop register: contiguous runs, each at most 125 registers (one request each)."""
        spans = sorted((s.address, s.end) for s in self.sensors)
        if self.estop is not None and self.estop.source == "input_register":
            spans = sorted(spans + [(self.estop.address, self.estop.address + 1)])
        out: list[list[int]] = []
        for a, e in spans:
            if out and a == out[-1][1] and e - out[-1][0] <= 125:
                out[-1][1] = e
            else:
                out.append([a, e])
        return [(a, e - a) for a, e in out]

    def coil_runs(self) -> list[tuple[int, list[int]]]:
        """``(first coil, [output index, ...])`` per contiguous run of output coils, so a write
        of the six outputs is one request per run (one for the default map)."""
        pairs = sorted((a, i) for i, a in enumerate(self.outputs) if a >= 0)
        runs: list[tuple[int, list[int]]] = []
        for a, i in pairs:
            if runs and a == runs[-1][0] + len(runs[-1][1]):
                runs[-1][1].append(i)
            else:
                runs.append((a, [i]))
        return runs

    def encode(self, values: Mapping[str, float]) -> dict[int, int]:
        """``{address: word}`` of every sensor for SI ``values`` (missing or NaN = no reading)."""
        regs: dict[int, int] = {}
        for s in self.sensors:
            for j, w in enumerate(s.encode(values.get(s.name, math.nan))):
                regs[s.address + j] = w
        return regs

    def decode(self, regs: Mapping[int, int]) -> dict[str, float]:
        """SI values of the sensors from ``{address: word}`` (NaN where the rig has no reading)."""
        return {s.name: s.decode([regs.get(s.address + j, 0) for j in range(s.words)])
                for s in self.sensors}

    def estop_active(self, level: int) -> bool:
        """True if the e-stop input's ``level`` (0/1, or a register for ``input_register``)
        means stop."""
        e = self.estop
        if e is None:
            return False
        v = (int(level) >> e.bit) & 1 if e.source == "input_register" else int(bool(level))
        return v == e.active

    def check_circuit(self, circuit: str, where: str = "the map") -> None:
        """Raise PneumpcConfigError if ``circuit`` needs a sensor or output the map lacks."""
        need = ("pt",) if circuit == "VC" else ("n_a", "n_b")
        for name in need:
            if name not in self:
                raise PneumpcConfigError(
                    f"{where} has no sensor {name!r} ({SIGNALS[name]}), which the {circuit} "
                    f"circuit needs; add a [sensors.{name}] table")
        if circuit == "DPC" and self.outputs[5] < 0:
            raise PneumpcConfigError(f"{where} has no output 'pump_B', which the DPC circuit needs; "
                                     f"add [outputs.pump_B] with its coil address")


def _default_map() -> RegisterMap:
    sensors = tuple(SensorRegister(name, _SHORT[typ], addr, words, "big", scale, 0.0, doc)
                    for name, (addr, words, typ, scale, doc) in REGISTERS.items())
    return RegisterMap(DEVICE_ID, sensors, (0, 1, 2, 3, 4, 5), None)


#: the virtual rig's fixed layout (SPEC 13)
DEFAULT_MAP = _default_map()


def encode_registers(values: dict[str, float], regmap: RegisterMap | None = None) -> list[int]:
    """The input registers 0..n-1 for ``values`` (SI; missing or NaN = no reading)."""
    m = regmap or DEFAULT_MAP
    enc = m.encode(values)
    return [enc.get(a, 0) for a in range(m.n_registers)]


def decode_registers(regs: "list[int]", regmap: RegisterMap | None = None) -> dict[str, float]:
    """SI values of the input registers 0..n-1 (NaN where the rig has no reading)."""
    return (regmap or DEFAULT_MAP).decode(dict(enumerate(int(r) for r in regs)))


# --------------------------------------------------------------------------
# the TOML form (--map FILE)
# --------------------------------------------------------------------------

_SENSOR_KEYS = ("type", "address", "words", "order", "scale", "offset", "doc")
_TOP_KEYS = ("device_id", "sensors", "outputs", "estop")


def _int(v: Any, key: str, lo: int, hi: int, fix: str = "") -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise PneumpcConfigError(f"{key} = {v!r} must be an integer in {lo}..{hi}{fix}")
    return v


def _num(v: Any, key: str, *, nonzero: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
            or (nonzero and v == 0):
        raise PneumpcConfigError(f"{key} = {v!r} must be a finite number"
                                 + (" other than 0" if nonzero else ""))
    return float(v)


def _table(v: Any, key: str) -> Mapping[str, Any]:
    if not isinstance(v, Mapping):
        raise PneumpcConfigError(f"{key} must be a table ([{key}] with its keys), got {v!r}")
    return v


def map_from_dict(data: Mapping[str, Any], where: str = "the map") -> RegisterMap:
    """A :class:`RegisterMap` from the TOML form's dict, validated.

    Raises
    ------
    PneumpcConfigError
        An unknown key or signal, an unknown type, ``words`` not matching the
        type, overlapping registers or coils, a missing sensor or output --
        naming the key and the fix.
    """
    pre = f"{where}: "
    for k in data:
        if k not in _TOP_KEYS:
            raise PneumpcConfigError(f"{pre}unknown key {k!r}; allowed: {', '.join(_TOP_KEYS)}")
    dev = _int(data.get("device_id", DEVICE_ID), f"{pre}device_id", 0, 247)
    sensors: list[SensorRegister] = []
    for name, t in _table(data.get("sensors", {}), f"{pre}sensors").items():
        key = f"sensors.{name}"
        if name not in SIGNALS:
            raise PneumpcConfigError(f"{pre}[{key}] is not a signal pneumpc reads; known: "
                                     f"{', '.join(SIGNALS)}")
        t = _table(t, f"{pre}{key}")
        for k in t:
            if k not in _SENSOR_KEYS:
                raise PneumpcConfigError(f"{pre}unknown key {key}.{k}; allowed: "
                                         f"{', '.join(_SENSOR_KEYS)}")
        typ = t.get("type")
        if typ not in TYPES:
            raise PneumpcConfigError(f"{pre}{key}.type = {typ!r} is unknown; use one of "
                                     f"{', '.join(TYPES)}")
        n = TYPES[typ][0]
        words = t.get("words", n)
        if words != n:
            raise PneumpcConfigError(f"{pre}{key}.words = {words!r} does not match type {typ} "
                                     f"({n} register{'s' if n > 1 else ''}); set words = {n} or "
                                     f"leave it out")
        addr = _int(t.get("address"), f"{pre}{key}.address", 0, 65536 - n,
                    " (the first input register, 0-based)")
        order = t.get("order", "big")
        if order not in ("big", "little"):
            raise PneumpcConfigError(f"{pre}{key}.order = {order!r} must be 'big' (high word "
                                     f"first) or 'little' (low word first)")
        sensors.append(SensorRegister(
            name, typ, addr, n, order, _num(t.get("scale", 1.0), f"{pre}{key}.scale", nonzero=True),
            _num(t.get("offset", 0.0), f"{pre}{key}.offset"), str(t.get("doc", SIGNALS[name]))))
    for name in _REQUIRED:
        if name not in {s.name for s in sensors}:
            raise PneumpcConfigError(f"{pre}no sensor {name!r} ({SIGNALS[name]}); add a "
                                     f"[sensors.{name}] table with type and address")
    outs = _table(data.get("outputs", {}), f"{pre}outputs")
    for k in outs:
        if k not in OUTPUT_KEYS:
            raise PneumpcConfigError(f"{pre}[outputs.{k}] is not an output; the outputs are "
                                     f"{', '.join(OUTPUT_KEYS)}")
    coils: list[int] = []
    for k in OUTPUT_KEYS:
        if k not in outs:
            if k == "pump_B":        # a VC rig has no pump B (checked against the circuit later)
                coils.append(-1)
                continue
            raise PneumpcConfigError(f"{pre}no output {k!r}; add [outputs.{k}] with its coil "
                                     f"address")
        t = _table(outs[k], f"{pre}outputs.{k}")
        for kk in t:
            if kk != "address":
                raise PneumpcConfigError(f"{pre}unknown key outputs.{k}.{kk}; allowed: address")
        coils.append(_int(t.get("address"), f"{pre}outputs.{k}.address", 0, 65535,
                          " (the coil, 0-based)"))
    estop = None
    if "estop" in data:
        t = _table(data["estop"], f"{pre}estop")
        for k in t:
            if k not in ("source", "address", "active", "bit"):
                raise PneumpcConfigError(f"{pre}unknown key estop.{k}; allowed: source, address, "
                                         f"active, bit")
        src = t.get("source")
        if src not in _ESTOP_SOURCES:
            raise PneumpcConfigError(f"{pre}estop.source = {src!r} must be one of "
                                     f"{', '.join(_ESTOP_SOURCES)}")
        bit = _int(t.get("bit", 0), f"{pre}estop.bit", 0, 15 if src == "input_register" else 0)
        estop = EStopInput(src, _int(t.get("address"), f"{pre}estop.address", 0, 65535),
                           _int(t.get("active", 1), f"{pre}estop.active", 0, 1,
                                " (1: active high, 0: active low)"), bit)
    # overlaps: registers, then coils
    spans = sorted((s.address, s.end, f"sensors.{s.name}") for s in sensors)
    if estop is not None and estop.source == "input_register":
        spans = sorted(spans + [(estop.address, estop.address + 1, "estop")])
    for (a0, e0, n0), (a1, e1, n1) in zip(spans, spans[1:]):
        if a1 < e0:
            raise PneumpcConfigError(
                f"{pre}{n1} (registers {a1}..{e1 - 1}) overlaps {n0} (registers {a0}..{e0 - 1}); "
                f"give one of them another address")
    used: dict[int, str] = {}
    named = [(a, f"outputs.{k}") for k, a in zip(OUTPUT_KEYS, coils) if a >= 0]
    if estop is not None and estop.source == "coil":
        named.append((estop.address, "estop"))
    for a, n in named:
        if a in used:
            raise PneumpcConfigError(f"{pre}{n} and {used[a]} are both coil {a}; give one of them "
                                     f"another address")
        used[a] = n
    return RegisterMap(dev, tuple(sensors), tuple(coils), estop)


def load_map(path: str | Path) -> RegisterMap:
    """The register map in TOML file ``path`` (``--map FILE``), validated.

    Raises
    ------
    PneumpcConfigError
        A missing or malformed file, or a map :func:`map_from_dict` refuses.
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise PneumpcConfigError(f"--map {str(p)!r} does not exist; write the default with "
                                 f"`pneumpc rig registers --export {p}`") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise PneumpcConfigError(f"--map {str(p)!r} is not valid TOML: {exc}") from None
    return map_from_dict(data, where=f"--map {p}")


def _fmt(v: float) -> str:
    return repr(float(v)) if not float(v).is_integer() or abs(v) >= 1e16 else f"{float(v):.1f}"


def map_to_toml(m: RegisterMap) -> str:
    """``m`` as the TOML text :func:`load_map` reads back to the same map (commented)."""
    lines = [
        "# pneumpc rig register map (SPEC 17.2): pneumpc rig run/serve --map THIS_FILE",
        "# sensors: input registers (function code 4); SI = raw * scale + offset",
        "# type: int16 | uint16 (1 register), int32 | uint32 | float32 (2 registers)",
        "# order: word order of a 32-bit value, big (high word first) or little",
        "# no reading: int16 -32768, uint16 65535, int32 -2147483648, uint32 4294967295, float32 NaN",
        "# outputs: coils (function codes 1, 5, 15), SPEC 13: CV1, CV2, EV1, EV2, pump A on",
        "#   (VC: the tank pump), pump B on (VC: leave it out)",
        "# estop (optional): source = discrete_input | coil | input_register, address,",
        "#   active = 1 (stop when 1) or 0 (stop when 0: a normally closed contact), bit (register)",
        "",
        f"device_id = {m.device_id}",
        "",
    ]
    for s in m.sensors:
        lines += [f"[sensors.{s.name}]", f"# {s.doc}" if s.doc else "",
                  f'type = "{s.type}"', f"address = {s.address}", f"words = {s.words}",
                  f'order = "{s.order}"', f"scale = {_fmt(s.scale)}", f"offset = {_fmt(s.offset)}", ""]
    for k, a in zip(OUTPUT_KEYS, m.outputs):
        if a >= 0:
            lines += [f"[outputs.{k}]", f"address = {a}", ""]
    if m.estop is not None:
        e = m.estop
        lines += ["[estop]", f'source = "{e.source}"', f"address = {e.address}",
                  f"active = {e.active}", f"bit = {e.bit}", ""]
    else:
        lines += ["# [estop]", '# source = "discrete_input"', "# address = 0", "# active = 1", ""]
    return "\n".join(x for i, x in enumerate(lines) if x != "" or lines[i - 1] != "") + "\n"
