"""The I/O boundary between the control loop and a rig (SPEC 13).

One small interface, :class:`RigIO`: ``open()``, ``read() -> Reading`` (the
six sensors with the rig's sample counter and the local time of the read),
``write(outputs)`` (the six outputs), ``safe()`` (everything off, best
effort, never raises) and ``close()``. Backends:

* :class:`SimIO` (``--io sim``): the digital twin in-process
  (:class:`~pneumpc.rig.twin.TwinRig`), advanced one period at each read --
  the loop's absolute deadlines pace it in real time;
* :class:`ModbusIO` (``--io modbus://HOST:PORT``): a Modbus TCP client
  (pymodbus 3) of the virtual rig or of a valve terminal, with the register
  map of ``--map FILE`` (:class:`~pneumpc.rig.registers.RegisterMap`,
  SPEC 17.2; default: the virtual rig's, ``pneumpc rig registers``):
  timeouts <= 50 ms, no retries inside a period (a failed request is an
  I/O error for that sample), TCP_NODELAY.

A real DAQ or motor-driver backend implements the same five methods.
"""

from __future__ import annotations

import math
import socket
import time
from dataclasses import dataclass, field
from typing import Any, Protocol
from urllib.parse import urlsplit

from pneumpc.errors import PneumpcError, PneumpcInputError
from pneumpc.rig.faults import Fault, apply_sensor_faults
from pneumpc.rig.registers import (DEFAULT_MAP, DEVICE_ID, N_REGISTERS, RegisterMap,  # noqa: F401
                                   decode_registers)
from pneumpc.signals import OUTPUTS_OFF, Measurement, Outputs

__all__ = ["RigIO", "Reading", "RigIOError", "SimIO", "ModbusIO", "FaultyIO", "open_io",
           "parse_io_url", "DEVICE_ID", "ENERGY_KEYS", "CLIENT_FAULT_KINDS"]

#: faults :class:`FaultyIO` injects on the loop's side of any backend (sensor signals, the link)
CLIENT_FAULT_KINDS = ("stuck", "spike", "dropout", "drift", "noise", "comms-delay", "comms-loss")
ENERGY_KEYS = ("pump_A", "pump_B", "CV1", "CV2", "EV1", "EV2")


class RigIOError(PneumpcError, OSError):
    """A read or write to the rig failed (time-out, refused, malformed reply)."""


@dataclass(frozen=True)
class Reading:
    """One read of the rig's sensors.

    Attributes
    ----------
    meas : Measurement
        The sensors (``meas.t`` is the rig's sample time ``k Ts`` [s]).
    k : int
        The rig's sample counter (-1 if it has none).
    energy : dict
        Cumulative electrical energy per component since the session started
        [J] (``pump_A``, ``pump_B``, ``CV1``..``EV2``); NaN where the rig has
        no meter.
    y_true, v_true : float
        The twin's true position [m] and velocity [m/s]; NaN on hardware.
    status : int
        Rig status bits (:data:`pneumpc.rig.registers.REGISTERS` ``status``).
    io_s : float
        Wall time of the read [s].
    estop : bool
        The rig's emergency-stop input is active (SPEC 17.2; False if the
        rig has none).
    """

    meas: Measurement
    k: int = -1
    energy: dict[str, float] = field(default_factory=dict)
    y_true: float = math.nan
    v_true: float = math.nan
    status: int = 0
    io_s: float = 0.0
    estop: bool = False


class RigIO(Protocol):
    """What the rig loop needs of a rig (SPEC 13)."""

    circuit: str
    Ts: float

    def open(self) -> None: ...

    def read(self) -> Reading: ...

    def write(self, outputs: Outputs) -> float: ...

    def safe(self) -> None: ...

    def close(self) -> None: ...

    def events(self) -> list[Any]:
        """What happened at the rig during the session (watchdog trips, fault onsets, as
        :class:`~pneumpc.rig.twin.TwinEvent`); empty if the backend cannot tell."""
        ...


# --------------------------------------------------------------------------
# in-process twin
# --------------------------------------------------------------------------


