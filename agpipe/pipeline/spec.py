"""Pipeline files (``pipelines/*.toml``) read into a typed stage graph.

```toml
[pipeline]
name = "demo"
root = ".."          # where relative input paths start (relative to this file; default ".")
out = "demo_out"     # output folder (relative to root); stage outputs are relative to it

[stages.ingest]                      # the stage's name; kind defaults to it
inputs.logs = ["sample_data/runs"]   # paths relative to root ...
outputs.runs = "ingested"            # ... outputs relative to out

[stages.plan]
kind = "plan-batch"
inputs.scenarios = "sample_data/scenarios.csv"
inputs.robot = "@calibrate.robot"    # another stage's output: a dependency
outputs.plans = "plans"
params.workers = 2
```

Every key is checked: an unknown key, a missing required input or output, a value of the wrong
type, a reference to an unknown stage or output, an output outside ``out`` or shared by two
stages, and a dependency cycle are each one :class:`~agpipe.errors.PipelineError` that names the
file and the key. Stage kinds, their inputs, outputs and parameters: :mod:`agpipe.pipeline.stages`.
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agpipe.errors import PipelineError
from agpipe.pipeline.stages import STAGE_KINDS, StageKind

__all__ = [
    "InputItem",
    "PipelineSpec",
    "StageSpec",
    "load_pipeline",
    "params_from_dict",
    "pipeline_from_dict",
]

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]*$")
_TOP_KEYS = ("pipeline", "stages")
_PIPELINE_KEYS = ("name", "root", "out", "description")
_STAGE_KEYS = ("kind", "inputs", "outputs", "params", "description")


@dataclass(frozen=True)
class InputItem:
    """One input path: an external ``path`` (absolute), or the output ``output`` of the stage
    ``stage`` (written ``"@stage.output"`` in the file)."""

    path: Path | None = None
    stage: str | None = None
    output: str | None = None

    @property
    def label(self) -> str:
        return f"@{self.stage}.{self.output}" if self.stage else str(self.path)


@dataclass(frozen=True)
class StageSpec:
    """One stage: its ``kind``, named inputs and outputs (absolute paths), typed ``params``,
    and the stages it depends on."""

    name: str
    kind: str
    inputs: tuple[tuple[str, tuple[InputItem, ...]], ...]
    outputs: tuple[tuple[str, Path], ...]
    params: Any
    depends_on: tuple[str, ...]
    description: str = ""

    def output(self, name: str) -> Path:
        return dict(self.outputs)[name]

    @property
    def stage_kind(self) -> StageKind:
        return STAGE_KINDS[self.kind]


@dataclass(frozen=True)
class PipelineSpec:
    """A checked pipeline: ``stages`` in an order where each comes after what it depends on
    (file order among independent stages)."""

    name: str
    path: Path
    root: Path
    out_dir: Path
    stages: tuple[StageSpec, ...]
    description: str = ""

    def stage(self, name: str) -> StageSpec:
        for s in self.stages:
            if s.name == name:
                return s
        raise KeyError(name)

    def dependants(self, name: str) -> tuple[str, ...]:
        """Every stage that depends on ``name``, directly or not, in run order."""
        found = {name}
        for s in self.stages:
            if found & set(s.depends_on):
                found.add(s.name)
        return tuple(s.name for s in self.stages if s.name in found and s.name != name)


def _err(path: Path, key: str, message: str) -> PipelineError:
    return PipelineError(f"{path}: {key}: {message}")


def _table(value: Any, path: Path, key: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise _err(path, key, f"expected a table, got {type(value).__name__}")
    return value


def _check_keys(table: Mapping[str, Any], valid: tuple[str, ...], path: Path, key: str) -> None:
    for k in table:
        if k not in valid:
            where = f"{key}.{k}" if key else k
            raise _err(path, where, f"unknown key (valid: {', '.join(valid)})")


def _allowed(tp: Any) -> tuple[type, ...]:
    """The Python types a TOML value may have for a field annotated ``tp``."""
    if tp is bool:
        return (bool,)
    if tp is int:
        return (int,)
    if tp is float:
        return (int, float)
    if tp is str:
        return (str,)
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        out: tuple[type, ...] = ()
        for arg in typing.get_args(tp):
            out += (type(None),) if arg is type(None) else _allowed(arg)
        return out
    raise TypeError(f"unsupported parameter type {tp!r}")


def params_from_dict(cls: type[Any], data: Mapping[str, Any], path: Path, key: str) -> Any:
    """An instance of the frozen dataclass ``cls`` from a TOML table; an unknown key or a value
    of the wrong type is an error naming ``path`` and ``key.<name>``."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    names = tuple(fields)
    _check_keys(data, names, path, key)
    values: dict[str, Any] = {}
    for name, value in data.items():
        allowed = _allowed(hints[name])
        ok = isinstance(value, allowed) and not (isinstance(value, bool) and bool not in allowed)
        if not ok:
            want = " or ".join(t.__name__ for t in allowed)
            raise _err(path, f"{key}.{name}", f"expected {want}, got {value!r}")
        values[name] = float(value) if hints[name] is float else value
        _check_value(fields[name], values[name], path, f"{key}.{name}")
    try:
        return cls(**values)
    except (ValueError, TypeError) as err:
        raise _err(path, key, str(err)) from err


