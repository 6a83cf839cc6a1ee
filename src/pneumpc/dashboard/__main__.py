"""``python -m pneumpc.dashboard``: the server alone (what ``rig run --live`` starts as its child).

Use ``pneumpc dashboard`` by hand; this entry takes the same options plus
``--live-port`` and reads the stop token from the environment
(:data:`pneumpc.dashboard.server.TOKEN_ENV`), never from its command line.
"""

from __future__ import annotations

import argparse
import os

from pneumpc.dashboard.server import TOKEN_ENV, serve


def main(argv: list[str] | None = None) -> None:
    """Parse the options and serve until terminated."""
    ap = argparse.ArgumentParser(prog="python -m pneumpc.dashboard")
    ap.add_argument("roots", nargs="*")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=8050)
    ap.add_argument("--live-port", type=int, default=None)
    ap.add_argument("--nice", type=int, default=0)
    a = ap.parse_args(argv)
    serve(a.roots, host=a.host, port=a.port, live_port=a.live_port, token=os.environ.get(TOKEN_ENV) or None,
          nice=a.nice)


if __name__ == "__main__":
    main()
