"""Serve the dashboard (uvicorn), in this process or as a child of ``rig run --live`` (SPEC 18).

:func:`serve` is ``pneumpc dashboard``. :func:`start_child` starts the same
server in its own process (so the web server never competes with the rig
loop for the interpreter lock) with a UDP live port, and returns once it
is listening, with its URL and live port.
"""

from __future__ import annotations

import asyncio
import ipaddress
import os
import select
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence, TextIO

from pneumpc.errors import PneumpcInputError

__all__ = ["serve", "start_child", "DashboardChild", "is_loopback", "TOKEN_ENV"]

#: environment variable that hands the stop token to a child server (never on its command line)
TOKEN_ENV = "PNEUMPC_DASHBOARD_TOKEN"


def is_loopback(host: str) -> bool:
    """True if ``host`` is a loopback address or ``localhost``."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _bind(host: str, port: int) -> socket.socket:
    if not isinstance(port, int) or not 0 <= port < 65536:
        raise PneumpcInputError(f"--port {port!r} must be an integer in 0..65535 (0: any free port)")
    fam = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(fam, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise PneumpcInputError(f"cannot listen on {host}:{port} ({exc.strerror or exc}); "
                                "choose another --port (0: any free port) or --host") from None
    sock.listen(128)
    sock.set_inheritable(True)
    return sock


def serve(roots: Sequence[str | Path], *, host: str = "127.0.0.1", port: int = 8050,
          live_port: int | None = None, token: str | None = None, out: TextIO | None = None,
          nice: int = 0) -> None:
    """Serve the dashboard until interrupted.

    Parameters
    ----------
    roots : sequence of path
        Result folders to browse.
    host : str
        Address to bind (default loopback; any other exposes every served
        folder's metrics and time series to that network, read-only).
    port : int
        HTTP port (0: any free port; the one chosen is printed).
    live_port : int, optional
        Open a UDP live port for a rig loop's publisher (0: any free port).
    token : str, optional
        Enables the stop request with this token (``--allow-stop``).
    out : file, optional
        Where the start lines go (default stdout): ``dashboard: URL`` and,
        with a live port, ``live-udp: PORT``.
    nice : int
        Change of this process's nice value (negative: more CPU share under
        load; kept as it is where the OS does not permit it).
    """
    import uvicorn

    from pneumpc.dashboard.app import create_app
    from pneumpc.dashboard.live import LiveHub

    out = out or sys.stdout
    if nice:
        try:
            os.nice(nice)
        except OSError:          # not permitted: run at the normal share
            pass
    sock = _bind(host, port)
    allowed = None if is_loopback(host) else ["*"]
    hub = LiveHub(token=token)
    app = create_app(roots, live=hub, live_port=live_port, allowed_hosts=allowed)
    # an open /api/live stream never ends by itself: give it 1 s at shutdown, then close it
    config = uvicorn.Config(app, log_level="warning", access_log=False, lifespan="on",
                            timeout_graceful_shutdown=1)
    server = uvicorn.Server(config)
    bound = sock.getsockname()[1]
    shown = f"[{host}]" if ":" in host else host

    async def main() -> None:
        task = asyncio.create_task(server.serve(sockets=[sock]))
        while not server.started and not task.done():
            await asyncio.sleep(0.02)
        if server.started:
            print(f"dashboard: http://{shown}:{bound}/", file=out, flush=True)
            if hub.port is not None:
                print(f"live-udp: {hub.port}", file=out, flush=True)
        await task

    try:
        asyncio.run(main())
    except KeyboardInterrupt:
        pass
    finally:
        sock.close()


@dataclass
class DashboardChild:
    """A dashboard server in a child process (:func:`start_child`)."""

    process: subprocess.Popen
    url: str
    live_port: int

    def stop(self, timeout: float = 5.0) -> None:
        """End the server (SIGTERM, then SIGKILL after ``timeout`` [s])."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()


def start_child(roots: Sequence[str | Path], *, host: str = "127.0.0.1", port: int = 8050,
                token: str | None = None, live: bool = True, timeout: float = 60.0) -> DashboardChild:
    """Start the dashboard server (with a UDP live port) in a child process; return once it listens.

    Parameters
    ----------
    roots : sequence of path
        Result folders it serves beside the live page.
    host, port :
        HTTP address (port 0: any free port).
    token : str, optional
        Stop token (``--allow-stop``), passed in the environment.
    live : bool
        Open the UDP live port (``live_port`` of the result; -1 without).
    timeout : float
        Longest wait for the server to listen [s].

    Raises
    ------
    PneumpcInputError
        The server did not start (its message is included).
    """
    env = dict(os.environ)
    env.pop(TOKEN_ENV, None)
    if token:
        env[TOKEN_ENV] = token
    # a live child asks for a larger CPU share (nice -10 where permitted): on a loaded machine a
    # normal-priority server was seen to hold samples back for up to 0.5 s (docs/dashboard.md)
    cmd = [sys.executable, "-m", "pneumpc.dashboard", "--host", host, "--port", str(port),
           *(["--live-port", "0", "--nice", "-10"] if live else []), *[str(r) for r in roots]]
    errlog = tempfile.TemporaryFile(mode="w+")      # never a pipe nobody drains (it could fill)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=errlog, env=env)
    url = None
    udp: int | None = -1 if not live else None
    t_end = time.monotonic() + timeout
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    buf = b""                        # read unbuffered: select() does not see a buffered line
    while time.monotonic() < t_end and (url is None or udp is None):
        if not select.select([fd], [], [], 0.1)[0]:
            if proc.poll() is not None:
                break
            continue
        chunk = os.read(fd, 4096)
        if not chunk:
            break
        buf += chunk
        while b"\n" in buf:
            raw, buf = buf.split(b"\n", 1)
            line = raw.decode(errors="replace")
            if line.startswith("dashboard: "):
                url = line.split(" ", 1)[1].strip()
            elif line.startswith("live-udp: "):
                udp = int(line.split(" ", 1)[1])
    if url is None or udp is None:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        errlog.seek(0)
        err = errlog.read()
        raise PneumpcInputError(f"the live dashboard did not start on {host}:{port} within {timeout:g} s"
                                f"{': ' + err.strip().splitlines()[-1] if err and err.strip() else ''}; "
                                "choose another --live-port or run without --live")
    return DashboardChild(proc, url, udp)
