"""The virtual rig: the twin in real time behind a Modbus TCP server (SPEC 13).

``pneumpc rig serve`` runs :class:`RigServer`: a ticker thread advances the
twin (:class:`~pneumpc.rig.twin.TwinRig`) every ``Ts`` against absolute
deadlines, and a small Modbus TCP server (one thread per connection,
device id 1) serves

* coils 0..5 (read/write; FC 1, 5, 15): CV1, CV2, EV1, EV2, pump A on,
  pump B on (VC: coil 4 is the tank pump, coil 5 unused);
* input registers 0..35 (FC 4): the sensors, energy meters and status of
  :data:`pneumpc.rig.registers.REGISTERS` (``pneumpc rig registers`` prints them).

Rules a valve terminal keeps:

* **watchdog** -- no write to the coils for ``watchdog_s`` (reads do not
  feed it): every output off, ``status`` bit 0 set until the next write;
* **one writer** -- while a connection is writing (connected, last write
  within the watchdog time) a write from another one gets exception 6
  (server device busy); reads are open to all;
* a writer after more than a second without writes starts a new
  **session**: the twin is put back at rest once the second has passed
  (so repeated runs start alike and pass the start check of SPEC 17.2)
  and the fault clock restarts at its first write; a controller that
  reconnects within a run keeps the rig as it is.

With a register map (``--map FILE``, :class:`~pneumpc.rig.registers.RegisterMap`,
SPEC 17.2) the server answers at the map's device id, coil and register
addresses, in its types, word orders and scales, so a map meant for real
hardware can be dry-run against the twin. A map's emergency-stop input is
served too (:meth:`RigServer.set_estop` presses it); the virtual rig only
reports it, as a real e-stop input would, and the loop reacts (a real
e-stop circuit should also cut the valves' power in hardware).

Modbus TCP has no authentication: the server binds to 127.0.0.1 unless told
otherwise. The server is written here rather than on pymodbus's server
(whose datastore API is mid-migration in 3.x and gives a request no
connection identity for the one-writer rule); the pymodbus client is its
test oracle (docs/decisions.md, D-R1).
"""

from __future__ import annotations

import errno
import math
import socket
import struct
import threading
import time
from typing import Any

from pneumpc.errors import PneumpcInputError
from pneumpc.rig.faults import Fault
from pneumpc.rig.registers import (DEFAULT_MAP, N_COILS, N_REGISTERS, RegisterMap,  # noqa: F401
                                   encode_registers)
from pneumpc.rig.twin import TwinEvent, TwinRig
from pneumpc.signals import Outputs

__all__ = ["RigServer", "N_COILS"]

_EXC_ILLEGAL_FUNCTION = 1
_EXC_ILLEGAL_ADDRESS = 2
_EXC_ILLEGAL_VALUE = 3
_EXC_BUSY = 6
_EXC_GATEWAY_TARGET = 0x0B
#: a writer after this long without writes starts a new session (the twin back at rest) [s];
#: a controller reconnecting within a run keeps the rig as it is
_NEW_SESSION_S = 1.0