def _check_value(spec: dataclasses.Field[Any], value: Any, path: Path, key: str) -> None:
    """The checks a parameter's field metadata asks for: ``range`` (a
    :class:`~agpipe.ranges.Range`; with ``or_zero`` also 0, "the default"), ``choices`` and
    ``check`` (a function of a non-empty string that raises ValueError naming the problem)."""
    bounds = spec.metadata.get("range")
    or_zero = bool(spec.metadata.get("or_zero"))
    if bounds is not None and not (or_zero and value == 0) and not bounds.contains(value):
        zero = " (or 0 for the default)" if or_zero else ""
        raise _err(path, key, f"{value!r} is not in the range {bounds.text()}{zero}")
    choices = spec.metadata.get("choices")
    if choices is not None and value not in choices:
        raise _err(path, key, f"{value!r}: expected one of {', '.join(choices)}")
    check = spec.metadata.get("check")
    if check is not None and isinstance(value, str) and value:
        try:
            check(value)
        except ValueError as err:
            raise _err(path, key, str(err)) from err


def _input_items(raw: Any, many: bool, root: Path, path: Path, key: str) -> tuple[InputItem, ...]:
    values = raw if isinstance(raw, list) else [raw]
    if isinstance(raw, list) and not many:
        raise _err(path, key, "expected one path, got a list")
    if not values:
        raise _err(path, key, "expected at least one path")
    items = []
    for v in values:
        if not isinstance(v, str) or not v.strip():
            raise _err(path, key, f"expected a path string, got {v!r}")
        if v.startswith("@"):
            stage, dot, output = v[1:].partition(".")
            if not dot or not stage or not output:
                raise _err(path, key, f"{v!r}: a stage output is written '@stage.output'")
            items.append(InputItem(stage=stage, output=output))
        else:
            items.append(InputItem(path=(root / v).absolute()))
    return tuple(items)


def _inside(child: Path, parent: Path) -> bool:
    try:
        child.resolve().relative_to(parent.resolve())
    except ValueError:
        return False
    return True


def _stage(name: str, raw: Mapping[str, Any], root: Path, out_dir: Path, path: Path) -> StageSpec:
    key = f"stages.{name}"
    if not _NAME.match(name):
        raise _err(path, key, "a stage name is letters, digits, '-' and '_'")
    _check_keys(raw, _STAGE_KEYS, path, key)
    kind_name = raw.get("kind", name)
    if not isinstance(kind_name, str) or kind_name not in STAGE_KINDS:
        raise _err(
            path,
            f"{key}.kind",
            f"unknown stage kind {kind_name!r} (valid: {', '.join(STAGE_KINDS)})",
        )
    kind = STAGE_KINDS[kind_name]
    inputs_raw = _table(raw.get("inputs", {}), path, f"{key}.inputs")
    outputs_raw = _table(raw.get("outputs", {}), path, f"{key}.outputs")
    params_raw = _table(raw.get("params", {}), path, f"{key}.params")
    _check_keys(inputs_raw, tuple(s.name for s in kind.inputs), path, f"{key}.inputs")
    _check_keys(outputs_raw, tuple(s.name for s in kind.outputs), path, f"{key}.outputs")
    inputs = []
    for slot in kind.inputs:
        if slot.name not in inputs_raw:
            if slot.required:
                raise _err(path, f"{key}.inputs.{slot.name}", f"missing ({slot.help})")
            continue
        items = _input_items(
            inputs_raw[slot.name], slot.many, root, path, f"{key}.inputs.{slot.name}"
        )
        inputs.append((slot.name, items))
    outputs = []
    for slot in kind.outputs:
        okey = f"{key}.outputs.{slot.name}"
        if slot.name not in outputs_raw:
            if slot.required:
                raise _err(path, okey, f"missing ({slot.help})")
            continue
        value = outputs_raw[slot.name]
        if not isinstance(value, str) or not value.strip():
            raise _err(path, okey, f"expected a path string, got {value!r}")
        target = (out_dir / value).absolute()
        if not _inside(target, out_dir) or target.resolve() == out_dir.resolve():
            raise _err(path, okey, f"{value!r} is not inside the output folder {out_dir}")
        outputs.append((slot.name, target))
    params = params_from_dict(kind.params, params_raw, path, f"{key}.params")
    depends = tuple(dict.fromkeys(i.stage for _, items in inputs for i in items if i.stage))
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise _err(path, f"{key}.description", "expected a string")
    return StageSpec(name, kind_name, tuple(inputs), tuple(outputs), params, depends, description)


