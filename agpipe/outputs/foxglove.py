"""Foxglove MCAP files of a plan: terrain, path coloured by mode, switch points, SOC/energy series.

Every topic, its schema and encoding is documented in ``schemas/mcap_channels.json`` and
``docs/outputs.md``. Times: a message about sample ``i`` is logged at
``start_ns + round(t_s[i] * 1e9)`` ns (``start_ns`` defaults to :data:`PLAN_EPOCH_NS`); static
messages (terrain, whole path, switch points) at ``start_ns``. A real run logged from the same
start lines up on Foxglove's timeline. Positions are in the ``map`` frame: the terrain CRS
shifted to the DEM's south-west corner (:class:`~agpipe.outputs._scene.MapFrame`).

:func:`add_terrain_channels` and :func:`add_path_channels` add the same channels to any open
file under a topic prefix, so one file can hold ``/plan/*`` and ``/real/*``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from foxglove import messages as fm

from agpipe.outputs import _fox_messages as msg
from agpipe.outputs import _scene, _wire
from agpipe.outputs._files import run_metadata
from agpipe.outputs._mcap import ChunkCompression, McapTarget, open_mcap_atomic
from agpipe.outputs._scene import (
    DrawnSamples,
    MapFrame,
    PathArrays,
    PlanView,
    TerrainSurface,
    checked_view,
)
from agpipe.outputs.timeline import DEFAULT_RATE_HZ, PathDrawing
from agpipe.terrain.layers import TerrainLayers
from agpipe.types import FloatArray, Plan, Terrain

__all__ = [
    "ENERGY_SCHEMA",
    "MODE_SCHEMA",
    "PLAN_EPOCH_NS",
    "POWER_SCHEMA",
    "SOC_SCHEMA",
    "McapTarget",
    "TerrainScene",
    "add_number_channel",
    "add_path_channels",
    "add_terrain_channels",
    "build_terrain_scene",
    "child_frame_id",
    "open_mcap_atomic",
    "topic_name",
    "write_plan_mcap",
]

PLAN_EPOCH_NS = 946_684_800 * 1_000_000_000
"""Where ``t_s = 0`` of a plan sits on Foxglove's clock: 2000-01-01T00:00:00Z, ns since 1970."""

SOC_SCHEMA: dict[str, Any] = {
    "title": "agpipe.Soc",
    "type": "object",
    "properties": {"soc": {"type": ["number", "null"], "description": "state of charge in [0, 1]"}},
    "required": ["soc"],
}
ENERGY_SCHEMA: dict[str, Any] = {
    "title": "agpipe.Energy",
    "type": "object",
    "properties": {
        "energy_j": {"type": ["number", "null"], "description": "cumulative energy in J"}
    },
    "required": ["energy_j"],
}
POWER_SCHEMA: dict[str, Any] = {
    "title": "agpipe.Power",
    "type": "object",
    "properties": {
        "power_w": {
            "type": ["number", "null"],
            "description": "electrical power in W (positive discharging)",
        }
    },
    "required": ["power_w"],
}
MODE_SCHEMA: dict[str, Any] = {
    "title": "agpipe.Mode",
    "type": "object",
    "properties": {
        "mode": {"type": "string", "enum": ["drive", "fly"]},
        "fly": {"type": "integer", "enum": [0, 1], "description": "1 while flying"},
    },
    "required": ["mode", "fly"],
}


