"""Rerun ``.rrd`` files of a plan: terrain mesh, path coloured by mode, switch points, SOC and
energy series on the ``time`` timeline, and a blueprint with the 3D view beside the plots.

Entity paths (``P`` is the optional prefix, e.g. ``plan``; without one the ``/P`` part is left
out) are documented in ``docs/outputs.md``:

- ``world`` (static): view coordinates, right-handed, z up; the ``map`` frame in metres, i.e.
  the terrain CRS shifted to the DEM's south-west corner.
- ``world/terrain`` (static): ``Mesh3D`` with vertex colours by elevation.
- ``world/terrain_slope`` (static, only with terrain layers): the same mesh coloured by slope
  (green flat, red 45 degrees and steeper), hidden in the blueprint until switched on.
- ``world/P/path`` (static): ``LineStrips3D``, one strip per run of one mode.
- ``world/P/switch_points`` (static): ``Points3D`` with labels.
- ``world/P/robot``: ``Points3D``, one row per sample on ``time``.
- ``map/P/path`` (static) and ``map/P/robot`` (per sample on ``time``): ``GeoLineStrings``
  and ``GeoPoints`` in WGS 84 for the map view; only when the terrain has a CRS.
- ``plots/soc/P``, ``plots/energy_j/P``, ``plots/power_w/P``, ``plots/mode/P`` (1 flying,
  0 driving): ``Scalars``, one row per sample on ``time``. A plan's samples are its timeline
  at the playback rate (:mod:`agpipe.outputs.timeline`).
- ``plots/soc/P/p05``, ``plots/soc/P/p95``: the SOC band of a plan with one, in the SOC plot.

``time`` is a duration timeline in seconds from the start (``t_s``), so a real run aligned to
the same start shares it. The run metadata is the recording property ``agpipe``.
"""

from __future__ import annotations

import contextlib
import uuid
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import rerun as rr
import rerun.blueprint as rrb
import rerun_bindings
from rerun.blueprint.api import VisualizerLike
from rerun.encodings import EntityPathLike
from rerun.error_utils import catch_and_log_exceptions

from agpipe.outputs import _scene
from agpipe.outputs._files import atomic_path, run_metadata
from agpipe.outputs._scene import (
    DrawnSamples,
    MapFrame,
    PathArrays,
    PlanView,
    Rgba,
    checked_view,
)
from agpipe.outputs.timeline import DEFAULT_RATE_HZ, PathDrawing
from agpipe.terrain.layers import TerrainLayers
from agpipe.types import Plan, SwitchKind, Terrain

__all__ = [
    "APPLICATION_ID",
    "PLAN_PLOTS",
    "TIMELINE",
    "TerrainMeshes",
    "build_terrain_meshes",
    "entity_path",
    "log_path_entities",
    "log_terrain_entities",
    "open_rrd_atomic",
    "plan_blueprint",
    "write_plan_rrd",
]

TIMELINE = "time"
"""The duration timeline (seconds from the start) every series is logged on."""

APPLICATION_ID = "agpipe"
"""Rerun application id of every agpipe recording (the viewer keys blueprints by it)."""

_LINE_UI_POINTS = 2.5  # path half-width in UI points, independent of zoom


def entity_path(root: str, name: str, prefix: str) -> str:
    """``root/prefix/name`` for 3D entities (``root`` = ``world``) and ``root/name/prefix`` for
    plots (``root`` = ``plots``), so one plot view shows every prefix of a quantity."""
    stem = prefix.strip("/")
    if not stem:
        return f"{root}/{name}"
    return f"{root}/{name}/{stem}" if root == "plots" else f"{root}/{stem}/{name}"


PLAN_PLOTS: tuple[tuple[str, str], ...] = (
    ("plots/soc", "SOC"),
    ("plots/power_w", "Power (W)"),
    ("plots/mode", "Mode (1 = flying)"),
    ("plots/energy_j", "Energy (J)"),
)