class SimIO:
    """The twin in-process (``--io sim``), stepped one period per read.

    Written outputs are sampled at the next read (the next deadline) and
    reach the valves ``timing.d_hw`` periods later, so with the loop's
    write-at-the-next-deadline the total delay is ``d_sw + d_hw`` and a run
    without overruns equals ``pneumpc run``. Communication faults act
    here: ``comms-loss`` makes reads and writes fail (the write never
    arrives), ``comms-delay`` sleeps before answering. The rig's watchdog
    turns the outputs off when no write arrived for ``watchdog_s``.
    """

    def __init__(self, circuit: str, params: Any, options: Any = None, *,
                 faults: "tuple[Fault, ...]" = (), seed: int = 0,
                 watchdog_s: float = 0.1) -> None:
        from pneumpc.rig.twin import TwinRig

        self.circuit = circuit
        self.Ts = float(params.timing.Ts)
        self.twin = TwinRig(circuit, params, options, faults=faults, seed=seed)
        self.watchdog_s = float(watchdog_s)
        self._wd_samples = max(1, int(math.ceil(self.watchdog_s / self.Ts - 1e-9)))
        self._since_write = 0
        self._first = True
        self.trips = 0
        #: the twin advances one period per read (the loop reads once per deadline)
        self.advances_on_read = True
        self.loss_off: list[bool] = []
        #: the emergency-stop input (SPEC 17.2): set it to press the twin's e-stop
        self.estop = False

    def open(self) -> None:
        self.twin.reset()
        self._first = True
        self._since_write = 0

    def _link(self, what: str) -> None:
        for f in self.twin.active_faults():
            if f.kind == "comms-loss":
                raise RigIOError(f"{what}: no reply from the rig (comms-loss fault)")
            if f.kind == "comms-delay":
                time.sleep(f.value * 1e-3)

    def read(self) -> Reading:
        t0 = time.perf_counter()
        tw = self.twin
        if not self._first:
            self._since_write += 1
            if self._since_write >= self._wd_samples and not tw.coils.off:
                tw.force_off()
                self.trips += 1
                from pneumpc.rig.twin import TwinEvent

                tw.events.append(TwinEvent("watchdog", tw.k, time.perf_counter()))
            tw.tick(time.perf_counter())
        self._first = False
        if any(f.kind == "comms-loss" for f in tw.active_faults()):
            self.loss_off.append(tw.coils.off)   # outputs off at the rig, per lost sample
        self._link("read")
        e = tw.energy()
        tr = tw.truth()
        return Reading(tw.published, tw.k, {k: e[k] for k in ENERGY_KEYS}, tr["y"], tr["v"], 0,
                       time.perf_counter() - t0, bool(self.estop))

    def peek(self) -> Reading:
        """The current reading without advancing the twin (the start check, SPEC 17.2), so
        a run that passes it still equals ``pneumpc run`` sample for sample."""
        tw = self.twin
        e = tw.energy()
        tr = tw.truth()
        return Reading(tw.published, tw.k, {k: e[k] for k in ENERGY_KEYS}, tr["y"], tr["v"], 0,
                       0.0, bool(self.estop))

    def write(self, outputs: Outputs) -> float:
        t0 = time.perf_counter()
        self._link("write")          # a lost write never reaches the rig
        self.twin.write(outputs)
        self._since_write = 0
        return time.perf_counter() - t0

    def safe(self) -> None:
        self.twin.force_off()

    def close(self) -> None:
        self.safe()

    def events(self) -> list[Any]:
        """The twin's events (watchdog trips, fault onsets and ends)."""
        return list(self.twin.events)


# --------------------------------------------------------------------------
# Modbus TCP
# --------------------------------------------------------------------------


def parse_io_url(url: str) -> tuple[str, int]:
    """``(host, port)`` of ``modbus://HOST:PORT``.

    Raises
    ------
    PneumpcInputError
        Anything else, naming the value and the form.
    """
    text = str(url).strip()
    form = "give --io sim or --io modbus://HOST:PORT (e.g. modbus://127.0.0.1:5020)"
    try:
        u = urlsplit(text)
        port = u.port
    except ValueError as exc:
        raise PneumpcInputError(f"--io {text!r} is malformed ({exc}); {form}") from None
    if u.scheme != "modbus" or not u.hostname or port is None or u.path not in ("", "/") \
            or u.query or u.fragment or u.username or u.password:
        raise PneumpcInputError(f"--io {text!r} is malformed; {form}")
    if not 1 <= port <= 65535:
        raise PneumpcInputError(f"--io {text!r}: port {port} must be 1..65535; {form}")
    return u.hostname, port


