"""The ``agpipe`` command line.

Each command lives in its own module under :mod:`agpipe.cli`, named after the command with
hyphens as underscores (``plan-batch`` in ``plan_batch.py``), and exposes ``register(app)``.
Modules are found without importing them and imported only when their command runs, so
``agpipe plan`` does not pay for importing Dask, Rerun or matplotlib. Domain errors
(:class:`~agpipe.errors.AgpipeError`) become one ``error: ...`` line on stderr and exit status 2.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
from typing import Any

import typer
from typer.core import TyperGroup

import agpipe
from agpipe.errors import AgpipeError

__all__ = ["app", "command_modules", "run"]

_NOT_COMMANDS = {"main", "options"}


def command_modules() -> dict[str, str]:
    """Command name -> module name of every command module (found without importing them)."""
    import agpipe.cli as pkg

    return {
        info.name.replace("_", "-"): f"agpipe.cli.{info.name}"
        for info in pkgutil.iter_modules(pkg.__path__)
        if info.name not in _NOT_COMMANDS and not info.name.startswith("_")
    }


class _LazyGroup(TyperGroup):
    """A click group whose subcommands are imported on first use."""

    def list_commands(self, ctx: Any) -> list[str]:
        return sorted(set(super().list_commands(ctx)) | set(command_modules()))

    def get_command(self, ctx: Any, cmd_name: str) -> Any:
        existing = super().get_command(ctx, cmd_name)
        if existing is not None:
            return existing
        module_name = command_modules().get(cmd_name)
        if module_name is None:
            return None
        module = importlib.import_module(module_name)
        sub = typer.Typer(pretty_exceptions_enable=False)
        module.register(sub)
        command = typer.main.get_group(sub).get_command(ctx, cmd_name)
        if command is None:
            raise RuntimeError(f"module {module_name} does not register command {cmd_name!r}")
        self.add_command(command, cmd_name)
        return command


app = typer.Typer(
    name="agpipe",
    cls=_LazyGroup,
    help="Energy-aware drive/fly planning and log analysis for air-ground robots.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"agpipe {agpipe.__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version."
    ),
) -> None:
    """agpipe: plan drive/fly paths over DEMs, learn the robot from its logs, replay both."""


def run() -> None:
    """Console-script entry point: domain errors that escape a command become one ``error:``
    line and exit status 2 (commands normally do this themselves with ``handle_errors``)."""
    try:
        app()
    except AgpipeError as err:
        typer.echo(f"error: {err}", err=True)
        sys.exit(2)