def plan_blueprint(
    plots: Sequence[tuple[str, str]] = PLAN_PLOTS,
    hidden: Sequence[str] = ("world/terrain_slope",),
    errors: Sequence[tuple[str, str]] = (),
) -> rrb.Blueprint:
    """The 3D view of ``world`` on the left (entities ``hidden`` switched off until the user
    turns them on), one time-series view per ``(origin, title)`` of ``plots`` stacked on the
    right, and, when given, a third column of ``errors`` views."""
    overrides: dict[EntityPathLike, VisualizerLike] = {
        entity: rrb.EntityBehavior(visible=False) for entity in hidden
    }
    columns: list[rrb.Container | rrb.View] = [
        rrb.Vertical(
            rrb.Spatial3DView(origin="/world", name="Terrain and path", overrides=overrides),
            rrb.MapView(origin="/map", name="Map"),
            row_shares=[3.0, 1.0],
        ),
        rrb.Vertical(*(rrb.TimeSeriesView(origin=f"/{o}", name=n) for o, n in plots)),
    ]
    shares = [2.0, 1.0]
    if errors:
        columns.append(
            rrb.Vertical(*(rrb.TimeSeriesView(origin=f"/{o}", name=n) for o, n in errors))
        )
        shares = [2.0, 1.0, 1.0]
    return rrb.Blueprint(
        rrb.Horizontal(*columns, column_shares=shares),
        collapse_panels=True,
    )


def _blueprint_stream(blueprint: rrb.Blueprint) -> rr.RecordingStream:
    """A blueprint stream holding ``blueprint``: what ``RecordingStream.save(default_blueprint=)``
    builds internally, made here so that it can be disconnected, since the SDK never releases
    it (nor its threads) otherwise."""
    stream = rr.RecordingStream._from_native(
        rerun_bindings.new_blueprint(
            application_id=APPLICATION_ID,
            make_default=False,
            make_thread_default=False,
            default_enabled=True,
        )
    )
    stream.set_time("blueprint", sequence=0)
    blueprint._log_to_stream(stream)
    return stream


@contextlib.contextmanager
def open_rrd_atomic(
    path: Path, *, recording_name: str, blueprint: rrb.Blueprint
) -> Iterator[rr.RecordingStream]:
    """A new recording (with ``blueprint`` as its default) whose file replaces ``path`` when
    the body finishes; if it raises, ``path`` is left as it was.

    The SDK encodes into memory and agpipe writes the bytes (atomically), so a full disk or a
    name too long is one OSError naming the file, as for every other output; the SDK's own
    file sink only logs such a failure, leaves its temporary file, and can block its caller.
    Inside the body the Rerun SDK runs in strict mode (on this thread), so a bad call raises
    instead of logging a warning and writing an incomplete file.
    """
    # The SDK keeps every dropped recording with its threads and buffers until swept
    # (rerun-io/rerun#2116); sweeping the earlier files' recordings here, and disconnecting the
    # blueprint stream below, keeps a batch worker that writes many files bounded.
    rerun_bindings.flush_and_cleanup_orphaned_recordings()
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
    bp_stream = _blueprint_stream(blueprint)
    try:
        stream = rr.binary_stream(recording=rec)
        rerun_bindings.send_blueprint(
            bp_stream.memory_recording().storage, False, True, recording=rec.to_native()
        )
        with catch_and_log_exceptions(context="agpipe rrd writer", strict=True):
            rec.send_recording_name(recording_name)
            yield rec
        rec.flush()
        data = stream.read(flush=True)
    finally:
        rec.disconnect()
        bp_stream.disconnect()
    with atomic_path(path) as tmp:
        tmp.write_bytes(data or b"")


@dataclass(frozen=True, eq=False)
class TerrainMeshes:
    """The terrain meshes of one DEM as the ``.rrd`` files draw them, built once and reusable
    across the files of one DEM (:func:`build_terrain_meshes`): ``positions`` ``(V, 3)``
    float32 map-frame vertices (m), ``triangles`` ``(T, 3)`` vertex indices, and per entity
    (``world/terrain``, ``world/terrain_slope``) ``(V, 3)`` uint8 vertex colours."""

    source_transform: tuple[float, float, float, float, float, float]
    source_shape: tuple[int, int]
    positions: npt.NDArray[np.float32]
    triangles: npt.NDArray[np.uint32]
    colors: Mapping[str, npt.NDArray[np.uint8]]

    def matches(self, terrain: Terrain) -> bool:
        """True when these meshes were built from a DEM on the same grid as ``terrain``."""
        return (
            self.source_transform == terrain.grid.transform
            and self.source_shape == terrain.grid.shape
        )