class ModbusIO:
    """Modbus TCP client of a rig with a register map (pymodbus 3; SPEC 13, 17.2).

    Parameters
    ----------
    host, port : str, int
        The rig's address.
    circuit : str
        Expected circuit; :meth:`open` checks the rig's ``circuit`` register.
    Ts : float
        Expected sample period [s]; checked likewise.
    timeout_s : float
        Per-request time-out [s] (<= 0.05; no retries).
    regmap : RegisterMap, optional
        The rig's register map (``--map FILE``); the virtual rig's by
        default. The circuit and period are checked only if the map has
        the ``circuit`` and ``Ts`` registers; without ``k`` the sample
        counter is the reads' own.

    Raises
    ------
    PneumpcConfigError
        A map without a sensor or output the circuit needs.
    """

    def __init__(self, host: str, port: int, circuit: str, Ts: float, *,
                 timeout_s: float = 0.05, regmap: RegisterMap | None = None) -> None:
        if not 0 < timeout_s <= 0.05:
            raise PneumpcInputError(f"timeout_s = {timeout_s!r} must be in (0, 0.05] s")
        self.regmap = regmap if regmap is not None else DEFAULT_MAP
        self.regmap.check_circuit(circuit)
        self._blocks = self.regmap.blocks()
        self._runs = self.regmap.coil_runs()
        self._n_read = 0
        self.host, self.port = host, int(port)
        self.circuit = circuit
        self.Ts = float(Ts)
        self.timeout_s = float(timeout_s)
        self.client: Any = None
        self.reconnects = 0
        # the loop records every failed request itself (fallback "I/O error: ..."); pymodbus's
        # own log lines would only interleave with the output
        import logging

        logging.getLogger("pymodbus").setLevel(logging.CRITICAL)

    def _connect(self, connect_timeout_s: float) -> None:
        from pymodbus.client import ModbusTcpClient

        c = ModbusTcpClient(self.host, port=self.port, timeout=connect_timeout_s, retries=0,
                            reconnect_delay=0, reconnect_delay_max=0)
        if not c.connect():
            c.close()
            raise RigIOError(f"cannot connect to modbus://{self.host}:{self.port}")
        c.socket.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        c.comm_params.timeout_connect = self.timeout_s   # the recv time-out of every request
        self.client = c

    def open(self) -> None:
        """Connect and check that the rig is the expected circuit and period.

        Raises
        ------
        PneumpcInputError
            Unreachable host or port, or a rig of another circuit / period.
        """
        deadline = time.monotonic() + 3.0     # before the loop: the handshake may take its time
        regs: list[int] | None = None
        err: Exception | None = None
        while regs is None:
            try:
                self._connect(1.0)
                self.client.comm_params.timeout_connect = 1.0
                regs = self._read_regs()
                self.client.comm_params.timeout_connect = self.timeout_s
            except RigIOError as exc:
                self.close()
                err = exc
                if time.monotonic() >= deadline or "cannot connect" in str(exc):
                    raise PneumpcInputError(
                        f"--io modbus://{self.host}:{self.port}: the rig is unreachable ({err}); "
                        f"start it (`pneumpc rig serve --port {self.port}`) or check HOST:PORT"
                    ) from None
        v = self.regmap.decode(regs)
        circuit = self.circuit
        if math.isfinite(v.get("circuit", math.nan)):
            circuit = "DPC" if int(v["circuit"]) == 0 else "VC"
        if circuit != self.circuit:
            self.close()
            raise PneumpcInputError(
                f"modbus://{self.host}:{self.port} is a {circuit} rig but the experiment is "
                f"{self.circuit}; serve the other circuit (`pneumpc rig serve --circuit "
                f"{self.circuit}`)")
        if math.isfinite(v.get("Ts", math.nan)) and not math.isclose(v["Ts"], self.Ts, rel_tol=1e-6):
            self.close()
            raise PneumpcInputError(
                f"modbus://{self.host}:{self.port} samples at Ts = {v['Ts']:g} s, the experiment "
                f"at {self.Ts:g} s")

    def _call(self, fn: str, *args: Any, **kw: Any) -> Any:
        c = self.client
        if c is None or not c.connected:
            raise RigIOError("not connected")
        try:
            rr = getattr(c, fn)(*args, device_id=self.regmap.device_id, **kw)
        except Exception as exc:  # noqa: BLE001 - pymodbus raises several kinds
            self._drop()
            raise RigIOError(f"{fn}: {type(exc).__name__}: {exc}") from None
        if rr is None or rr.isError():
            raise RigIOError(f"{fn}: the rig answered with an error ({rr})")
        if fn.startswith("read_input"):
            return rr.registers
        return rr.bits if fn in ("read_discrete_inputs", "read_coils") else rr

    def _read_regs(self) -> dict[int, int]:
        """``{address: word}`` of the map's input registers (one request per block)."""
        regs: dict[int, int] = {}
        for a, n in self._blocks:
            regs.update(zip(range(a, a + n), self._call("read_input_registers", a, count=n)))
        return regs

    def _estop(self, regs: dict[int, int]) -> bool:
        """The e-stop input's state (SPEC 17.2): an extra request for a discrete input or coil."""
        e = self.regmap.estop
        if e is None:
            return False
        if e.source == "input_register":
            level = regs.get(e.address, 0)
        elif e.source == "discrete_input":
            level = int(self._call("read_discrete_inputs", e.address, count=1)[0])
        else:
            level = int(self._call("read_coils", e.address, count=1)[0])
        return self.regmap.estop_active(level)

    def _drop(self) -> None:
        if self.client is not None:
            try:
                self.client.close()
            except Exception:  # noqa: BLE001
                pass
        self.client = None

    def reconnect(self) -> bool:
        """One quick reconnection attempt (connect time-out = the request time-out)."""
        self._drop()
        try:
            self._connect(self.timeout_s)
        except (RigIOError, OSError):
            self._drop()
            return False
        self.reconnects += 1
        return True

    def read(self) -> Reading:
        t0 = time.perf_counter()
        if self.client is None and not self.reconnect():
            raise RigIOError(f"modbus://{self.host}:{self.port} unreachable")
        regs = self._read_regs()
        estop = self._estop(regs)
        v = self.regmap.decode(regs)
        nan = math.nan
        self._n_read += 1
        kk = v.get("k", nan)
        k = int(kk) if math.isfinite(kk) else -1
        t = (k if k >= 0 else self._n_read - 1) * self.Ts
        zero = 0.0 if self.circuit == "VC" else nan    # VC rigs may have no motor-speed sensors
        meas = Measurement(t, v["y"], v["pa"], v["pb"], v.get("pt", nan), v.get("n_a", zero),
                           v.get("n_b", zero))
        energy = {k_: v.get("e_" + k_, nan) for k_ in ENERGY_KEYS}
        st = v.get("status", 0.0)
        return Reading(meas, k, energy, v.get("y_true", nan), v.get("v_true", nan),
                       int(st) if math.isfinite(st) else 0, time.perf_counter() - t0, estop)

    def _write_coils(self, bits: tuple[bool, ...]) -> None:
        for a, idx in self._runs:
            self._call("write_coils", a, [bool(bits[i]) for i in idx])

    def write(self, outputs: Outputs) -> float:
        t0 = time.perf_counter()
        if self.client is None and not self.reconnect():
            raise RigIOError(f"modbus://{self.host}:{self.port} unreachable")
        self._write_coils(outputs.as_tuple())
        return time.perf_counter() - t0

    def safe(self) -> None:
        try:
            if self.client is None:
                self.reconnect()
            if self.client is not None:
                self._write_coils(OUTPUTS_OFF.as_tuple())
        except Exception:  # noqa: BLE001 - best effort; the rig's watchdog is the backstop
            pass

    def close(self) -> None:
        self._drop()

    def events(self) -> list[Any]:
        """None known on the client's side (the virtual rig logs its own)."""
        return []


