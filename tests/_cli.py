"""The command line in-process, for tests: ``run_cli(argv)`` is its exit code."""

from __future__ import annotations

from pneumpc.cli import main

__all__ = ["run_cli"]


def run_cli(argv: list[str]) -> int | str | None:
    """``pneumpc ARGV`` in this process; the exit code (0 when it returns normally)."""
    try:
        main(argv)
    except SystemExit as e:
        return e.code
    return 0
