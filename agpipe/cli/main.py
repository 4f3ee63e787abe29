"""The ``agpipe`` command line.

Each command lives in its own module under :mod:`agpipe.cli`, named after the command with
hyphens as underscores (``plan-batch`` in ``plan_batch.py``), and exposes ``register(app)``.
Modules are found without importing them and imported only when their command runs, so
``agpipe plan`` does not pay for importing Dask, Rerun or matplotlib.

:func:`main` is the one place where whatever a command raises becomes an exit status
(:class:`~agpipe.errors.ExitStatus`), always with one ``error: ...`` line on stderr: domain
errors (:class:`~agpipe.errors.AgpipeError`) and usage errors (a bad or missing option, named by
its flag) exit 2, Ctrl-C exits 130, and anything else is a bug: exit 3, with the traceback saved
to a file whose path the line gives. ``agpipe`` with no command is a usage error too: the plain
help (no boxes) on stderr, then the ``error:`` line, exit 2.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
from collections.abc import Sequence
from typing import Any

import typer
from typer.core import TyperGroup

try:
    from typer._click import exceptions as _cli_errors
except ImportError:  # typer before 0.26 uses click itself
    from click import exceptions as _cli_errors  # type: ignore[no-redef]

import agpipe
from agpipe.cli.options import one_line
from agpipe.errors import AgpipeError, ExitStatus
from agpipe.files import save_traceback

__all__ = ["app", "command_modules", "main", "run"]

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


def _error(message: str) -> None:
    typer.echo("error: " + one_line(message), err=True)


def _plain_help(ctx: Any) -> str:
    """The help of ``ctx``'s command as plain text (no boxes, no colours)."""
    command = ctx.command
    mode = getattr(command, "rich_markup_mode", None)
    command.rich_markup_mode = None
    try:
        return str(ctx.get_help())
    finally:
        command.rich_markup_mode = mode


def _usage_hint(err: _cli_errors.UsageError) -> str:
    ctx = err.ctx
    if ctx is None:
        return ""
    return f" (see '{ctx.command_path} --help')"


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv`` (default: ``sys.argv[1:]``) and return its exit status."""
    args = list(sys.argv[1:] if argv is None else argv)
    command = typer.main.get_command(app)
    if not args:
        # No command is a usage error like any other: the plain help, one error line, exit 2.
        with command.make_context("agpipe", [], resilient_parsing=True) as ctx:
            typer.echo(_plain_help(ctx), err=True)
        _error("no command given; choose one of the commands above (see 'agpipe --help')")
        return ExitStatus.BAD_INPUT
    try:
        # Not standalone: Typer then returns the code of an Exit and raises everything else.
        status = command.main(args=args, prog_name="agpipe", standalone_mode=False)
    except typer.Exit as done:
        return int(done.exit_code)
    except AgpipeError as err:
        _error(str(err))
        return ExitStatus.BAD_INPUT
    except _cli_errors.UsageError as err:
        _error(err.format_message() + _usage_hint(err))
        return ExitStatus.BAD_INPUT
    except _cli_errors.ClickException as err:  # e.g. a file option that cannot be opened
        _error(err.format_message())
        return ExitStatus.BAD_INPUT
    except (typer.Abort, KeyboardInterrupt):
        _error("interrupted")
        return ExitStatus.INTERRUPTED
    except Exception as err:
        saved = save_traceback(err, args)
        where = f"traceback saved to {saved}" if saved else "the traceback could not be saved"
        _error(
            f"internal error, a bug in agpipe {agpipe.__version__}: {type(err).__name__}: {err} "
            f"({where}; please report it)"
        )
        return ExitStatus.INTERNAL
    return status if isinstance(status, int) and not isinstance(status, bool) else ExitStatus.OK


def run() -> None:
    """Console-script entry point (``agpipe``): :func:`main` and exit with its status."""
    sys.exit(main())
