"""The ``agpipe`` command line.

Each command lives in its own module under :mod:`agpipe.cli` and exposes ``register(app)``;
this module discovers them, so adding a command never edits this file. Domain errors
(:class:`~agpipe.errors.AgpipeError`) become one ``error: ...`` line on stderr and exit status 2.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys

import typer

import agpipe
from agpipe.errors import AgpipeError

__all__ = ["app", "run"]

app = typer.Typer(
    name="agpipe",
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


def _register_commands() -> None:
    import agpipe.cli as pkg

    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        if info.name in {"main", "options"} or info.name.startswith("_"):
            continue
        module = importlib.import_module(f"agpipe.cli.{info.name}")
        register = getattr(module, "register", None)
        if callable(register):
            register(app)


_register_commands()


def run() -> None:
    """Console-script entry point: domain errors become one ``error:`` line and exit status 2."""
    import click

    try:
        code = app(standalone_mode=False)
    except AgpipeError as err:
        typer.echo(f"error: {err}", err=True)
        sys.exit(2)
    except click.exceptions.Abort:
        typer.echo("error: aborted", err=True)
        sys.exit(130)
    except click.ClickException as err:
        err.show()
        sys.exit(err.exit_code)
    sys.exit(code if isinstance(code, int) else 0)