@dataclass(frozen=True, eq=False)
class TerrainScene:
    """Encoded terrain messages for one DEM, built once and reusable across many files.

    ``grid_message`` is a serialised ``foxglove.Grid`` with float32 fields ``grid_fields``
    (``elevation`` in m, plus ``slope_deg`` and ``roughness_m`` when layers were given);
    ``mesh_message`` a ``foxglove.SceneUpdate`` holding one triangle mesh coloured by
    elevation. ``grid``/``mesh`` are the resampled surfaces behind them.
    """

    frame: MapFrame
    grid: TerrainSurface
    mesh: TerrainSurface
    grid_fields: tuple[str, ...]
    grid_message: bytes
    mesh_message: bytes
    source_transform: tuple[float, float, float, float, float, float]
    source_shape: tuple[int, int]

    def matches(self, terrain: Terrain) -> bool:
        """True when this scene was built from a DEM on the same grid as ``terrain``."""
        return (
            self.source_transform == terrain.grid.transform
            and self.source_shape == terrain.grid.shape
            and self.frame.crs == terrain.grid.crs
        )

    def facts(self) -> dict[str, str]:
        """Metadata entries saying where the map frame is and how the terrain was resampled."""
        rows, cols = self.source_shape
        k = self.grid.factor
        note = (
            f"full resolution {rows}x{cols}"
            if k == 1
            else f"downsampled from {rows}x{cols} by the NaN-aware mean of {k}x{k} cell blocks"
        )
        return {
            "map_frame": "map = terrain CRS - (map_origin_x_m, map_origin_y_m); z unchanged",
            "map_origin_x_m": repr(self.frame.origin_x_m),
            "map_origin_y_m": repr(self.frame.origin_y_m),
            "grid_shape": "{}x{}".format(*self.grid.shape),
            "grid_fields": ",".join(self.grid_fields),
            "grid_cell_size_m": repr(self.grid.cell_x_m),
            "grid_downsample_factor": str(k),
            "grid_note": note,
            "mesh_shape": "{}x{}".format(*self.mesh.shape),
            "mesh_downsample_factor": str(self.mesh.factor),
        }


def build_terrain_scene(
    terrain: Terrain,
    layers: TerrainLayers | None = None,
    *,
    grid_max_side: int = 512,
    mesh_max_side: int = 128,
) -> TerrainScene:
    """Resample ``terrain`` (and the slope and roughness of ``layers``) for display and encode
    the Grid and the mesh. Block averaging keeps each side within ``grid_max_side`` cells and
    ``mesh_max_side`` vertices."""
    frame = MapFrame.of_grid(terrain.grid)
    grid = _scene.terrain_surface(terrain, frame, grid_max_side)
    fields: dict[str, TerrainSurface] = {"elevation": grid}
    if layers is not None:
        for name, values in (("slope_deg", layers.slope_deg), ("roughness_m", layers.roughness_m)):
            layer = Terrain(elevation_m=values, grid=terrain.grid)
            fields[name] = _scene.terrain_surface(layer, frame, grid_max_side)
    mesh = _scene.terrain_surface(terrain, frame, mesh_max_side)
    return TerrainScene(
        frame=frame,
        grid=grid,
        mesh=mesh,
        grid_fields=tuple(fields),
        grid_message=msg.grid_message(grid, fields, frame.frame_id).encode(),
        mesh_message=msg.mesh_message(mesh, frame.frame_id).encode(),
        source_transform=terrain.grid.transform,
        source_shape=terrain.grid.shape,
    )


def topic_name(prefix: str, name: str) -> str:
    """``/name`` or ``/prefix/name`` (slashes around ``prefix`` are ignored)."""
    stem = prefix.strip("/")
    return f"/{stem}/{name}" if stem else f"/{name}"


def child_frame_id(prefix: str) -> str:
    """The robot body frame of a prefix: ``base_link``, or e.g. ``plan/base_link``."""
    stem = prefix.strip("/")
    return f"{stem}/base_link" if stem else "base_link"


def add_terrain_channels(
    target: McapTarget, scene: TerrainScene, *, start_ns: int, prefix: str = ""
) -> dict[str, int]:
    """Log the terrain Grid (``{prefix}/terrain/grid``) and mesh (``{prefix}/terrain/mesh``)
    once, at ``start_ns`` (ns). Returns the number of messages written per topic."""
    counts: dict[str, int] = {}
    for name, schema, payload in (
        ("terrain/grid", fm.Grid.get_schema(), scene.grid_message),
        ("terrain/mesh", fm.SceneUpdate.get_schema(), scene.mesh_message),
    ):
        topic = topic_name(prefix, name)
        channel = target.channel(topic, schema=schema, message_encoding="protobuf")
        target.log(channel, payload, start_ns)
        counts[topic] = 1
    return counts


def add_number_channel(
    target: McapTarget,
    topic: str,
    schema: dict[str, Any],
    t_s: FloatArray,
    values: FloatArray,
    *,
    start_ns: int,
) -> int:
    """Add a JSON channel ``topic`` of one number a sample: ``{"key": value}`` with ``key``
    the one property of the JSON ``schema`` (non-finite values as ``null``), logged at
    ``start_ns + round(t_s * 1e9)`` (s from the start; sorted here when they are not).
    Returns the number of messages."""
    (key,) = schema["properties"]
    order = np.argsort(t_s, kind="stable")
    log_ns = start_ns + np.rint(np.asarray(t_s, np.float64)[order] * 1e9).astype(np.int64)
    channel = target.channel(topic, schema=schema)
    number = np.asarray(values, np.float64)[order]
    target.log_rows(log_ns, [(channel, _wire.json_number_layout(key, number))])
    return len(log_ns)