def _order(stages: list[StageSpec], path: Path) -> tuple[StageSpec, ...]:
    by_name = {s.name: s for s in stages}
    for s in stages:
        for input_name, items in s.inputs:
            for item in items:
                if item.stage is None:
                    continue
                where = f"stages.{s.name}.inputs.{input_name}"
                if item.stage == s.name:
                    raise _err(path, where, "a stage cannot read its own output")
                if item.stage not in by_name:
                    raise _err(path, where, f"{item.label}: no stage named {item.stage!r}")
                upstream = by_name[item.stage]
                if item.output not in dict(upstream.outputs):
                    names = ", ".join(n for n, _ in upstream.outputs)
                    raise _err(
                        path,
                        where,
                        f"{item.label}: stage {item.stage} has no output "
                        f"{item.output!r} (its outputs: {names})",
                    )
    produced = [(f"@{s.name}.{n}", p) for s in stages for n, p in s.outputs]
    for s in stages:
        for input_name, items in s.inputs:
            for item in items:
                for ref, target in produced:
                    if item.path is not None and _inside(item.path, target):
                        raise _err(
                            path,
                            f"stages.{s.name}.inputs.{input_name}",
                            f"{item.path} is written by {ref}: refer to it as {ref!r} so that "
                            "the stage runs after it",
                        )
    ordered: list[StageSpec] = []
    state: dict[str, int] = {}

    def visit(s: StageSpec, chain: list[str]) -> None:
        if state.get(s.name) == 2:
            return
        if state.get(s.name) == 1:
            cycle = " -> ".join([*chain[chain.index(s.name) :], s.name])
            raise _err(path, f"stages.{s.name}", f"dependency cycle {cycle}")
        state[s.name] = 1
        for dep in s.depends_on:
            visit(by_name[dep], [*chain, s.name])
        state[s.name] = 2
        ordered.append(s)

    for s in stages:
        visit(s, [])
    return tuple(ordered)


def _check_outputs(stages: list[StageSpec], path: Path) -> None:
    seen: list[tuple[str, Path]] = []
    for s in stages:
        for name, target in s.outputs:
            where = f"stages.{s.name}.outputs.{name}"
            for other, other_path in seen:
                if _inside(target, other_path) or _inside(other_path, target):
                    raise _err(path, where, f"{target} overlaps the output of {other}")
            seen.append((f"{s.name}.{name}", target))


def pipeline_from_dict(data: Mapping[str, Any], path: Path) -> PipelineSpec:
    """The checked pipeline described by ``data`` (the parsed TOML of ``path``)."""
    _check_keys(data, _TOP_KEYS, path, "")
    head = _table(data.get("pipeline", {}), path, "pipeline")
    _check_keys(head, _PIPELINE_KEYS, path, "pipeline")
    for k in _PIPELINE_KEYS:
        if k in head and not isinstance(head[k], str):
            raise _err(path, f"pipeline.{k}", f"expected a string, got {head[k]!r}")
    for k in ("root", "out"):
        if k in head and not head[k].strip():
            raise _err(path, f"pipeline.{k}", "an empty path is not a folder")
    name = head.get("name", path.stem)
    root = (path.parent.absolute() / head.get("root", ".")).resolve()
    out_dir = (root / head.get("out", f"{name}_out")).resolve()
    stages_raw = _table(data.get("stages", {}), path, "stages")
    if not stages_raw:
        raise _err(path, "stages", "no stages defined")
    stages = [
        _stage(n, _table(raw, path, f"stages.{n}"), root, out_dir, path)
        for n, raw in stages_raw.items()
    ]
    _check_outputs(stages, path)
    return PipelineSpec(
        name=name,
        path=path.absolute(),
        root=root,
        out_dir=out_dir,
        stages=_order(stages, path),
        description=head.get("description", ""),
    )


def load_pipeline(path: Path) -> PipelineSpec:
    """Read and check the pipeline file ``path``."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise PipelineError(f"pipeline file {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as err:
        raise PipelineError(f"could not read the pipeline file {path}: {err}") from err
    except tomllib.TOMLDecodeError as err:
        raise PipelineError(f"{path}: not valid TOML: {err}") from err
    return pipeline_from_dict(data, path)
