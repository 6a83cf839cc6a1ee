"""The dashboard's ASGI application: the page, the JSON API, the live stream (SPEC 18).

HTTP interface (all read-only but the stop request):

========================  ==========================================================
``GET /``                 the app (one page; ``#/runs``, ``#/run/NAME``,
                          ``#/compare?runs=A,B``, ``#/study/NAME``, ``#/live``)
``GET /static/{file}``    its script, style and the vendored uPlot (no CDN)
``GET /api/info``         version, served folders, whether a live run and stopping are on
``GET /api/runs``         the runs and studies: name, path, kind, group, experiment,
                          circuit, status, rmse_mm, msse_mm, energy_J, stalled
``GET /api/runs/{name}``  a run's metrics.json, status.json and its time series
                          down-sampled to ``?max_points=`` (default 3000, 0 = all)
``GET /api/studies/{name}`` a study's study.json, keys, one row per run, Pareto flags
``GET /api/live``         Server-Sent Events: the live samples as JSON batches
``GET /api/live/state``   the live run's information, end, alarms, counters
``POST /api/stop``        with ``--allow-stop``: header ``X-Pneumpc-Token`` or
                          ``{"token": ...}``; 403 otherwise, nothing changes
========================  ==========================================================
"""

from __future__ import annotations

import contextlib
import json
from importlib import resources
from pathlib import Path
from typing import Any, AsyncIterator, Sequence

from starlette.applications import Starlette
from starlette.middleware import Middleware
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response, StreamingResponse
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from pneumpc._version import __version__
from pneumpc.dashboard.discover import Catalog, load_series, read_json, study_table
from pneumpc.dashboard.live import LiveHub
from pneumpc.errors import PneumpcInputError

__all__ = ["create_app", "STATIC"]

#: the shipped assets (index.html, app.js, style.css, uPlot)
STATIC = Path(str(resources.files("pneumpc.dashboard") / "static"))


def _json(data: Any, status: int = 200) -> JSONResponse:
    return JSONResponse(data, status_code=status)


def create_app(roots: Sequence[str | Path], *, live: LiveHub | None = None, live_host: str = "127.0.0.1",
               live_port: int | None = None, allowed_hosts: Sequence[str] | None = None) -> Starlette:
    """The dashboard application over the folders ``roots``.

    Parameters
    ----------
    roots : sequence of path
        Result folders to browse (may be empty: live page only).
    live : LiveHub, optional
        The live-run hub; created here when ``live_port`` is given.
    live_host : str
        Address of the UDP live port.
    live_port : int, optional
        Open the UDP live port at start-up (0: any free port; the port is
        ``app.state.live.port``).
    allowed_hosts : sequence of str, optional
        ``Host`` headers accepted (DNS-rebinding guard); default: loopback names.
    """
    catalog = Catalog(roots)
    hub = live if live is not None else LiveHub()

    @contextlib.asynccontextmanager
    async def lifespan(app: Starlette) -> AsyncIterator[None]:
        if live_port is not None:
            await hub.listen(live_host, live_port)
        try:
            yield
        finally:
            hub.close()

    async def index(request: Request) -> Response:
        return FileResponse(STATIC / "index.html", media_type="text/html")

    async def info(request: Request) -> Response:
        return _json({"version": __version__, "roots": [str(r.path) for r in catalog.roots],
                      "live": hub.port is not None, "allow_stop": hub.token is not None})

    async def runs(request: Request) -> Response:
        return _json({"runs": catalog.entries()})

    def _resolve(name: str) -> Path | None:
        try:
            return catalog.resolve(name)
        except KeyError:
            return None

    async def run(request: Request) -> Response:
        name = request.path_params["name"]
        d = _resolve(name)
        if d is None or not ((d / "metrics.json").is_file() or (d / "status.json").is_file()):
            return _json({"error": f"no run named {name!r}; GET /api/runs lists them"}, 404)
        raw = request.query_params.get("max_points", "3000")
        try:
            mp = int(raw)
            series = load_series(d, mp)
        except (ValueError, PneumpcInputError):
            return _json({"error": f"max_points={raw!r} must be an integer >= 0 (0: every sample)"}, 400)
        return _json({"name": name, "path": str(d), "metrics": read_json(d / "metrics.json"),
                      "status": read_json(d / "status.json"), "series": series})

    async def study(request: Request) -> Response:
        name = request.path_params["name"]
        d = _resolve(name)
        if d is None or not (d / "study.json").is_file():
            return _json({"error": f"no study named {name!r}; GET /api/runs lists them (kind: study)"}, 404)
        return _json({"name": name, "path": str(d), **study_table(d)})

    async def live_stream(request: Request) -> Response:
        return StreamingResponse(hub.events(), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})

    async def live_state(request: Request) -> Response:
        return _json(hub.snapshot())

    async def stop(request: Request) -> Response:
        token = request.headers.get("x-pneumpc-token")
        if token is None:
            try:
                body = json.loads((await request.body()) or b"{}")
                token = body.get("token") if isinstance(body, dict) else None
            except ValueError:
                token = None
        status, message = hub.request_stop(token if isinstance(token, str) else None)
        return _json({"ok": status == 202, "message": message}, status)

    routes = [
        Route("/", index),
        Route("/api/info", info),
        Route("/api/runs", runs),
        Route("/api/runs/{name:path}", run),
        Route("/api/studies/{name:path}", study),
        Route("/api/live", live_stream),
        Route("/api/live/state", live_state),
        Route("/api/stop", stop, methods=["POST"]),
        Mount("/static", app=StaticFiles(directory=STATIC), name="static"),
    ]
    hosts = list(allowed_hosts) if allowed_hosts is not None else ["127.0.0.1", "localhost", "::1"]
    app = Starlette(routes=routes, lifespan=lifespan,
                    middleware=[Middleware(TrustedHostMiddleware, allowed_hosts=hosts)])
    app.state.live = hub
    app.state.catalog = catalog
    return app