def build_terrain_meshes(
    terrain: Terrain,
    *,
    frame: MapFrame,
    layers: TerrainLayers | None = None,
    max_side: int = 256,
) -> TerrainMeshes:
    """The terrain mesh (block-averaged to at most ``max_side`` vertices a side) coloured by
    elevation, and with ``layers`` the same mesh coloured by slope."""
    surface = _scene.terrain_surface(terrain, frame, max_side)
    vertices, triangles, colors = _scene.surface_mesh(surface)
    meshes = {"world/terrain": colors}
    if layers is not None:
        slope = Terrain(elevation_m=layers.slope_deg, grid=terrain.grid)
        slope_surface = _scene.terrain_surface(slope, frame, max_side)
        meshes["world/terrain_slope"] = _scene.slope_colors(slope_surface.elevation_m).reshape(
            -1, 4
        )
    return TerrainMeshes(
        source_transform=terrain.grid.transform,
        source_shape=terrain.grid.shape,
        positions=vertices.astype(np.float32),
        triangles=triangles,
        colors={k: (rgba * 255).round().astype(np.uint8) for k, rgba in meshes.items()},
    )


def log_terrain_entities(
    rec: rr.RecordingStream,
    terrain: Terrain,
    *,
    frame: MapFrame,
    layers: TerrainLayers | None = None,
    max_side: int = 256,
    meshes: TerrainMeshes | None = None,
) -> list[str]:
    """Log ``world`` view coordinates and the terrain mesh (block-averaged to at most
    ``max_side`` vertices a side) at ``world/terrain``, and with ``layers`` the same mesh
    coloured by slope at ``world/terrain_slope``; all static. ``meshes``: those meshes built
    already (:func:`build_terrain_meshes`). Returns the mesh entities."""
    if meshes is None:
        meshes = build_terrain_meshes(terrain, frame=frame, layers=layers, max_side=max_side)
    elif not meshes.matches(terrain):
        raise ValueError(f"the terrain meshes were built for another grid than {terrain.source!r}")
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for entity, rgba in meshes.colors.items():
        rec.log(
            entity,
            rr.Mesh3D(
                vertex_positions=meshes.positions,
                triangle_indices=meshes.triangles,
                vertex_colors=rgba,
            ),
            static=True,
        )
    return list(meshes.colors)


def _rgb(rgba: Rgba) -> list[int]:
    return [round(255 * c) for c in rgba[:3]]


def _mode_colors(fly: npt.NDArray[np.bool_]) -> npt.NDArray[np.uint8]:
    """``(n, 3)`` RGB of each sample's mode (fly or drive), looked up rather than built per
    sample."""
    table = np.array([_rgb(_scene.DRIVE_RGBA), _rgb(_scene.FLY_RGBA)], dtype=np.uint8)
    return table[np.asarray(fly, dtype=np.intp)]


