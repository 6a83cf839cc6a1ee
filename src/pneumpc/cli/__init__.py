"""The ``pneumpc`` command line (SPEC 10.2).

Sub-commands live in their own modules and are imported only when called,
so ``pneumpc --help`` starts fast. Exit status: 0 success, 2 bad usage or
bad input (the message says what and how to fix), 1 internal failure.
"""

from __future__ import annotations

import importlib
import sys
from typing import Any

import click

from pneumpc._version import __version__
from pneumpc.errors import PneumpcConfigError, PneumpcInputError

#: command name -> (module, attribute, one-line help)
COMMANDS: dict[str, tuple[str, str, str]] = {
    "identify": ("pneumpc.cli.identify", "identify",
                 "Fit the SPEC 8 models (valve, pump, arx, friction); calibrate the twin to a log (SPEC 15)."),
    "params": ("pneumpc.cli.params", "params", "Show or export the model parameters in force."),
    "bench": ("pneumpc.cli.bench", "bench", "DVMPC solve-time benchmark (SPEC 5.4), JSON with --json."),
    "run": ("pneumpc.cli.run", "run", "Run one experiment (PTest1..6, VTest1..6, DPC-long, VC-long, ...)."),
    "reproduce": ("pneumpc.cli.run", "reproduce", "Run all experiments in parallel; write the report."),
    "experiments": ("pneumpc.cli.run", "experiments", "List the registered experiments."),
    "openloop": ("pneumpc.cli.openloop", "openloop", "Run a plant open loop through a mode schedule."),
    "calibrate": ("pneumpc.cli.openloop", "calibrate", "VC tank pre-charge calibration of the pump bounds (JSON)."),
    "rig": ("pneumpc.cli.rig", "rig", "Run a rig: virtual rig over Modbus TCP, real-time loop, faults (SPEC 13)."),
    "study": ("pneumpc.cli.study", "study", "Sweeps and multi-objective tuning on Dask (SPEC 12)."),
    "compare": ("pneumpc.cli.results", "compare",
                "Compare finished runs: overlay figures, metrics table, compare.html (SPEC 17.3)."),
    "export": ("pneumpc.cli.results", "export", "Export a finished run for MATLAB (.mat) or as CSV."),
    "keys": ("pneumpc.cli.keys", "keys",
             "List every configuration key --set accepts: type, unit, default, range, meaning."),
    "dashboard": ("pneumpc.cli.dashboard", "dashboard",
                  "Local web app: runs, compare, studies, live rig runs (SPEC 18)."),
}


class LazyGroup(click.Group):
    """A click group whose sub-commands are imported on first use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        module, attr, _ = COMMANDS[name]
        return getattr(importlib.import_module(module), attr)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, COMMANDS[name][2]) for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="pneumpc")
def cli() -> None:
    """pneumpc: energy-saving position control of pneumatic actuators."""


def main(argv: list[str] | None = None) -> Any:
    """Entry point of the ``pneumpc`` script, mapping errors to exit codes."""
    try:
        return cli.main(args=argv, prog_name="pneumpc", standalone_mode=False)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.ClickException as exc:  # bad usage: click's own message
        exc.show()
        sys.exit(2)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        sys.exit(130)
    except (PneumpcConfigError, PneumpcInputError) as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(2)
    except Exception as exc:  # internal failure
        click.echo(f"internal error ({type(exc).__name__}): {exc}", err=True)
        click.echo("please report this with the command you ran", err=True)
        sys.exit(1)
