"""Run a pipeline's stages in dependency order, skipping those whose inputs have not changed.

Before a stage runs, every input (file or folder) is hashed by content (SHA-256 over each file's
bytes and, for a folder, the relative path of every file; names starting with ``.`` are
skipped, they are temporaries and agpipe's bookkeeping). The stage's *fingerprint* hashes those
digests, its kind, parameters, output paths and the agpipe version. The fingerprints of the
stages that succeeded are kept in ``OUT/.agpipe-state.json`` (rewritten atomically after each
stage). A stage whose fingerprint is unchanged and whose outputs all exist is skipped; a stage
that re-runs but writes the same bytes leaves its dependants skipped. ``force`` re-runs every
stage.

A stage writes its outputs under temporary names beside them, moved into place only when the
step succeeds, so a failed stage leaves its previous outputs untouched (a ``plan-batch`` stage
updates its plan folder in place instead, with that command's own atomic, resumable files). A
failed stage stops the stages that depend on it, directly or not; the others still run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import stat
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from enum import StrEnum
from pathlib import Path
from typing import Any

from agpipe import __version__
from agpipe.errors import AgpipeError, OutputError, PipelineError
from agpipe.files import (
    atomic_path,
    clean_stale_staging,
    ensure_output_dir,
    exclusive_lock,
    publish_dir,
    staging_path,
)
from agpipe.pipeline.spec import PipelineSpec, StageSpec
from agpipe.pipeline.stages import StepContext

__all__ = [
    "STATE_NAME",
    "PipelineReport",
    "StageOutcome",
    "StageStatus",
    "hash_path",
    "preflight",
    "run_pipeline",
    "stage_fingerprint",
]

STATE_NAME = ".agpipe-state.json"
_LOCK_NAME = ".agpipe-lock"
_BLOCK = 1 << 20


class StageStatus(StrEnum):
    RAN = "ran"
    SKIPPED = "skipped"
    FAILED = "failed"
    BLOCKED = "blocked"


@dataclass(frozen=True)
class StageOutcome:
    """What happened to one stage: ``message`` is the step's summary (ran), why it was skipped,
    what went wrong (failed) or which stage failed before it (blocked); seconds in
    ``elapsed_s``."""

    stage: str
    kind: str
    status: StageStatus
    message: str
    fingerprint: str = ""
    elapsed_s: float = 0.0


@dataclass(frozen=True)
class PipelineReport:
    """Every stage's outcome, in run order."""

    pipeline: str
    state_file: Path
    outcomes: tuple[StageOutcome, ...]

    @property
    def ok(self) -> bool:
        return all(o.status in (StageStatus.RAN, StageStatus.SKIPPED) for o in self.outcomes)

    def by_status(self, status: StageStatus) -> tuple[str, ...]:
        return tuple(o.stage for o in self.outcomes if o.status is status)


def _hash_file(path: Path, h: Any) -> None:
    with path.open("rb") as fh:
        while block := fh.read(_BLOCK):
            h.update(block)


def hash_path(path: Path) -> str:
    """SHA-256 (hex) of a file's bytes, or of a folder's files (relative paths and bytes, in
    sorted order, skipping names that start with ``.``). Raises PipelineError when ``path``
    does not exist or cannot be read."""
    h = hashlib.sha256()
    try:
        if path.is_file():
            h.update(b"file\0")
            _hash_file(path, h)
        elif path.is_dir():
            h.update(b"dir\0")
            files = []
            for folder, dirs, names in os.walk(path, followlinks=True):
                dirs[:] = sorted(d for d in dirs if not d.startswith("."))
                for name in names:
                    if not name.startswith("."):
                        files.append(Path(folder) / name)
            for file in sorted(files, key=lambda p: p.relative_to(path).as_posix()):
                rel = file.relative_to(path).as_posix().encode()
                h.update(len(rel).to_bytes(4, "little") + rel)
                file_hash = hashlib.sha256()
                _hash_file(file, file_hash)
                h.update(file_hash.digest())
        else:
            raise PipelineError(f"{path} does not exist")
    except OSError as err:
        raise PipelineError(f"could not read {path}: {err.strerror or err}") from err
    return h.hexdigest()


def _params_json(params: Any) -> dict[str, Any]:
    return dataclasses.asdict(params)


