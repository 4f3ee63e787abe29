"""Builders of Foxglove messages (``foxglove.messages``) from display geometry; no file I/O."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from foxglove import messages as fm

from agpipe.outputs import _scene
from agpipe.outputs._scene import MapFrame, PathArrays, Rgba, TerrainSurface
from agpipe.types import FloatArray, SwitchKind, SwitchPoint

__all__ = [
    "grid_message",
    "mesh_message",
    "path_poses",
    "path_scene",
    "robot_scene",
    "switch_scene",
    "timestamp",
]

_IDENTITY = (0.0, 0.0, 0.0, 1.0)
_LINE_PX = 4.0  # path line width in screen pixels (scale invariant)
_LABEL_PX = 16.0  # label font size in screen pixels


def timestamp(ns: int) -> fm.Timestamp:
    """A Foxglove timestamp from ns since the Unix epoch (exact)."""
    return fm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def color(rgba: Rgba) -> fm.Color:
    return fm.Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def pose(xyz: Sequence[float], quat: Sequence[float] = _IDENTITY) -> fm.Pose:
    """A pose from a position (m) and a quaternion ``(x, y, z, w)``."""
    return fm.Pose(
        position=fm.Vector3(x=xyz[0], y=xyz[1], z=xyz[2]),
        orientation=fm.Quaternion(x=quat[0], y=quat[1], z=quat[2], w=quat[3]),
    )


def grid_message(
    grid: TerrainSurface, fields: Mapping[str, TerrainSurface], frame_id: str
) -> fm.Grid:
    """A Grid with one little-endian float32 field per entry of ``fields`` (same shape as
    ``grid``), rows from south to north, its corner at the grid origin in ``frame_id``."""
    stack = np.stack([f.elevation_m for f in fields.values()], axis=-1).astype("<f4")
    _, cols, n_fields = stack.shape
    return fm.Grid(
        frame_id=frame_id,
        pose=pose((grid.origin_x_m, grid.origin_y_m, 0.0)),
        column_count=cols,
        cell_size=fm.Vector2(x=grid.cell_x_m, y=grid.cell_y_m),
        row_stride=cols * n_fields * 4,
        cell_stride=n_fields * 4,
        fields=[
            fm.PackedElementField(
                name=name, offset=4 * i, type=fm.PackedElementFieldNumericType.Float32
            )
            for i, name in enumerate(fields)
        ],
        data=stack.tobytes(),
    )


def mesh_message(mesh: TerrainSurface, frame_id: str) -> fm.SceneUpdate:
    """A SceneUpdate with entity ``terrain``: one triangle list through the cell centres of
    ``mesh``, vertex colours by elevation."""
    vertices, triangles, colors = _scene.surface_mesh(mesh)
    primitive = fm.TriangleListPrimitive(
        pose=pose((0.0, 0.0, 0.0)),
        points=[fm.Point3(x=x, y=y, z=z) for x, y, z in vertices.tolist()],
        colors=[fm.Color(r=r, g=g, b=b, a=a) for r, g, b, a in colors.tolist()],
        indices=triangles.ravel().tolist(),
    )
    entity = fm.SceneEntity(frame_id=frame_id, id="terrain", triangles=[primitive])
    return fm.SceneUpdate(entities=[entity])


def path_poses(path: PathArrays) -> tuple[list[fm.Pose], FloatArray]:
    """One pose per sample (position, heading of travel) and the ``(N, 4)`` quaternions."""
    quats = _scene.yaw_quaternions(_scene.headings_rad(path.x, path.y))
    poses = [pose(p, q) for p, q in zip(path.points().tolist(), quats.tolist(), strict=True)]
    return poses, quats


def path_scene(path: PathArrays, frame_id: str, stamp: fm.Timestamp) -> fm.SceneUpdate:
    """Entity ``path``: one line strip per run of one mode, drive and fly in their colours."""
    points = path.points().tolist()
    lines = [
        fm.LinePrimitive(
            type=fm.LinePrimitiveLineType.LineStrip,
            pose=pose((0.0, 0.0, 0.0)),
            thickness=_LINE_PX,
            scale_invariant=True,
            points=[fm.Point3(x=p[0], y=p[1], z=p[2]) for p in points[first : last + 1]],
            color=color(_scene.FLY_RGBA if fly else _scene.DRIVE_RGBA),
        )
        for first, last, fly in _scene.mode_runs(path.fly)
        if last > first
    ]
    n_fly = sum(1 for _, _, fly in _scene.mode_runs(path.fly) if fly)
    entity = fm.SceneEntity(
        timestamp=stamp,
        frame_id=frame_id,
        id="path",
        lines=lines,
        metadata=[
            fm.KeyValuePair(key="waypoints", value=str(len(path))),
            fm.KeyValuePair(key="fly_runs", value=str(n_fly)),
        ],
    )
    return fm.SceneUpdate(entities=[entity])


def switch_scene(
    switch_points: Sequence[SwitchPoint], frame: MapFrame, size_m: float, stamp: fm.Timestamp
) -> fm.SceneUpdate:
    """One entity per switch point (``takeoff_1``, ``landing_1``, ...): a sphere of diameter
    ``size_m`` (m) with a text label; where optimisation moved the point, a grey cube at the
    initial point joined to the final one by a line."""
    entities = []
    counters = {SwitchKind.TAKEOFF: 0, SwitchKind.LANDING: 0}
    for sp in switch_points:
        counters[sp.kind] = counters.get(sp.kind, 0) + 1
        name = f"{sp.kind}_{counters[sp.kind]}"
        rgba = _scene.TAKEOFF_RGBA if sp.kind == SwitchKind.TAKEOFF else _scene.LANDING_RGBA
        final = (sp.x - frame.origin_x_m, sp.y - frame.origin_y_m, sp.z)
        initial = (sp.initial_x - frame.origin_x_m, sp.initial_y - frame.origin_y_m, sp.initial_z)
        size = fm.Vector3(x=size_m, y=size_m, z=size_m)
        moved = float(np.hypot(final[0] - initial[0], final[1] - initial[1])) > 1e-6
        cubes, lines = [], []
        if moved:
            half = 0.6 * size_m
            cubes.append(
                fm.CubePrimitive(
                    pose=pose(initial),
                    size=fm.Vector3(x=half, y=half, z=half),
                    color=color(_scene.INITIAL_RGBA),
                )
            )
            lines.append(
                fm.LinePrimitive(
                    type=fm.LinePrimitiveLineType.LineStrip,
                    pose=pose((0.0, 0.0, 0.0)),
                    thickness=2.0,
                    scale_invariant=True,
                    points=[fm.Point3(x=p[0], y=p[1], z=p[2]) for p in (initial, final)],
                    color=color(_scene.INITIAL_RGBA),
                )
            )
        label_at = (final[0], final[1], final[2] + 1.5 * size_m)
        entities.append(
            fm.SceneEntity(
                timestamp=stamp,
                frame_id=frame.frame_id,
                id=name,
                spheres=[fm.SpherePrimitive(pose=pose(final), size=size, color=color(rgba))],
                cubes=cubes,
                lines=lines,
                texts=[
                    fm.TextPrimitive(
                        pose=pose(label_at),
                        billboard=True,
                        font_size=_LABEL_PX,
                        scale_invariant=True,
                        color=color(rgba),
                        text=name.replace("_", " "),
                    )
                ],
                metadata=[
                    fm.KeyValuePair(key=k, value=repr(v))
                    for k, v in (
                        ("x", sp.x),
                        ("y", sp.y),
                        ("z", sp.z),
                        ("r_value", sp.r_value),
                        ("fitness", sp.fitness),
                        ("initial_fitness", sp.initial_fitness),
                    )
                ],
            )
        )
    return fm.SceneUpdate(entities=entities)


def robot_scene(child_frame: str, label: str, size_m: float, stamp: fm.Timestamp) -> fm.SceneUpdate:
    """Entity ``robot``: a box of side ``size_m`` (m) locked to ``child_frame``, so it moves
    with the ``map -> child_frame`` transforms; labelled ``label`` when not empty."""
    texts = []
    if label:
        texts.append(
            fm.TextPrimitive(
                pose=pose((0.0, 0.0, size_m)),
                billboard=True,
                font_size=_LABEL_PX,
                scale_invariant=True,
                color=color(_scene.ROBOT_RGBA),
                text=label,
            )
        )
    body = fm.CubePrimitive(
        pose=pose((0.0, 0.0, 0.25 * size_m)),
        size=fm.Vector3(x=size_m, y=0.7 * size_m, z=0.5 * size_m),
        color=color(_scene.ROBOT_RGBA),
    )
    entity = fm.SceneEntity(
        timestamp=stamp,
        frame_id=child_frame,
        id="robot",
        frame_locked=True,
        cubes=[body],
        texts=texts,
    )
    return fm.SceneUpdate(entities=[entity])
