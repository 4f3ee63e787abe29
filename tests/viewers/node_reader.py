"""The TypeScript MCAP reader of Foxglove and Lichtblick (@mcap/core, protobufjs,
@foxglove/wasm-zstd and @foxglove/wasm-lz4) run under node, installed once per machine with
npm into a cache folder outside the repository (``$AGPIPE_NODE_CACHE``, default
``~/.cache/agpipe-node-test``).
Tests that use it skip, with the reason, where node or npm is absent or the install fails."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

PACKAGES = (
    "@mcap/core@2.2.2",
    "protobufjs@8.8.1",
    "@foxglove/wasm-zstd@1.0.1",
    "@foxglove/wasm-lz4@1.0.2",
)
SCRIPT = Path(__file__).with_name("read_mcap.mjs")


def cache_dir() -> Path:
    default = Path.home() / ".cache" / "agpipe-node-test"
    return Path(os.environ.get("AGPIPE_NODE_CACHE", str(default)))


def install() -> Path:
    """The cache folder with the packages installed (npm runs only when they are missing)."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        pytest.skip("node and npm are needed for the @mcap/core reader tests (not found)")
    root = cache_dir()
    stamp = root / (".installed-" + "-".join(p.replace("/", "_") for p in PACKAGES))
    if not stamp.is_file():
        root.mkdir(parents=True, exist_ok=True)
        cmd = [npm, "install", "--no-audit", "--no-fund", "--silent", "--prefix", str(root)]
        try:
            subprocess.run([*cmd, *PACKAGES], check=True, capture_output=True, timeout=600)
        except (subprocess.SubprocessError, OSError) as err:
            detail = getattr(err, "stderr", b"") or b""
            pytest.skip(f"npm could not install {', '.join(PACKAGES)}: {err} {detail[-300:]!r}")
        stamp.touch()
    # ESM resolves packages from the script's folder, so the script runs from the cache.
    shutil.copyfile(SCRIPT, root / SCRIPT.name)
    return root


def read_mcap_with_node(root: Path, path: Path) -> dict[str, Any]:
    """The summary ``read_mcap.mjs`` prints for ``path``: topics (schema, encodings, count,
    first/last log time in ns, decode errors, first and last decoded messages) and metadata."""
    out = subprocess.run(
        ["node", str(root / SCRIPT.name), str(path)],
        check=True,
        capture_output=True,
        text=True,
        timeout=300,
    )
    data: dict[str, Any] = json.loads(out.stdout)
    return data


def rerun_cli(*args: str | Path) -> str:
    """Run the venv's ``rerun`` CLI (``rrd verify``, ``mcap check``); fails the test with its
    output when it exits non-zero."""
    exe = Path(sys.executable).with_name("rerun")
    if not exe.is_file():
        pytest.skip(f"the rerun CLI is not installed beside {sys.executable}")
    env = {**os.environ, "RERUN_ANALYTICS": "0"}
    out = subprocess.run(
        [str(exe), *map(str, args)], capture_output=True, text=True, timeout=300, env=env
    )
    assert out.returncode == 0, f"rerun {' '.join(map(str, args))}: {out.stdout}{out.stderr}"
    return out.stdout + out.stderr