# --------------------------------------------------------------------------
# fault injection on the loop's side of any backend
# --------------------------------------------------------------------------


class FaultyIO:
    """Sensor and link faults injected between the loop and any :class:`RigIO` (SPEC 13).

    The wrapped backend is the rig; this is what a bad cable, a noisy
    sensor or a congested network does to what the loop sees. Sensor faults
    (``stuck``, ``spike``, ``dropout``, ``drift``, ``noise``) alter each
    reading; ``comms-loss`` makes reads and writes fail (a lost write never
    reaches the rig) and ``comms-delay`` sleeps before the request. The fault
    clock starts at the first write (the loop's first command) and advances
    one period per read. Actuator faults act at the rig itself
    (``pneumpc rig serve --fault``, or the in-process twin of ``--io sim``).

    Parameters
    ----------
    io : RigIO
        The backend (opened and closed through this wrapper).
    faults : tuple of Fault
        Of the kinds :data:`CLIENT_FAULT_KINDS`.
    seed : int
        Seed of the noise faults.

    Raises
    ------
    PneumpcInputError
        A fault of another kind, naming it and where to inject it.
    """

    def __init__(self, io: Any, faults: "tuple[Fault, ...]", *, seed: int = 0) -> None:
        bad = [f.spec for f in faults if f.kind not in CLIENT_FAULT_KINDS]
        if bad:
            raise PneumpcInputError(
                f"fault(s) {', '.join(bad)} act on the rig's actuators: inject them where the "
                f"hardware is, `pneumpc rig serve --fault ...`; `rig run --io modbus://` injects "
                f"only sensor and link faults ({', '.join(CLIENT_FAULT_KINDS)})")
        import numpy as np

        self.io = io
        self.faults = tuple(faults)
        self.circuit = io.circuit
        self.Ts = float(io.Ts)
        self._held: dict[str, float] = {}
        self._rng = np.random.default_rng(seed + 1)
        self._k_first: int | None = None
        self._k = 0

    def __getattr__(self, name: str) -> Any:   # reconnects, advances_on_read, client, ...
        if name == "io":
            raise AttributeError(name)
        return getattr(self.io, name)

    def _fault_time(self) -> float:
        return math.nan if self._k_first is None else (self._k - self._k_first) * self.Ts

    def _link(self, what: str) -> None:
        t = self._fault_time()
        for f in self.faults:
            if math.isfinite(t) and f.active(t):
                if f.kind == "comms-loss":
                    raise RigIOError(f"{what}: no reply from the rig (comms-loss fault)")
                if f.kind == "comms-delay":
                    time.sleep(f.value * 1e-3)

    def open(self) -> None:
        self.io.open()

    def read(self) -> Reading:
        t0 = time.perf_counter()
        self._k += 1
        self._link("read")
        r = self.io.read()
        meas = apply_sensor_faults(r.meas, self._fault_time(), self.faults, self._held, self._rng)
        return Reading(meas, r.k, r.energy, r.y_true, r.v_true, r.status, time.perf_counter() - t0,
                       r.estop)

    def write(self, outputs: Outputs) -> float:
        t0 = time.perf_counter()
        if self._k_first is None:
            self._k_first = self._k
        self._link("write")
        self.io.write(outputs)
        return time.perf_counter() - t0

    def safe(self) -> None:
        self.io.safe()

    def close(self) -> None:
        self.io.close()

    def events(self) -> list[Any]:
        return self.io.events()