def stage_fingerprint(
    spec: PipelineSpec, stage: StageSpec, input_hashes: dict[str, list[str]]
) -> str:
    """The hash that decides whether ``stage`` must run again (see the module docstring)."""
    payload = {
        "kind": stage.kind,
        "params": _params_json(stage.params),
        "inputs": input_hashes,
        "outputs": {n: os.path.relpath(p, spec.out_dir) for n, p in stage.outputs},
        "agpipe_version": __version__,
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def _read_state(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return {"stages": {}}
    except (OSError, ValueError) as err:
        raise PipelineError(
            f"{path}: the pipeline state is unreadable ({err}); delete it to re-run every stage"
        ) from err
    if not isinstance(data, dict) or not isinstance(data.get("stages"), dict):
        raise PipelineError(f"{path}: not an agpipe pipeline state; delete it to re-run")
    return data


def _write_state(path: Path, state: dict[str, Any]) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(state, indent=2, sort_keys=True) + "\n", encoding="utf-8")


def _resolve_inputs(
    spec: PipelineSpec, stage: StageSpec
) -> tuple[dict[str, Any], dict[str, list[str]]]:
    """The step's input arguments and the content hash of every input path."""
    args: dict[str, Any] = {}
    hashes: dict[str, list[str]] = {}
    slots = {s.name: s for s in stage.stage_kind.inputs}
    for name, items in stage.inputs:
        slot = slots[name]
        paths = []
        for item in items:
            if item.stage is not None and item.output is not None:
                path = spec.stage(item.stage).output(item.output)
            else:
                assert item.path is not None
                path = item.path
            if not path.exists():
                raise PipelineError(f"input {name} = {item.label}: {path} does not exist")
            if slot.kind == "file" and not path.is_file():
                raise PipelineError(f"input {name} = {item.label}: {path} is not a file")
            if slot.kind == "dir" and not path.is_dir():
                raise PipelineError(f"input {name} = {item.label}: {path} is not a folder")
            paths.append(path)
        hashes[name] = [hash_path(p) for p in paths]
        args[name] = tuple(paths) if slot.many else paths[0]
    for slot in stage.stage_kind.inputs:
        args.setdefault(slot.name, None)
    return args, hashes


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def _run_step(spec: PipelineSpec, stage: StageSpec, args: dict[str, Any], force: bool) -> str:
    kind = stage.stage_kind
    outputs = dict(stage.outputs)
    targets: dict[str, Path] = {}
    for slot in kind.outputs:
        final = outputs.get(slot.name)
        if final is None:
            args[slot.name] = None
            continue
        final.parent.mkdir(parents=True, exist_ok=True)
        targets[slot.name] = final if kind.in_place else staging_path(final)
        args[slot.name] = targets[slot.name]
    context = StepContext(stage.name, spec.out_dir / ".agpipe" / stage.name, force)
    try:
        summary = kind.step(stage.params, context, **args)
        for name, target in targets.items():
            if not target.exists():
                raise PipelineError(f"the step did not write its output {name} ({outputs[name]})")
        if not kind.in_place:
            for name, target in targets.items():
                publish_dir(target, outputs[name])
    finally:
        if not kind.in_place:
            for target in targets.values():
                _remove(target)
    return summary


def preflight(spec: PipelineSpec) -> None:
    """Check, before the first stage runs, what the pipeline file promises of the world: every
    input that no stage writes exists and is a file or a folder as its slot needs, a robot
    TOML input (``prior``, ``robot``) loads, and the output folder can take files. Raises
    PipelineError naming the pipeline file and the key (a missing scenario CSV would otherwise
    fail its stage after the stages before it ran for minutes)."""
    from agpipe.config import load_robot

    for stage in spec.stages:
        slots = {s.name: s for s in stage.stage_kind.inputs}
        for name, items in stage.inputs:
            key = f"{spec.path}: stages.{stage.name}.inputs.{name}"
            slot = slots[name]
            for item in items:
                if item.path is None:
                    continue
                try:
                    mode = os.stat(item.path).st_mode
                except FileNotFoundError:
                    raise PipelineError(f"{key}: {item.path} does not exist") from None
                except OSError as err:
                    raise PipelineError(f"{key}: {item.path}: {err.strerror or err}") from err
                if slot.kind == "file" and not stat.S_ISREG(mode):
                    raise PipelineError(f"{key}: {item.path} is not a file")
                if slot.kind == "dir" and not stat.S_ISDIR(mode):
                    raise PipelineError(f"{key}: {item.path} is not a folder")
                if name in ("prior", "robot"):
                    try:
                        load_robot(item.path)
                    except AgpipeError as err:
                        raise PipelineError(f"{key}: {err}") from err
    try:
        ensure_output_dir(spec.out_dir, "pipeline.out")
    except OutputError as err:
        raise PipelineError(f"{spec.path}: {err}") from err


def run_pipeline(
    spec: PipelineSpec,
    *,
    force: bool = False,
    on_start: Callable[[StageSpec], None] | None = None,
    on_stage: Callable[[StageOutcome], None] | None = None,
) -> PipelineReport:
    """Run ``spec`` (see the module docstring) after :func:`preflight`. ``on_start`` is called
    before a stage's inputs are hashed, ``on_stage`` with each stage's outcome."""
    preflight(spec)
    state_file = spec.out_dir / STATE_NAME
    outcomes: list[StageOutcome] = []
    busy = PipelineError(f"{spec.out_dir} is in use by another agpipe run of this pipeline")
    with exclusive_lock(spec.out_dir / _LOCK_NAME, busy):
        # Staging outputs of a run that was killed (its pid is gone) are never published.
        for folder in {p.parent for stage in spec.stages for _, p in stage.outputs}:
            clean_stale_staging(folder)
        state = _read_state(state_file)
        state["pipeline"] = spec.name
        recorded: dict[str, Any] = state["stages"]
        not_ok: dict[str, str] = {}
        for stage in spec.stages:
            if on_start is not None:
                on_start(stage)
            outcome = _one_stage(spec, stage, recorded, not_ok, force)
            if outcome.status is StageStatus.FAILED:
                not_ok[stage.name] = stage.name
            elif outcome.status is StageStatus.BLOCKED:
                first = next(d for d in stage.depends_on if d in not_ok)
                not_ok[stage.name] = not_ok[first]
            if stage.name in not_ok:
                recorded.pop(stage.name, None)
            _write_state(state_file, state)
            outcomes.append(outcome)
            if on_stage is not None:
                on_stage(outcome)
    return PipelineReport(spec.name, state_file, tuple(outcomes))


def _one_stage(
    spec: PipelineSpec,
    stage: StageSpec,
    recorded: dict[str, Any],
    not_ok: dict[str, str],
    force: bool,
) -> StageOutcome:
    blocked_by = [d for d in stage.depends_on if d in not_ok]
    if blocked_by:
        root = not_ok[blocked_by[0]]
        return StageOutcome(
            stage.name,
            stage.kind,
            StageStatus.BLOCKED,
            f"not run: it depends on {blocked_by[0]}"
            + (
                f", which depends on the failed stage {root}"
                if root != blocked_by[0]
                else ", which failed"
            ),
        )
    t0 = time.perf_counter()
    try:
        args, hashes = _resolve_inputs(spec, stage)
        fingerprint = stage_fingerprint(spec, stage, hashes)
        previous = recorded.get(stage.name, {})
        outputs_exist = all(p.exists() for _, p in stage.outputs)
        if not force and previous.get("fingerprint") == fingerprint and outputs_exist:
            return StageOutcome(
                stage.name,
                stage.kind,
                StageStatus.SKIPPED,
                "inputs and parameters unchanged",
                fingerprint,
                time.perf_counter() - t0,
            )
        summary = _run_step(spec, stage, args, force)
    except Exception as err:  # a failed step stops only its dependants
        message = str(err) if isinstance(err, PipelineError) else f"{type(err).__name__}: {err}"
        return StageOutcome(
            stage.name, stage.kind, StageStatus.FAILED, message, "", time.perf_counter() - t0
        )
    elapsed = time.perf_counter() - t0
    recorded[stage.name] = {
        "kind": stage.kind,
        "fingerprint": fingerprint,
        "inputs": {
            name: [{"path": i.label, "sha256": h} for i, h in zip(items, hashes[name], strict=True)]
            for name, items in stage.inputs
        },
        "params": _params_json(stage.params),
        "outputs": {n: str(p) for n, p in stage.outputs},
        "summary": summary,
        "finished_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "elapsed_s": round(elapsed, 3),
        "agpipe_version": __version__,
    }
    return StageOutcome(stage.name, stage.kind, StageStatus.RAN, summary, fingerprint, elapsed)
