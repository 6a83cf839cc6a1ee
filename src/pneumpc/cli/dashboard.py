"""``pneumpc dashboard`` (SPEC 18): the local web app over result folders.

A port in use, a folder that does not exist or a missing ``dashboard``
extra is exit 2 with a message naming the value and the fix.
"""

from __future__ import annotations

from pathlib import Path

import click

__all__ = ["dashboard"]


@click.command("dashboard")
@click.argument("results", nargs=-1, type=click.Path(path_type=Path))
@click.option("--host", default="127.0.0.1", show_default=True,
              help="Address to bind. Anything but loopback lets whoever reaches it read every served "
                   "run's metrics and time series (read-only).")
@click.option("--port", type=int, default=8050, show_default=True, help="HTTP port (0: any free port).")
def dashboard(results: tuple[Path, ...], host: str, port: int) -> None:
    """Browse the runs, reproductions and studies under RESULTS folders (default: results/)."""
    from pneumpc.errors import PneumpcInputError

    try:
        import starlette  # noqa: F401
        import uvicorn  # noqa: F401
    except ImportError as exc:
        raise PneumpcInputError(f"the dashboard needs the 'dashboard' extra ({exc.name} is missing): "
                                "pip install 'pneumpc[dashboard]'") from None
    from pneumpc.dashboard.discover import Catalog
    from pneumpc.dashboard.server import is_loopback, serve

    roots = list(results) or [Path("results")]
    Catalog(roots)                        # a missing folder: exit 2 before binding
    if not is_loopback(host):
        click.echo(f"warning: binding {host}: anyone who can reach {host}:{port} can read every run "
                   "served here (metrics, time series, paths); there is no login", err=True)
    click.echo("Ctrl-C stops the dashboard", err=True)
    serve(roots, host=host, port=port)