def open_io(spec: str, circuit: str, params: Any, options: Any = None, *,
            faults: "tuple[Fault, ...]" = (), seed: int = 0,
            regmap: RegisterMap | None = None) -> Any:
    """The backend named by ``--io`` (``sim`` or ``modbus://HOST:PORT``), not yet opened.

    ``sim``: the faults act inside the twin (sensors, actuators, link). Modbus: the
    sensor and link faults are injected by a :class:`FaultyIO` around the client
    (actuator faults belong to the rig, ``pneumpc rig serve --fault``), the
    register map ``regmap`` (``--map FILE``; default the virtual rig's).

    Raises
    ------
    PneumpcInputError
        A map with ``sim`` (the in-process twin has no registers), a bad URL.
    """
    if str(spec).strip().lower() == "sim":
        if regmap is not None:
            raise PneumpcInputError(
                "--map is for a Modbus rig (--io modbus://HOST:PORT); the in-process twin of "
                "--io sim has no registers. For a dry run of a map: `pneumpc rig serve --map "
                "FILE` and `pneumpc rig run ... --io modbus://127.0.0.1:5020 --map FILE`")
        return SimIO(circuit, params, options, faults=faults, seed=seed)
    host, port = parse_io_url(spec)
    io = ModbusIO(host, port, circuit, float(params.timing.Ts), regmap=regmap)
    return FaultyIO(io, faults, seed=seed) if faults else io