class RigServer:
    """The virtual rig (see the module docstring).

    Parameters
    ----------
    circuit : str
        "DPC" or "VC".
    params : SystemParams
        Rig parameters.
    options : PlantOptions, optional
        Simulator options.
    host : str
        Address to bind (127.0.0.1 by default; anything else exposes an
        unauthenticated protocol).
    port : int
        TCP port (0: any free one, see :attr:`port` after :meth:`start`).
    faults : sequence of Fault
        Faults to inject (times from each session's first write).
    watchdog_s : float
        Watchdog time-out [s].
    delay_samples : int, optional
        Output delay of the twin (default ``timing.d_hw``, see
        :mod:`pneumpc.rig.twin`).
    seed : int
        Noise seed of the twin.
    regmap : RegisterMap, optional
        The register map to serve (``--map FILE``; default the SPEC 13 map).
    stepped : bool
        No real-time ticker: the twin advances one period at each read of the
        map's first register block (after the first), as ``--io sim`` does at
        each read. With :func:`~pneumpc.rig.runner.run_on_rig` ``realtime=False``
        a run over real Modbus TCP is then deterministic (tests compare maps
        with it). No watchdog in this mode.
    """

    def __init__(self, circuit: str, params: Any, options: Any = None, *, host: str = "127.0.0.1",
                 port: int = 5020, faults: "tuple[Fault, ...]" = (), watchdog_s: float = 0.1,
                 delay_samples: int | None = None, seed: int = 0,
                 regmap: RegisterMap | None = None, stepped: bool = False) -> None:
        if not 0.005 <= watchdog_s <= 60:
            raise PneumpcInputError(f"watchdog = {watchdog_s * 1e3:g} ms must be within 5..60000 ms")
        d = int(params.timing.d_hw) if delay_samples is None else int(delay_samples)
        self.twin = TwinRig(circuit, params, options, faults=faults, delay_samples=d, seed=seed)
        self.regmap = regmap if regmap is not None else DEFAULT_MAP
        self.regmap.check_circuit(circuit)
        #: output index of each mapped coil address, and the register / coil spaces served
        self._coil_out = {a: i for i, a in enumerate(self.regmap.outputs) if a >= 0}
        self._n_regs = self.regmap.n_registers
        self._n_coils = self.regmap.n_coils
        #: the emergency-stop input is pressed (SPEC 17.2; :meth:`set_estop`)
        self.estop_pressed = False
        self.stepped = bool(stepped)
        self._first_block = self.regmap.blocks()[0][0]
        self._reads = 0
        self.circuit = circuit
        self.Ts = self.twin.Ts
        self.host = host
        self.port = int(port)
        self.watchdog_s = float(watchdog_s)
        self.lock = threading.Lock()
        self.trips = 0
        self.tripped = False
        self.writer: int | None = None        # connection id of the active writer
        self.last_write: float | None = None  # perf_counter of its last write
        self.sessions = 0
        self._regs = self._encode()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._sock: socket.socket | None = None
        self._conns: dict[int, socket.socket] = {}
        self._next_id = 1
        self.ticks_behind = 0                 # periods the ticker had to catch up
        self.scheduling = ""                  # what the ticker thread got

    # ------------------------------------------------------------------ life
    def start(self) -> "RigServer":
        """Bind, listen and start the ticker; returns self.

        Raises
        ------
        PneumpcInputError
            The port is in use or the address cannot be bound.
        """
        fam = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        s = socket.socket(fam, socket.SOCK_STREAM)
        try:
            s.bind((self.host, self.port))
        except OSError as exc:
            s.close()
            if exc.errno == errno.EADDRINUSE:
                raise PneumpcInputError(
                    f"port {self.port} on {self.host} is in use; stop what holds it or choose "
                    f"another --port") from None
            raise PneumpcInputError(
                f"cannot bind {self.host}:{self.port} ({exc.strerror or exc}); check --host and "
                f"--port") from None
        s.listen(8)
        s.settimeout(0.2)
        self._sock = s
        self.port = s.getsockname()[1]
        for target in ((self._accept_loop,) if self.stepped else (self._tick_loop, self._accept_loop)):
            th = threading.Thread(target=target, daemon=True, name=f"rig-{target.__name__}")
            th.start()
            self._threads.append(th)
        return self

    def stop(self) -> None:
        """Outputs off, close every connection and the listener, stop the threads."""
        self._stop.set()
        with self.lock:
            self.twin.force_off()
        for c in list(self._conns.values()):
            try:
                c.close()
            except OSError:
                pass
        if self._sock is not None:
            self._sock.close()
        for th in self._threads:
            th.join(timeout=1.0)

    def __enter__(self) -> "RigServer":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    @property
    def events(self) -> list[TwinEvent]:
        """What the rig did on its own (watchdog trips, faults on/off, sessions)."""
        return self.twin.events

    # ------------------------------------------------------------------ twin
    def set_estop(self, pressed: bool) -> None:
        """Press (True) or release the map's emergency-stop input.

        Raises
        ------
        PneumpcInputError
            The map has no e-stop input.
        """
        if self.regmap.estop is None:
            raise PneumpcInputError("the register map has no [estop] input; add one to press it")
        with self.lock:
            self.estop_pressed = bool(pressed)
            self._regs = self._encode()

    def _estop_level(self) -> int:
        """The e-stop input's level: the active level while pressed."""
        e = self.regmap.estop
        return e.active if self.estop_pressed else 1 - e.active

    def _encode(self) -> dict[int, int]:
        """``{address: word}`` of the input registers (call with the lock held)."""
        regs = self.regmap.encode(self._values())
        e = self.regmap.estop
        if e is not None and e.source == "input_register":
            regs[e.address] = self._estop_level() << e.bit
        return regs

    def _coil_bits(self, addr: int, count: int) -> list[bool]:
        """Coils ``addr..addr+count-1``: the outputs in force, the e-stop coil, else off."""
        bits = self.twin.coils.as_tuple()
        e = self.regmap.estop
        out = []
        for a in range(addr, addr + count):
            if a in self._coil_out:
                out.append(bool(bits[self._coil_out[a]]))
            elif e is not None and e.source == "coil" and a == e.address:
                out.append(bool(self._estop_level()))
            else:
                out.append(False)
        return out

    def _values(self) -> dict[str, float]:
        status = (1 if self.tripped else 0) | (2 if self.writer is not None else 0)
        return self.twin.register_values(status=status, trips=self.trips,
                                         watchdog_s=self.watchdog_s)

    def _watchdog(self, now: float) -> bool:
        """Every output off if the writer has been silent too long; True if that changed
        anything (call with the lock held)."""
        if self.stepped:
            return False
        if self.last_write is not None and now - self.last_write > self.watchdog_s:
            if not self.twin.coils.off or self.writer is not None:
                if not self.twin.coils.off:
                    self.trips += 1
                    self.tripped = True
                    self.twin.events.append(TwinEvent("watchdog", self.twin.k, now))
                else:      # the writer went silent with every output already off
                    self.twin.events.append(TwinEvent("watchdog", self.twin.k, now,
                                                      "outputs already off"))
                self.twin.force_off()
                self.writer = None
                return True
        return False

    def _tick_loop(self) -> None:
        self.scheduling = _realtime_thread()
        Ts = self.Ts
        nxt = time.perf_counter() + Ts
        while not self._stop.is_set():
            now = time.perf_counter()
            if now < nxt:
                # coarse sleep; check the watchdog meanwhile so it trips within ~1 ms
                time.sleep(min(nxt - now, 0.002))
                with self.lock:
                    if self._watchdog(time.perf_counter()):
                        self._regs = self._encode()
                continue
            with self.lock:
                self._watchdog(now)
                if self.last_write is not None and now - self.last_write > _NEW_SESSION_S \
                        and self.twin.k_first is not None:
                    # the session is over: back at rest now, so the next run's start check
                    # (reads before its first write, SPEC 17.2) sees the rig it will drive
                    self.twin.reset()
                self.twin.tick(now)
                self._regs = self._encode()
            nxt += Ts
            if time.perf_counter() > nxt + 5 * Ts:   # far behind (machine overloaded): resync
                self.ticks_behind += 1
                nxt = time.perf_counter() + Ts

    # ------------------------------------------------------------------ network
    def _accept_loop(self) -> None:
        assert self._sock is not None
        # every thread of the server at the same real-time priority: a normal-priority thread
        # holding the interpreter lock while the OS preempts it would stall the others
        _realtime_thread()
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except socket.timeout:
                continue
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            cid = self._next_id
            self._next_id += 1
            self._conns[cid] = conn
            th = threading.Thread(target=self._serve, args=(conn, cid), daemon=True,
                                  name=f"rig-conn-{cid}")
            th.start()

    def _serve(self, conn: socket.socket, cid: int) -> None:
        _realtime_thread()
        try:
            while not self._stop.is_set():
                hdr = _recv_exact(conn, 7)
                if hdr is None:
                    return
                tid, pid, length, unit = struct.unpack(">HHHB", hdr)
                if length < 2 or length > 260:
                    return                     # not Modbus TCP: drop the connection
                pdu = _recv_exact(conn, length - 1)
                if pdu is None:
                    return
                lost, delay = self._link_faults()
                if lost:
                    continue                   # comms-loss: the request vanishes
                if delay > 0:
                    time.sleep(delay)
                resp = self._handle(unit, pdu, cid)
                conn.sendall(struct.pack(">HHHB", tid, 0, len(resp) + 1, unit) + resp)
        except OSError:
            return
        finally:
            with self.lock:
                if self.writer == cid:
                    self.writer = None         # the watchdog still decides when outputs go off
            self._conns.pop(cid, None)
            try:
                conn.close()
            except OSError:
                pass

    def _link_faults(self) -> tuple[bool, float]:
        lost, delay = False, 0.0
        for f in self.twin.active_faults():
            if f.kind == "comms-loss":
                lost = True
            elif f.kind == "comms-delay":
                delay += f.value * 1e-3
        return lost, delay

    def _handle(self, unit: int, pdu: bytes, cid: int) -> bytes:
        fc = pdu[0]
        if unit != self.regmap.device_id:
            return bytes([fc | 0x80, _EXC_GATEWAY_TARGET])
        try:
            if fc == 0x01:
                addr, count = struct.unpack(">HH", pdu[1:5])
                if not 1 <= count <= 2000:
                    return bytes([fc | 0x80, _EXC_ILLEGAL_VALUE])
                if addr + count > self._n_coils:
                    return bytes([fc | 0x80, _EXC_ILLEGAL_ADDRESS])
                with self.lock:
                    bits = self._coil_bits(addr, count)
                packed = sum(int(b) << i for i, b in enumerate(bits))
                nbytes = (count + 7) // 8
                return bytes([fc, nbytes]) + packed.to_bytes(nbytes, "little")
            if fc == 0x02:       # discrete inputs: the e-stop input of a map (SPEC 17.2)
                addr, count = struct.unpack(">HH", pdu[1:5])
                if not 1 <= count <= 2000:
                    return bytes([fc | 0x80, _EXC_ILLEGAL_VALUE])
                e = self.regmap.estop
                if e is None or e.source != "discrete_input" or addr + count > e.address + 1:
                    return bytes([fc | 0x80, _EXC_ILLEGAL_ADDRESS])
                with self.lock:
                    level = self._estop_level()
                packed = level << (e.address - addr) if addr <= e.address else 0
                nbytes = (count + 7) // 8
                return bytes([fc, nbytes]) + packed.to_bytes(nbytes, "little")
            if fc == 0x04:
                addr, count = struct.unpack(">HH", pdu[1:5])
                if not 1 <= count <= 125:
                    return bytes([fc | 0x80, _EXC_ILLEGAL_VALUE])
                if addr + count > self._n_regs:
                    return bytes([fc | 0x80, _EXC_ILLEGAL_ADDRESS])
                with self.lock:
                    if self.stepped and addr == self._first_block:
                        if self._reads:
                            self.twin.tick(time.perf_counter())
                            self._regs = self._encode()
                        self._reads += 1
                    rg = self._regs
                    regs = [rg.get(a, 0) for a in range(addr, addr + count)]
                return bytes([fc, 2 * count]) + struct.pack(f">{count}H", *regs)
            if fc in (0x05, 0x0F):
                if fc == 0x05:
                    addr, value = struct.unpack(">HH", pdu[1:5])
                    if value not in (0xFF00, 0x0000):
                        return bytes([fc | 0x80, _EXC_ILLEGAL_VALUE])
                    if addr >= self._n_coils:
                        return bytes([fc | 0x80, _EXC_ILLEGAL_ADDRESS])
                    new = {addr: value == 0xFF00}
                    reply = pdu[:5]
                else:
                    addr, count, nbytes = struct.unpack(">HHB", pdu[1:6])
                    if not 1 <= count <= 1968 or nbytes != (count + 7) // 8 \
                            or len(pdu) < 6 + nbytes:
                        return bytes([fc | 0x80, _EXC_ILLEGAL_VALUE])
                    if addr + count > self._n_coils:
                        return bytes([fc | 0x80, _EXC_ILLEGAL_ADDRESS])
                    raw = int.from_bytes(pdu[6:6 + nbytes], "little")
                    new = {addr + i: bool((raw >> i) & 1) for i in range(count)}
                    reply = pdu[:5]
                if not self._write(cid, new):
                    return bytes([fc | 0x80, _EXC_BUSY])
                return reply
        except struct.error:
            return bytes([fc | 0x80, _EXC_ILLEGAL_VALUE])
        return bytes([fc | 0x80, _EXC_ILLEGAL_FUNCTION])

    def _write(self, cid: int, new: dict[int, bool]) -> bool:
        now = time.perf_counter()
        with self.lock:
            self._watchdog(now)
            if self.writer is not None and self.writer != cid and self._alive(self.writer):
                return False                   # a second controller: refused
            if self.writer is None or self.writer != cid:
                quiet = self.last_write is None or now - self.last_write > _NEW_SESSION_S
                if self.twin.k_first is not None and quiet:
                    self.twin.reset()          # a new session starts at rest
                self.sessions += 1
                self.twin.events.append(TwinEvent("session", self.twin.k, now, f"conn {cid}"))
            self.writer = cid
            self.last_write = now
            self.tripped = False
            bits = list(self.twin.coils.as_tuple())
            for a, b in new.items():
                if a in self._coil_out:        # other coils (spare, the e-stop's) are not outputs
                    bits[self._coil_out[a]] = b
            self.twin.write(Outputs(*bits))
            self._regs = self._encode()
        return True


    def _alive(self, cid: int) -> bool:
        """True if connection ``cid`` is still open (a closed peer reads as EOF)."""
        c = self._conns.get(cid)
        if c is None:
            return False
        try:
            return c.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT) != b""
        except BlockingIOError:
            return True
        except OSError:
            return False


