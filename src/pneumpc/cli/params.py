"""``pneumpc params``: show the parameters in force, with units and sources."""

from __future__ import annotations

from pathlib import Path

import click

from pneumpc.params import DEFAULT_PARAMS, field_info, load_params, save_params


@click.command("params")
@click.option("--file", "path", type=click.Path(dir_okay=False, path_type=Path),
              help="Start from this TOML parameter file instead of the defaults.")
@click.option("--export", type=click.Path(dir_okay=False, path_type=Path),
              help="Write the parameters as TOML to this file (edit it, then pass it back with --params).")
def params(path: Path | None, export: Path | None) -> None:
    """Show every model parameter with its unit and source (given/assumed/calibrated)."""
    p = load_params(path) if path is not None else DEFAULT_PARAMS
    if export is not None:
        save_params(p, export)
        click.echo(f"wrote {export}")
        return
    rows = field_info(p)
    width = max(len(r["key"]) for r in rows)
    for r in rows:
        click.echo(f"{r['key']:<{width}}  {r['value']!s:<24} {r['unit']:<12} {r['source']:<10} {r['doc']}")
