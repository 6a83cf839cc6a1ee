"""The dashboard's side of a live run: the UDP receiver, the sample buffer, SSE batches (SPEC 18).

:class:`LiveHub` keeps the last samples a loop published
(:class:`pneumpc.rig.live.LivePublisher`), the run's information, alarms and
end, and the publisher's address (for a stop request). ``/api/live``
streams them as Server-Sent Events: one event every :data:`PUSH_S` (20 a
second) holding the samples that arrived since the last one, so a sample
reaches the browser at most one push period plus the transport after the
loop published it.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import hmac
import json
import os
import socket
import time
from typing import Any, AsyncIterator

from pneumpc.rig.live import decode, encode_stop

__all__ = ["LiveHub", "PUSH_S"]

#: period of the SSE pushes [s]
PUSH_S = 0.05
#: samples sent to a client when it connects (the recent history) [-]
HISTORY = 3000


def _nice() -> int | None:
    try:
        return os.getpriority(os.PRIO_PROCESS, 0)
    except (AttributeError, OSError):
        return None


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, hub: "LiveHub") -> None:
        self.hub = hub

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.hub._transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.hub.feed(data, addr)


class LiveHub:
    """Live samples of one rig run at a time, for the dashboard.

    Parameters
    ----------
    token : str, optional
        The stop token; None disables stopping (a stop request gets 403).
    capacity : int
        Samples kept (the oldest are dropped) [-].
    """

    def __init__(self, token: str | None = None, capacity: int = 12000) -> None:
        self.token = token
        self.samples: collections.deque[dict[str, Any]] = collections.deque(maxlen=int(capacity))
        self.seq = 0                     # samples received since start
        self.bad = 0                     # undecodable datagrams
        self.info: dict[str, Any] = {}
        self.end: dict[str, Any] | None = None
        self.alarms: collections.deque[dict[str, Any]] = collections.deque(maxlen=100)
        self.publisher: tuple[str, int] | None = None
        self.stop_requested: float | None = None
        self.port: int | None = None
        self._transport: asyncio.DatagramTransport | None = None
        self._state = 0                  # bumped when info / alarms / end change

    # -- receiving --------------------------------------------------------
    async def listen(self, host: str = "127.0.0.1", port: int = 0) -> int:
        """Open the UDP live port on ``host`` (0: any free port); returns the port."""
        loop = asyncio.get_running_loop()
        transport, _ = await loop.create_datagram_endpoint(lambda: _Protocol(self), local_addr=(host, port))
        self._transport = transport
        sock = transport.get_extra_info("socket")
        if sock is not None:             # room for ~20 s of samples while the event loop is busy
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        self.port = int(transport.get_extra_info("sockname")[1])
        return self.port

    def close(self) -> None:
        """Close the UDP port."""
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    def feed(self, data: bytes, addr: tuple[str, int] | None = None) -> None:
        """Take one datagram (from the UDP port, or a test)."""
        try:
            kind, payload = decode(data)
        except (ValueError, UnicodeDecodeError):
            self.bad += 1
            return
        if kind == "X":                  # stop requests go the other way
            self.bad += 1
            return
        if addr is not None:
            self.publisher = addr
        if kind == "S":
            self.seq += 1
            payload["seq"] = self.seq
            payload["recv_s"] = time.time()
            self.samples.append(payload)
        elif kind == "I":                # a new run: forget the previous one
            self.info = payload
            self.end = None
            self.alarms.clear()
            self.samples.clear()
            self.stop_requested = None
            self._state += 1
        elif kind == "A":
            self.alarms.append(payload)
            self._state += 1
        elif kind == "E":
            self.end = payload
            self._state += 1

    # -- state --------------------------------------------------------------
    def stats(self) -> dict[str, Any]:
        """Counters for the live page: samples received, kept, bad datagrams, last lag [ms]."""
        last = self.samples[-1] if self.samples else None
        lag = None
        if last is not None and last.get("wall_s") is not None:
            lag = (last["recv_s"] - last["wall_s"]) * 1e3
        return {"received": self.seq, "kept": len(self.samples), "bad": self.bad,
                "receive_lag_ms": lag, "port": self.port, "allow_stop": self.token is not None,
                "stop_requested": self.stop_requested is not None, "nice": _nice()}

    def snapshot(self) -> dict[str, Any]:
        """The state without samples (``/api/live/state``)."""
        return {"info": self.info, "end": self.end, "alarms": list(self.alarms), "stats": self.stats()}

    def since(self, seq: int, limit: int = HISTORY) -> list[dict[str, Any]]:
        """Samples with ``seq`` greater than ``seq`` (at most the last ``limit``)."""
        out: list[dict[str, Any]] = []
        for s in reversed(self.samples):
            if s["seq"] <= seq or len(out) >= limit:
                break
            out.append(s)
        out.reverse()
        return out

    # -- stopping ---------------------------------------------------------
    def request_stop(self, token: str | None) -> tuple[int, str]:
        """Relay a stop request to the loop; ``(HTTP status, message)``.

        403 unless stopping is enabled and ``token`` is the run's; 409 when
        no run is live; 202 when the request was sent.
        """
        if self.token is None:
            return 403, "stopping is disabled: start the run with --allow-stop"
        if not token or not hmac.compare_digest(token.encode(), self.token.encode()):
            return 403, "wrong or missing stop token (it is printed when the run starts)"
        if self.publisher is None or self.end is not None or self._transport is None:
            return 409, "no live run to stop"
        self._transport.sendto(encode_stop(self.token), self.publisher)
        self.stop_requested = time.time()
        self._state += 1
        return 202, "stop requested: outputs off, the run ends and its record is kept"

    # -- SSE --------------------------------------------------------------
    async def events(self, history: int = HISTORY, push_s: float = PUSH_S) -> AsyncIterator[str]:
        """Server-Sent Events: ``data: {samples, info, end, alarms, stats}`` every ``push_s`` when
        something changed, a comment line every second otherwise."""
        seq = max(0, self.seq - int(history))
        state = -1
        quiet = 0.0
        yield "retry: 1000\n\n"
        while True:
            new = self.since(seq, limit=HISTORY)
            changed = state != self._state
            if new or changed:
                if new:
                    seq = new[-1]["seq"]
                state = self._state
                msg = {"samples": new, "stats": self.stats()}
                if changed:
                    msg.update(info=self.info, end=self.end, alarms=list(self.alarms))
                yield "data: " + json.dumps(msg, allow_nan=False) + "\n\n"
                quiet = 0.0
            else:
                quiet += push_s
                if quiet >= 1.0:
                    yield ": keep-alive\n\n"
                    quiet = 0.0
            await asyncio.sleep(push_s)