_MODE_MESSAGES = (b'{"mode": "drive", "fly": 0}', b'{"mode": "fly", "fly": 1}')


def add_path_channels(
    target: McapTarget,
    prefix: str,
    drawing: PathDrawing,
    *,
    frame: MapFrame,
    start_ns: int = PLAN_EPOCH_NS,
    drawn: DrawnSamples | None = None,
) -> dict[str, int]:
    """Add one path's channels under ``prefix`` (``""`` or e.g. ``"/plan"``) to ``target``.

    ``drawing.samples`` are the robot's timeline (for a plan, from
    :func:`agpipe.outputs.timeline.plan_drawing`): ``x``/``y`` metres in the terrain CRS
    (shifted into ``frame`` here), ``z`` absolute metres, ``t_s`` seconds from the start,
    ``fly`` the mode of each sample, ``soc`` in [0, 1], ``energy_j`` cumulative joules;
    ``drawing.power_w``, when given, watts per sample (NaN is written as JSON null).
    ``drawing.line`` is the path drawn in ``path`` and ``path/poses`` (default: the samples);
    ``drawing.marker_size_m`` sizes switch-point spheres and the robot body. The robot moves
    along the samples through ``map -> child_frame_id(prefix)`` transforms, heading along its
    motion, log times ``start_ns + round(t_s * 1e9)``. LocationFix messages are written only
    when ``frame.crs`` is set. Returns the number of messages written per topic.

    The per-sample messages are built as arrays (:mod:`agpipe.outputs._wire`) and written in
    one :meth:`McapTarget.log_rows`: no Python call per sample. ``drawn`` is
    ``DrawnSamples.of(frame, drawing.samples)`` when the caller has it already.
    """
    if drawn is None:
        drawn = DrawnSamples.of(frame, drawing.samples)
    path = drawn.path
    line, marker_size_m, switch_points = drawing.line, drawing.marker_size_m, drawing.switch_points
    shape = path if line is None else PathArrays.of_line(frame, line)
    base = child_frame_id(prefix)
    stamp0 = msg.timestamp(start_ns)

    def topic(name: str) -> str:
        return topic_name(prefix, name)

    def channel(name: str, schema: Any) -> int:
        encoding = None if isinstance(schema, dict) else "protobuf"
        return target.channel(topic(name), schema=schema, message_encoding=encoding)

    if line is None:
        shape_quats = drawn.quats
    else:
        shape_quats = _scene.yaw_quaternions(_scene.headings_rad(shape.x, shape.y))
    statics = (
        ("path", fm.SceneUpdate, msg.path_scene(shape, frame.frame_id, stamp0).encode()),
        (
            "path/poses",
            fm.PosesInFrame,
            _wire.poses_in_frame_list(start_ns, frame.frame_id, shape.points(), shape_quats),
        ),
        (
            "switch_points",
            fm.SceneUpdate,
            msg.switch_scene(switch_points, frame, marker_size_m, stamp0).encode(),
        ),
        (
            "robot/model",
            fm.SceneUpdate,
            msg.robot_scene(base, prefix.strip("/"), marker_size_m, stamp0).encode(),
        ),
    )
    for name, message_type, payload in statics:
        target.log(channel(name, message_type.get_schema()), payload, start_ns)

    n = len(path)
    log_ns = start_ns + np.rint(path.t_s * 1e9).astype(np.int64)
    when = _wire.stamps(log_ns)
    points = path.points()
    quats = drawn.quats
    series: list[tuple[str, Any, _wire.Layout]] = [
        (
            "robot/pose",
            fm.PoseInFrame.get_schema(),
            _wire.poses_in_frame(when, frame.frame_id, points, quats),
        ),
        (
            "tf",
            fm.FrameTransform.get_schema(),
            _wire.frame_transforms(when, frame.frame_id, base, points, quats),
        ),
        ("soc", SOC_SCHEMA, _wire.json_number_layout("soc", path.soc)),
        # The plan's SOC band (PlanTrack.soc_p05/soc_p95), same schema as the SOC, if any.
        *(
            (name, SOC_SCHEMA, _wire.json_number_layout("soc", values))
            for name in ("soc_p05", "soc_p95")
            if (values := getattr(drawing.samples, name, None)) is not None
        ),
        ("energy", ENERGY_SCHEMA, _wire.json_number_layout("energy_j", path.energy_j)),
        ("mode", MODE_SCHEMA, _wire.json_choices(_MODE_MESSAGES, path.fly)),
    ]
    if drawing.power_w is not None:
        series.append(("power", POWER_SCHEMA, _wire.json_number_layout("power_w", drawing.power_w)))
    lonlat = drawn.lon_lat
    if lonlat is not None:
        rgba = np.where(path.fly[:, None], _scene.FLY_RGBA, _scene.DRIVE_RGBA)
        fixes = _wire.location_fixes(when, base, lonlat[1], lonlat[0], path.z, rgba)
        series.append(("location", fm.LocationFix.get_schema(), fixes))
    channels = [(channel(name, schema), layout) for name, schema, layout in series]
    target.log_rows(log_ns, channels)
    counts = {topic(k): 1 for k, _, _ in statics}
    counts |= {topic(name): n for name, _, _ in series}
    return counts


