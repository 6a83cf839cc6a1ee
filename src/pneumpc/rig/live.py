"""The rig loop's live publisher: samples to the dashboard, never blocking (SPEC 18).

The loop hands each recorded sample to :meth:`LivePublisher.publish`, which
packs it (``struct``, a few microseconds) and sends it as one UDP datagram
to the dashboard's live port on a **non-blocking** socket. A datagram that
the kernel cannot take at once (socket buffer full, nobody listening) is
dropped and counted -- the loop never waits for the dashboard. UDP on
loopback keeps the order and loses nothing while the reader keeps up.

The same socket carries the way back: a stop request relayed by the
dashboard (``--allow-stop``) is a datagram holding the run's token;
:meth:`LivePublisher.poll_stop` reads it without blocking and compares it
in constant time. A datagram without the right token changes nothing.

Messages (first byte = kind): ``S`` a sample (:data:`SAMPLE_FIELDS`, little
endian doubles), ``I`` run information (JSON), ``A`` an alarm (JSON),
``E`` the end of the run (JSON), ``X`` a stop request (token, UTF-8).
"""

from __future__ import annotations

import hmac
import json
import math
import socket
import struct
import time
from typing import Any

__all__ = ["LivePublisher", "SAMPLE_FIELDS", "decode", "encode_sample", "encode_json", "encode_stop"]

#: fields of a sample datagram, in order (SI; ``wall_s`` = time.time() when published [s])
SAMPLE_FIELDS = (
    "k", "t_s", "wall_s", "yd_m", "y_m", "pa_Pa", "pb_Pa", "pt_Pa", "n_a_rpm", "n_b_rpm",
    "mode", "pump_on", "e_system_J", "period_ms", "compute_ms", "io_ms", "overrun", "fallback",
)
_SAMPLE = struct.Struct("<" + "d" * len(SAMPLE_FIELDS))
#: largest JSON message [bytes] (well inside one loopback datagram)
MAX_JSON = 8192


def encode_sample(values: dict[str, Any]) -> bytes:
    """One sample datagram; a missing or non-numeric field is NaN (``fallback``: 1 if non-empty)."""
    out = []
    for f in SAMPLE_FIELDS:
        v = values.get(f, math.nan)
        if f == "fallback":
            v = 1.0 if v else 0.0
        try:
            out.append(float(v))
        except (TypeError, ValueError):
            out.append(math.nan)
    return b"S" + _SAMPLE.pack(*out)


def encode_json(kind: str, data: dict[str, Any]) -> bytes:
    """An ``I``, ``A`` or ``E`` datagram (JSON, cut to :data:`MAX_JSON` bytes is an error)."""
    if kind not in ("I", "A", "E"):
        raise ValueError(f"message kind {kind!r} must be 'I', 'A' or 'E'")
    body = json.dumps(data, default=str, allow_nan=False).encode()
    if len(body) > MAX_JSON:
        raise ValueError(f"live message of {len(body)} bytes exceeds {MAX_JSON}")
    return kind.encode() + body


def encode_stop(token: str) -> bytes:
    """A stop request datagram."""
    return b"X" + token.encode()


def decode(datagram: bytes) -> tuple[str, Any]:
    """``(kind, payload)`` of a datagram: a sample as a dict, JSON as a dict, a stop as its token.

    Raises
    ------
    ValueError
        A datagram of unknown kind or the wrong size.
    """
    if not datagram:
        raise ValueError("empty live datagram")
    kind = chr(datagram[0])
    body = datagram[1:]
    if kind == "S":
        if len(body) != _SAMPLE.size:
            raise ValueError(f"sample datagram of {len(body)} bytes, expected {_SAMPLE.size}")
        vals = _SAMPLE.unpack(body)
        return kind, {f: (None if math.isnan(v) else v) for f, v in zip(SAMPLE_FIELDS, vals)}
    if kind in ("I", "A", "E"):
        return kind, json.loads(body.decode())
    if kind == "X":
        return kind, body.decode(errors="replace")
    raise ValueError(f"unknown live datagram kind {kind!r}")


class LivePublisher:
    """Non-blocking sender of the loop's samples to a dashboard (SPEC 18).

    Parameters
    ----------
    port : int
        The dashboard's live (UDP) port on ``host``.
    host : str
        Where the dashboard listens (default loopback).
    token : str, optional
        The stop token; without it :meth:`poll_stop` never reports a stop.

    Attributes
    ----------
    sent, dropped : int
        Datagrams sent / dropped because the socket could not take them at once.
    """

    def __init__(self, port: int, host: str = "127.0.0.1", token: str | None = None) -> None:
        if not isinstance(port, int) or not 0 < port < 65536:
            raise ValueError(f"live port {port!r} must be an integer in 1..65535")
        self.addr = (host, port)
        self.token = token
        self.sent = 0
        self.dropped = 0
        self.refused_stops = 0
        self.alarms = 0
        #: how the run ended, sent by the caller with :meth:`end` (``status``, ``reason``)
        self.last_end: dict[str, Any] | None = None
        self._last_fallback = ""
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, 0))
        self._sock.setblocking(False)

    def _send(self, data: bytes) -> bool:
        try:
            self._sock.sendto(data, self.addr)
        except OSError:          # BlockingIOError (buffer full), nobody listening, ...: drop
            self.dropped += 1
            return False
        self.sent += 1
        return True

    def publish(self, row: dict[str, Any]) -> bool:
        """Send one sample (``row`` keys of :data:`SAMPLE_FIELDS`; ``wall_s`` set here).

        Returns False if it was dropped. Never blocks, never raises for a full
        socket or an absent dashboard.
        """
        vals = dict(row)
        vals["wall_s"] = time.time()
        return self._send(encode_sample(vals))

    def on_row(self, row: dict[str, Any]) -> bool:
        """The loop's hook for each recorded row: an alarm when its ``fallback`` reason
        appears or changes, then :meth:`publish`."""
        fb = row.get("fallback") or ""
        if fb and fb != self._last_fallback:
            self.alarms += 1
            self.alarm(t_s=row.get("t_s"), kind="fallback", message=str(fb)[:500])
        self._last_fallback = fb
        return self.publish(row)

    def info(self, **data: Any) -> bool:
        """Send the run's information (experiment, circuit, Ts, n_steps, ...)."""
        return self._send(encode_json("I", data))

    def alarm(self, **data: Any) -> bool:
        """Send an alarm (``t_s``, ``kind``, ``message``)."""
        return self._send(encode_json("A", data))

    def end(self, **data: Any) -> bool:
        """Send the end of the run (``status``, ``reason``)."""
        return self._send(encode_json("E", data))

    def poll_stop(self) -> bool:
        """True if a stop request with the right token arrived (never blocks)."""
        stop = False
        for _ in range(8):               # a few datagrams at most per call
            try:
                data = self._sock.recv(2048)
            except OSError:              # BlockingIOError: nothing waiting
                break
            if data[:1] == b"X" and self.token:
                if hmac.compare_digest(data[1:], self.token.encode()):
                    stop = True
                else:
                    self.refused_stops += 1
        return stop

    def close(self) -> None:
        """Close the socket."""
        self._sock.close()
