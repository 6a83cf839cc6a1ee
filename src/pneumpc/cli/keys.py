"""``pneumpc keys``: every configuration key ``--set`` accepts (SPEC 17.3).

The table comes from :func:`pneumpc.experiments.keys.key_table` (the
dataclasses' documentation); ``--markdown`` prints ``docs/keys.md``.
"""

from __future__ import annotations

import click

__all__ = ["keys"]


@click.command("keys")
@click.option("--controller", "kind", type=click.Choice(["dvmpc", "smc", "pid", "mpc"]), default="dvmpc",
              show_default=True, help="Controller kind whose controller.* keys to list.")
@click.option("--markdown", is_flag=True,
              help="Print docs/keys.md (every controller kind): pneumpc keys --markdown > docs/keys.md")
@click.option("--grep", "pattern", default=None, metavar="TEXT",
              help="Only keys whose name or meaning contains TEXT (case-insensitive).")
def keys(kind: str, markdown: bool, pattern: str | None) -> None:
    """List every configuration key: type, unit, default, range, meaning (and the value the
    default reading 'rig' sets, where it sets one)."""
    from pneumpc.experiments.keys import _fmt, key_table, keys_markdown

    if markdown:
        click.echo(keys_markdown(), nl=False)
        click.echo("")
        return
    rows = key_table(kind=kind)
    if pattern:
        p = pattern.lower()
        rows = [r for r in rows if p in r.key.lower() or p in r.meaning.lower()]
    w = max((len(r.key) for r in rows), default=3)
    for r in rows:
        rig = f" (rig: {_fmt(r.rig)})" if r.rig is not None else ""
        click.echo(f"{r.key:<{w}}  {r.type:<12} [{r.unit}]  default {_fmt(r.default)}{rig}; "
                   f"range {r.range}")
        click.echo(f"{'':<{w}}  {r.meaning}")
