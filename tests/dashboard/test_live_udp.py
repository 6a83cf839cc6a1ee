"""The loop's live publisher and the dashboard's hub over real UDP on loopback (SPEC 18)."""

from __future__ import annotations

import asyncio
import socket
import time

import pytest

from pneumpc.dashboard.live import LiveHub
from pneumpc.rig.live import SAMPLE_FIELDS, LivePublisher, decode, encode_sample, encode_stop


def test_sample_round_trip():
    row = {f: float(i) for i, f in enumerate(SAMPLE_FIELDS)}
    row["fallback"] = "overrun"
    kind, got = decode(encode_sample(row))
    assert kind == "S"
    assert got == {**{f: float(i) for i, f in enumerate(SAMPLE_FIELDS)}, "fallback": 1.0}
    with pytest.raises(ValueError, match="unknown live datagram kind"):
        decode(b"Z123")
    with pytest.raises(ValueError, match="expected"):
        decode(b"S" + bytes(7))
    with pytest.raises(ValueError, match="port"):
        LivePublisher(0)


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def test_publisher_never_blocks_without_a_dashboard():
    pub = LivePublisher(_free_udp_port())          # nobody listens there
    t0 = time.perf_counter()
    for k in range(5000):
        pub.publish({"k": k, "t_s": k * 0.01})
    dt = time.perf_counter() - t0
    assert pub.sent + pub.dropped == 5000
    assert not pub.poll_stop()
    pub.close()
    assert dt < 5.0          # generous: no call waited (a blocking send would hang here)


def test_samples_reach_the_hub_in_order_and_a_stop_needs_the_token():
    async def scenario():
        hub = LiveHub(token="tok-123")
        port = await hub.listen("127.0.0.1", 0)
        pub = LivePublisher(port, token="tok-123")
        pub.info(experiment="PTest5", circuit="DPC")
        for k in range(300):          # paced as a loop does (a burst may overflow the receive buffer)
            pub.publish({"k": k, "t_s": k * 0.01, "y_m": k * 1e-4})
            if k % 10 == 9:
                await asyncio.sleep(0.002)
        await asyncio.sleep(0.2)
        got = [s["k"] for s in hub.samples]
        # a forged stop datagram from another socket, with the wrong token: refused by the loop
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        other.sendto(encode_stop("guess"), pub._sock.getsockname())
        other.close()
        await asyncio.sleep(0.05)
        forged = pub.poll_stop()
        refused = pub.refused_stops
        status_wrong, _ = hub.request_stop("nope")
        await asyncio.sleep(0.05)
        after_wrong = pub.poll_stop()
        status_ok, _ = hub.request_stop("tok-123")
        await asyncio.sleep(0.05)
        stopped = pub.poll_stop()
        pub.end(status="incomplete", reason="stopped from the dashboard")
        await asyncio.sleep(0.05)
        end = hub.end
        status_after_end, _ = hub.request_stop("tok-123")
        hub.close()
        pub.close()
        return got, hub.info, forged, refused, status_wrong, after_wrong, status_ok, stopped, end, status_after_end

    got, info, forged, refused, s_wrong, after_wrong, s_ok, stopped, end, s_end = asyncio.run(scenario())
    assert got == list(range(300)) and info["experiment"] == "PTest5"
    assert not forged and refused == 1
    assert s_wrong == 403 and not after_wrong
    assert s_ok == 202 and stopped
    assert end == {"status": "incomplete", "reason": "stopped from the dashboard"}
    assert s_end == 409