def log_path_entities(
    rec: rr.RecordingStream,
    prefix: str,
    drawing: PathDrawing,
    *,
    frame: MapFrame,
    drawn: DrawnSamples | None = None,
) -> dict[str, int]:
    """Log one path under ``prefix`` (``""`` or e.g. ``"plan"``); see the module docstring.

    ``drawing.samples`` are the robot's timeline: ``x``/``y`` metres in the terrain CRS
    (shifted into ``frame`` here), ``z`` absolute metres, ``t_s`` seconds from the start,
    ``soc`` in [0, 1], ``energy_j`` cumulative joules; ``drawing.power_w`` watts (optional),
    ``drawing.line`` the path drawn (default: the samples), ``drawing.marker_size_m`` the
    diameter of switch points and the robot (m). Returns the number of rows logged per entity.
    ``drawn`` is ``DrawnSamples.of(frame, drawing.samples)`` when the caller has it already.
    """
    if drawn is None:
        drawn = DrawnSamples.of(frame, drawing.samples)
    path = drawn.path
    line, marker_size_m, switch_points = drawing.line, drawing.marker_size_m, drawing.switch_points
    points = path.points().astype(np.float32)
    shape = path if line is None else PathArrays.of_line(frame, line)
    shape_points = shape.points().astype(np.float32)
    runs = [(a, b, f) for a, b, f in _scene.mode_runs(shape.fly) if b > a]
    path_entity = entity_path("world", "path", prefix)
    rec.log(
        path_entity,
        rr.LineStrips3D(
            [shape_points[a : b + 1] for a, b, _ in runs],
            colors=[_rgb(_scene.FLY_RGBA if f else _scene.DRIVE_RGBA) for _, _, f in runs],
            radii=rr.components.Radius.ui_points(_LINE_UI_POINTS),
            labels=["fly" if f else "drive" for _, _, f in runs],
            show_labels=False,
        ),
        static=True,
    )
    counters: dict[str, int] = {}
    labels: list[str] = []
    for sp in switch_points:
        counters[sp.kind] = counters.get(sp.kind, 0) + 1
        labels.append(f"{sp.kind} {counters[sp.kind]}")
    switch_entity = entity_path("world", "switch_points", prefix)
    rec.log(
        switch_entity,
        rr.Points3D(
            np.array(
                [[sp.x - frame.origin_x_m, sp.y - frame.origin_y_m, sp.z] for sp in switch_points],
                dtype=np.float32,
            ).reshape(-1, 3),
            radii=0.5 * marker_size_m,
            colors=[
                _rgb(_scene.TAKEOFF_RGBA if sp.kind == SwitchKind.TAKEOFF else _scene.LANDING_RGBA)
                for sp in switch_points
            ],
            labels=labels,
            show_labels=True,
        ),
        static=True,
    )
    # Whole nanoseconds, rounded as the MCAP log times are (the SDK would truncate floats).
    offsets = np.rint(path.t_s * 1e9).astype(np.int64).astype("timedelta64[ns]")
    times = [rr.TimeColumn(TIMELINE, duration=offsets)]
    robot_entity = entity_path("world", "robot", prefix)
    rec.send_columns(
        robot_entity,
        indexes=times,
        columns=rr.Points3D.columns(
            positions=points,
            colors=_mode_colors(path.fly),
            radii=np.full(len(path), 0.5 * marker_size_m, dtype=np.float32),
        ),
    )
    counts_map = _log_map(rec, prefix, frame, drawn, shape, times)
    soc_entity = entity_path("plots", "soc", prefix)
    energy_entity = entity_path("plots", "energy_j", prefix)
    rec.send_columns(soc_entity, indexes=times, columns=rr.Scalars.columns(scalars=path.soc))
    rec.send_columns(
        energy_entity, indexes=times, columns=rr.Scalars.columns(scalars=path.energy_j)
    )
    mode_entity = entity_path("plots", "mode", prefix)
    rec.send_columns(
        mode_entity, indexes=times, columns=rr.Scalars.columns(scalars=path.fly.astype(float))
    )
    n = len(path)
    # The plan's SOC band (PlanTrack.soc_p05/soc_p95) under the SOC entity, in its plot.
    band_entities = []
    for name in ("soc_p05", "soc_p95"):
        values = getattr(drawing.samples, name, None)
        if values is not None:
            band_entities.append(f"{soc_entity}/{name.removeprefix('soc_')}")
            rec.send_columns(
                band_entities[-1],
                indexes=times,
                columns=rr.Scalars.columns(scalars=np.asarray(values, np.float64)),
            )
    counts = {
        path_entity: 1,
        switch_entity: 1,
        robot_entity: n,
        soc_entity: n,
        energy_entity: n,
        mode_entity: n,
        **dict.fromkeys(band_entities, n),
    }
    counts |= counts_map
    power_w = drawing.power_w
    if power_w is not None:
        power_entity = entity_path("plots", "power_w", prefix)
        rec.send_columns(
            power_entity,
            indexes=times,
            columns=rr.Scalars.columns(scalars=np.asarray(power_w, np.float64)),
        )
        counts[power_entity] = n
    return counts


