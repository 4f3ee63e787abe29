"""The command line: every command module registers its command, loaded only when used."""

from __future__ import annotations

import subprocess
import sys

from typer.testing import CliRunner

from agpipe.cli.main import app, command_modules

runner = CliRunner()


def test_every_command_module_registers_its_command() -> None:
    names = command_modules()
    assert {"plan", "plan-batch", "ingest", "simulate"} <= set(names)
    for name in names:
        result = runner.invoke(app, [name, "--help"])
        assert result.exit_code == 0, f"{name}: {result.output}"
        assert f"agpipe {name}" in result.output.replace("\n", " ") or "Usage" in result.output


def test_version_and_unknown_command() -> None:
    assert runner.invoke(app, ["--version"]).output.startswith("agpipe ")
    result = runner.invoke(app, ["teleport"])
    assert result.exit_code == 2 and "No such command" in result.output


def test_plan_does_not_import_the_heavy_stacks() -> None:
    """A plan pays only for what it uses: no Dask, Rerun or matplotlib import."""
    code = (
        "import sys\n"
        "from typer.testing import CliRunner\n"
        "from agpipe.cli.main import app\n"
        "r = CliRunner().invoke(app, ['plan', '--help'])\n"
        "assert r.exit_code == 0, r.output\n"
        "names = ('dask', 'distributed', 'rerun', 'matplotlib', 'foxglove')\n"
        "heavy = [m for m in names if m in sys.modules]\n"
        "print(','.join(heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"agpipe plan imported {out.stdout.strip()}"
