"""A local web dashboard for runs, reproductions, studies and live rig runs (SPEC 18).

``pneumpc dashboard [RESULTS_DIR ...]`` serves :func:`pneumpc.dashboard.app.create_app`
with uvicorn (:func:`pneumpc.dashboard.server.serve`); ``pneumpc rig run ... --live``
starts it in a child process and publishes the loop's samples to it
(:mod:`pneumpc.rig.live`). Everything it shows is read from the run folders'
files (:mod:`pneumpc.dashboard.discover`); its assets are shipped in
``static/`` (uPlot vendored, MIT licence), nothing is fetched from a CDN.
Needs the ``dashboard`` extra (Starlette, uvicorn). See docs/dashboard.md.
"""

from __future__ import annotations

__all__ = ["create_app", "serve", "Catalog"]


def __getattr__(name: str):  # the web stack is an optional dependency: imported on use
    if name == "create_app":
        from pneumpc.dashboard.app import create_app
        return create_app
    if name == "serve":
        from pneumpc.dashboard.server import serve
        return serve
    if name == "Catalog":
        from pneumpc.dashboard.discover import Catalog
        return Catalog
    raise AttributeError(name)