def _log_map(
    rec: rr.RecordingStream,
    prefix: str,
    frame: MapFrame,
    drawn: DrawnSamples,
    shape: PathArrays,
    times: list[rr.TimeColumn],
) -> dict[str, int]:
    """``map/P/path`` (static line, WGS 84) and ``map/P/robot`` (per sample) for the map
    view; nothing without a CRS."""
    if frame.crs is None or drawn.lon_lat is None:
        return {}
    from agpipe.terrain.crs import transform_points

    lon, lat = transform_points(
        frame.crs, "EPSG:4326", shape.x + frame.origin_x_m, shape.y + frame.origin_y_m
    )
    line_entity = entity_path("map", "path", prefix)
    robot_entity = entity_path("map", "robot", prefix)
    rgb = _rgb(_scene.FLY_RGBA if prefix.strip("/") != "real" else _scene.TAKEOFF_RGBA)
    rec.log(
        line_entity,
        rr.GeoLineStrings(
            lat_lon=[np.column_stack([lat, lon])],
            colors=[rgb],
            radii=rr.components.Radius.ui_points(2.0),
        ),
        static=True,
    )
    n = len(drawn.path)
    rec.send_columns(
        robot_entity,
        indexes=times,
        columns=rr.GeoPoints.columns(
            positions=np.column_stack([drawn.lon_lat[1], drawn.lon_lat[0]]),
            colors=_mode_colors(drawn.path.fly),
            radii=np.full(n, -6.0, dtype=np.float32),  # negative: UI points
        ),
    )
    return {line_entity: 1, robot_entity: n}


def write_plan_rrd(
    path: Path,
    *,
    scenario_id: str,
    plan: Plan,
    terrain: Terrain,
    layers: TerrainLayers | None = None,
    metadata: Mapping[str, str] = {},
    rate_hz: float = DEFAULT_RATE_HZ,
    view: PlanView | None = None,
    meshes: TerrainMeshes | None = None,
) -> Path:
    """Write ``plan`` over ``terrain`` as a Rerun recording at ``path`` (atomically), with
    :func:`plan_blueprint` as its default blueprint, and return ``path``. The robot, SOC,
    energy, power and mode are the plan's timeline sampled at ``rate_hz``.

    With ``layers``, a second terrain mesh coloured by slope is logged (hidden at first). The
    recording property ``agpipe`` holds the same run metadata as the MCAP ``agpipe``
    record (plus ``metadata``, whose keys must not collide with it). ``view``: the plan's
    drawn path at ``rate_hz`` (:func:`~agpipe.outputs._scene.plan_view`) when the caller has it;
    ``meshes``: the terrain meshes of ``terrain`` and ``layers``, reused across the plans of one
    DEM (:func:`build_terrain_meshes`).
    """
    frame = MapFrame.of_grid(terrain.grid)
    facts = {
        "map_frame": "map = terrain CRS - (map_origin_x_m, map_origin_y_m); z unchanged",
        "map_origin_x_m": repr(frame.origin_x_m),
        "map_origin_y_m": repr(frame.origin_y_m),
        "time_convention": f"timeline '{TIMELINE}' = t_s as a duration in seconds",
        "rate_hz": repr(rate_hz),
    }
    record = run_metadata(
        scenario_id=scenario_id, plan=plan, terrain=terrain, extra=metadata, facts=facts
    )
    with open_rrd_atomic(path, recording_name=scenario_id, blueprint=plan_blueprint()) as rec:
        values = rr.AnyValues()
        for key, value in record.items():
            # A one-element list: a bare empty string would be dropped as an empty batch.
            values.with_component_from_data(key, [value])
        rec.send_property("agpipe", values)
        log_terrain_entities(rec, terrain, frame=frame, layers=layers, meshes=meshes)
        view = checked_view(view, plan, terrain, rate_hz)
        if view is not None:
            log_path_entities(rec, "", view.drawing, frame=frame, drawn=view.drawn)
    return path