def write_plan_mcap(
    path: Path,
    *,
    scenario_id: str,
    plan: Plan,
    terrain: Terrain,
    layers: TerrainLayers | None = None,
    metadata: Mapping[str, str] = {},
    topic_prefix: str = "",
    scene: TerrainScene | None = None,
    start_ns: int = PLAN_EPOCH_NS,
    rate_hz: float = DEFAULT_RATE_HZ,
    compression: ChunkCompression | None = None,
    view: PlanView | None = None,
) -> Path:
    """Write ``plan`` over ``terrain`` as a Foxglove MCAP at ``path`` (atomically) and return it.

    The robot, SOC, energy, power and mode are the plan's timeline sampled at ``rate_hz``
    (:func:`agpipe.outputs.timeline.plan_track`); the path drawn has one corner per waypoint
    (plus the corners of vertical take-offs and landings).

    Terrain topics carry no prefix; path topics are under ``topic_prefix``. Pass ``scene``
    (from :func:`build_terrain_scene`) to reuse terrain messages across plans on one DEM;
    otherwise one is built from ``terrain`` and ``layers``. A plan without waypoints still gets
    the terrain and the metadata. The ``agpipe`` metadata record holds the scenario, plan
    summary, parameters (``plan.metadata`` as JSON), versions, the time and frame conventions,
    the terrain resampling, and ``metadata`` (whose keys must not collide with those).
    ``compression``: of the file's chunks (None: chosen by the timeline's size,
    :func:`agpipe.outputs._mcap.chunk_compression`). ``view``: the plan's drawn path at
    ``rate_hz`` (:func:`~agpipe.outputs._scene.plan_view`) when the caller has it already.
    """
    if scene is None:
        scene = build_terrain_scene(terrain, layers)
    elif not scene.matches(terrain):
        raise ValueError(
            f"{path}: the terrain scene was built for another grid than {terrain.source!r}"
        )
    wp = plan.waypoints
    has_path = wp is not None and len(wp) > 0
    location = (
        "written: one foxglove.LocationFix per sample, EPSG:4326 from the terrain CRS"
        if terrain.grid.crs is not None and has_path
        else ("omitted: the terrain has no CRS" if terrain.grid.crs is None else "omitted: no path")
    )
    facts = scene.facts() | {
        "time_origin_ns": str(start_ns),
        "time_convention": "log_time_ns = time_origin_ns + round(t_s * 1e9)",
        "rate_hz": repr(rate_hz),
        "topic_prefix": topic_prefix,
        "location_fix": location,
    }
    record = run_metadata(
        scenario_id=scenario_id, plan=plan, terrain=terrain, extra=metadata, facts=facts
    )
    with open_mcap_atomic(path, compression=compression) as target:
        add_terrain_channels(target, scene, start_ns=start_ns)
        view = checked_view(view, plan, terrain, rate_hz)
        if view is not None:
            add_path_channels(
                target,
                topic_prefix,
                view.drawing,
                frame=view.frame,
                start_ns=start_ns,
                drawn=view.drawn,
            )
        target.write_metadata("agpipe", record)
    return path