def _realtime_thread() -> str:
    """SCHED_FIFO (priority 20) for the calling thread if the OS allows it, like a valve
    terminal's firmware; otherwise the normal scheduler. Returns what it got."""
    import os

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(20))  # type: ignore[attr-defined]
        return "SCHED_FIFO"
    except (AttributeError, PermissionError, OSError):
        return "SCHED_OTHER"


def _recv_exact(conn: socket.socket, n: int) -> bytes | None:
    buf = b""
    while len(buf) < n:
        chunk = conn.recv(n - len(buf))
        if not chunk:
            return None
        buf += chunk
    return buf


def serve_forever(server: RigServer, *, status_every_s: float = 5.0,
                  echo: Any = print) -> None:
    """Run ``server`` until Ctrl-C / SIGTERM, printing a status line now and then."""
    server.start()
    try:
        last = time.monotonic()
        while True:
            time.sleep(0.1)
            if time.monotonic() - last >= status_every_s:
                last = time.monotonic()
                with server.lock:
                    tw = server.twin
                    m = tw.published
                    echo(f"t = {tw.k * tw.Ts:8.2f} s  y = {m.y * 1e3:7.2f} mm  writer: "
                         f"{'yes' if server.writer is not None else 'no '}  watchdog trips: "
                         f"{server.trips}  sessions: {server.sessions}")
    finally:
        server.stop()
        _ = math
