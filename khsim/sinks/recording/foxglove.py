"""Builders of Foxglove well-known messages (as JSON-ready dicts) from khsim objects.

Foxglove works in metres; khsim in millimetres. Everything here converts. The table
frame is ``world`` (origin at the table's lower-left corner, z up); robot ``i`` is the
frame ``robot<i>``, moved by ``/tf``; the robot bodies in ``/scene`` are locked to their
frames, so Foxglove's 3D panel shows them moving with no set-up.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from khsim.base.body import BODY_HEIGHT_MM, BODY_RADIUS_MM
from khsim.base.palette import robot_color_rgb
from khsim.sim.scenario import Scenario

if TYPE_CHECKING:
    from khsim.sim.calibration import IRCalibration

JSON = dict[str, Any]
MM = 0.001  # metres per millimetre
WORLD = "world"
WALL_THICKNESS_MM = 10.0
WALL_HEIGHT_MM = 50.0

_IDENTITY_Q = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
_ORIGIN = {"x": 0.0, "y": 0.0, "z": 0.0}


def stamp(t: float) -> JSON:
    """``{sec, nsec}`` of a non-negative time in seconds."""
    sec, nsec = divmod(max(0, round(t * 1e9)), 1_000_000_000)  # time_ns, inlined
    return {"sec": sec, "nsec": nsec}


def time_ns(t: float) -> int:
    """Seconds to integer nanoseconds (rounded; negative times clamp to 0)."""
    return max(0, int(round(t * 1e9)))


def robot_frame(robot_id: int) -> str:
    return f"robot{robot_id}"


def yaw_quaternion(heading_rad: float) -> JSON:
    half = 0.5 * heading_rad
    return {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)}


def heading_from_quaternion(q: JSON) -> float:
    """Yaw of a quaternion (rotation about z), radians."""
    return 2.0 * math.atan2(q["z"], q["w"])


def color(rgb: tuple[float, float, float], a: float = 1.0) -> JSON:
    return {"r": rgb[0], "g": rgb[1], "b": rgb[2], "a": a}


def pose(x_mm: float, y_mm: float, z_mm: float = 0.0, heading_rad: float = 0.0) -> JSON:
    return {
        "position": {"x": x_mm * MM, "y": y_mm * MM, "z": z_mm * MM},
        "orientation": yaw_quaternion(heading_rad) if heading_rad else dict(_IDENTITY_Q),
    }


def frame_transforms(t: float, ids: list[int], poses: list[tuple[float, float, float]]) -> JSON:
    """``foxglove.FrameTransforms``: ``world`` -> ``robot<i>`` for every robot.

    On the recorder's hot path (every pose sample): frame names are cached and the yaw
    quaternion is inlined."""
    ts = stamp(t)
    sin, cos = math.sin, math.cos
    return {
        "transforms": [
            {
                "timestamp": ts,
                "parent_frame_id": WORLD,
                "child_frame_id": _frame_name(i),
                "translation": {"x": x * MM, "y": y * MM, "z": 0.0},
                "rotation": {"x": 0.0, "y": 0.0, "z": sin(0.5 * h), "w": cos(0.5 * h)},
            }
            for i, (x, y, h) in zip(ids, poses, strict=True)
        ]
    }


@functools.cache
def _frame_name(robot_id: int) -> str:
    return robot_frame(robot_id)


def object_frame(index: int) -> str:
    return f"object{index}"


def object_transforms(t: float, poses: list[list[float]]) -> list[JSON]:
    """``world`` -> ``object<k>`` transforms (origin at the object's centre) for
    object poses ``(x_mm, y_mm, z_mm, yaw_rad)``, to append to a ``/tf`` message."""
    ts = stamp(t)
    return [
        {
            "timestamp": ts,
            "parent_frame_id": WORLD,
            "child_frame_id": object_frame(k),
            "translation": {"x": x * MM, "y": y * MM, "z": z * MM},
            "rotation": {"x": 0.0, "y": 0.0, "z": math.sin(0.5 * h), "w": math.cos(0.5 * h)},
        }
        for k, (x, y, z, h) in enumerate(poses)
    ]


def _object_entity(t: float, k: int, o: Any) -> JSON:
    """One movable object, locked to its ``object<k>`` frame."""
    g = o.grey / 255.0
    shape = {
        "pose": pose(0.0, 0.0, 0.0),
        "color": color((g, g, 0.6 * g + 0.2)),
    }
    if o.shape == "cylinder":
        d = 2 * o.size[0] * MM
        shape |= {
            "size": {"x": d, "y": d, "z": o.height * MM},
            "bottom_scale": 1.0,
            "top_scale": 1.0,
        }
        return _entity(t, object_frame(k), object_frame(k), cylinders=[shape])
    shape["size"] = {"x": o.size[0] * MM, "y": o.size[1] * MM, "z": o.height * MM}
    return _entity(t, object_frame(k), object_frame(k), cubes=[shape])


def log(t: float, level: int, message: str, name: str, file: str = "", line: int = 0) -> JSON:
    """``foxglove.Log``. ``level``: 1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL."""
    return {
        "timestamp": stamp(t),
        "level": int(level),
        "message": message,
        "name": name,
        "file": file,
        "line": max(0, int(line)),
    }


EVENT_PREFIX = "khsim.event."


def event_log(t: float, kind: str, text: str, robot: int | None = None, level: int = 2) -> JSON:
    """An event (goal reached, pause, protocol error, ...) as a ``foxglove.Log`` line named
    ``khsim.event.<kind>``; a robot's events read ``robot N: <text>``."""
    message = text if robot is None else f"robot {int(robot)}: {text}"
    return log(t, level, message, EVENT_PREFIX + kind)


def _entity(t: float, entity_id: str, frame_id: str = WORLD, **primitives: list[JSON]) -> JSON:
    entity: JSON = {
        "timestamp": stamp(t),
        "frame_id": frame_id,
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": frame_id != WORLD,
        "metadata": [],
    }
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts"):
        entity[kind] = primitives.get(kind, [])
    entity["models"] = []
    return entity


def _line(points_mm: list[tuple[float, float, float]], rgb, thickness_m: float, loop: bool) -> JSON:
    return {
        "type": 1 if loop else 0,
        "pose": {"position": dict(_ORIGIN), "orientation": dict(_IDENTITY_Q)},
        "thickness": thickness_m,
        "scale_invariant": False,
        "points": [{"x": x * MM, "y": y * MM, "z": z * MM} for x, y, z in points_mm],
        "color": color(rgb),
        "colors": [],
        "indices": [],
    }


def _prism_triangles(polygon: tuple[tuple[float, float], ...], height_mm: float) -> list[JSON]:
    """Side walls and a fan-triangulated top of an extruded polygon (convex or star-shaped)."""
    pts: list[JSON] = []
    n = len(polygon)
    for k in range(n):
        (x0, y0), (x1, y1) = polygon[k], polygon[(k + 1) % n]
        quad = [(x0, y0, 0), (x1, y1, 0), (x1, y1, height_mm), (x0, y0, height_mm)]
        for a, b, c in ((0, 1, 2), (0, 2, 3)):
            pts.extend(
                {"x": p[0] * MM, "y": p[1] * MM, "z": p[2] * MM}
                for p in (quad[a], quad[b], quad[c])
            )
    for k in range(1, n - 1):
        for x, y in (polygon[0], polygon[k], polygon[k + 1]):
            pts.append({"x": x * MM, "y": y * MM, "z": height_mm * MM})
    return [
        {
            "pose": {"position": dict(_ORIGIN), "orientation": dict(_IDENTITY_Q)},
            "points": pts,
            "color": color((0.45, 0.42, 0.40)),
            "colors": [],
            "indices": [],
        }
    ]


def _walls(scenario: Scenario) -> list[JSON]:
    w, h, t, z = scenario.width, scenario.height, WALL_THICKNESS_MM, WALL_HEIGHT_MM
    boxes = [  # centre x, centre y, size x, size y
        (w / 2, -t / 2, w + 2 * t, t),
        (w / 2, h + t / 2, w + 2 * t, t),
        (-t / 2, h / 2, t, h),
        (w + t / 2, h / 2, t, h),
    ]
    return [
        {
            "pose": pose(cx, cy, z / 2),
            "size": {"x": sx * MM, "y": sy * MM, "z": z * MM},
            "color": color((0.30, 0.30, 0.34)),
        }
        for cx, cy, sx, sy in boxes
    ]


def scene_update(scenario: Scenario, t: float = 0.0) -> JSON:
    """``foxglove.SceneUpdate`` with the table, walls, obstacles, goals and robot bodies."""
    w, h = scenario.width, scenario.height
    entities = [
        _entity(
            t,
            "table",
            cubes=[
                {
                    "pose": pose(w / 2, h / 2, -1.0),
                    "size": {"x": w * MM, "y": h * MM, "z": 0.002},
                    "color": color((0.93, 0.91, 0.86)),
                }
            ]
            + _walls(scenario),
        )
    ]
    for k, obstacle in enumerate(scenario.obstacles):
        entities.append(
            _entity(
                t, f"obstacle{k}", triangles=_prism_triangles(obstacle.polygon, obstacle.height)
            )
        )
    for i, spec in enumerate(scenario.robots):
        rgb = robot_color_rgb(i)
        body = {
            "pose": pose(0.0, 0.0, BODY_HEIGHT_MM / 2),
            "size": {
                "x": 2 * BODY_RADIUS_MM * MM,
                "y": 2 * BODY_RADIUS_MM * MM,
                "z": BODY_HEIGHT_MM * MM,
            },
            "bottom_scale": 1.0,
            "top_scale": 1.0,
            "color": color(rgb),
        }
        arrow = {
            "pose": pose(0.0, 0.0, BODY_HEIGHT_MM + 2.0),
            "shaft_length": 0.8 * BODY_RADIUS_MM * MM,
            "shaft_diameter": 0.006,
            "head_length": 0.012,
            "head_diameter": 0.014,
            "color": color((1.0, 1.0, 1.0)),
        }
        label = {
            "pose": pose(0.0, 0.0, BODY_HEIGHT_MM + 20.0),
            "billboard": True,
            "font_size": 14.0,
            "scale_invariant": True,
            "color": color((0.1, 0.1, 0.1)),
            "text": f"R{i}",
        }
        entities.append(
            _entity(
                t, robot_frame(i), robot_frame(i), cylinders=[body], arrows=[arrow], texts=[label]
            )
        )
        if spec.goal is not None:
            gx, gy = spec.goal
            goal = {
                "pose": pose(gx, gy, 5.0),
                "size": {"x": 0.02, "y": 0.02, "z": 0.01},
                "bottom_scale": 1.0,
                "top_scale": 0.0,
                "color": color(rgb, 0.8),
            }
            entities.append(_entity(t, f"goal{i}", cylinders=[goal]))
    entities += [_object_entity(t, k, o) for k, o in enumerate(scenario.objects)]
    return {"deletions": [], "entities": entities}


def waypoint_markers(t: float, robot_id: int, path_mm: list[tuple[float, float]]) -> JSON:
    """``foxglove.SceneUpdate`` replacing robot ``robot_id``'s drawn waypoint path."""
    rgb = robot_color_rgb(robot_id)
    points = [(x, y, 3.0) for x, y in path_mm]
    lines = [_line(points, rgb, 0.004, loop=False)] if len(points) >= 2 else []
    spheres = [
        {
            "pose": pose(x, y, 3.0),
            "size": {"x": 0.01, "y": 0.01, "z": 0.01},
            "color": color(rgb),
        }
        for x, y, _ in points
    ]
    return {
        "deletions": [],
        "entities": [_entity(t, f"waypoints{robot_id}", lines=lines, spheres=spheres)],
    }


# ---------------------------------------------------------------- IR rays

IR_RAY_THICKNESS_M = 0.0015
IR_RAY_COLOR = {"r": 0.85, "g": 0.15, "b": 0.10, "a": 0.9}
IR_LEVELS = 256  # readings 0..1023 come in steps of 4: r >> 2 is the level


def ir_ray_table_mm(cal: IRCalibration | None = None) -> Any:
    """Ray length (mm, from the sensor) per sensor and reading level, ``(8, 256)``: the
    IR response ``cal`` (a robot profile's; None: the built-in fit of
    :mod:`khsim.sim.calibration`), at nominal gain and for a perpendicular white wall,
    inverted, so a reading ``r`` gives the wall distance at which the sensor reads ``r``
    and a ray ends where the robot "sees" the obstacle; readings at or below the floor
    (nothing seen) give the full reach (``khsim.sim.sensors.ir.REACH_MM``), saturated ones
    (touching) about 0. Cached per response."""
    from khsim.sim.sensors.ir import calibration

    return _cached(_TABLES, cal or calibration(), _ray_table)


def _cached(store: dict[int, tuple[Any, Any]], cal: IRCalibration, build: Any) -> Any:
    """``build(cal)``, once per response object (kept, so that its id stays its own)."""
    hit = store.get(id(cal))
    if hit is None:
        hit = store[id(cal)] = (cal, build(cal))
    return hit[1]


def _ray_table(cal: IRCalibration) -> Any:
    import numpy as np

    from khsim.sim.sensors.ir import REACH_MM

    distance = np.linspace(0.0, REACH_MM, 2001)
    wall = cal.wall_reading(distance)  # (8, d), falling with distance
    levels = np.arange(IR_LEVELS) * 4.0
    table = np.stack([np.interp(levels, w[::-1], distance[::-1]) for w in wall])
    table.flags.writeable = False
    return table


_TABLES: dict[int, tuple[Any, Any]] = {}
_SEGMENTS: dict[int, tuple[Any, Any]] = {}


def ir_ray_lengths_mm(readings: Any, cals: Sequence[IRCalibration | None] | None = None) -> Any:
    """Ray lengths (mm) for readings ``(n, 8)``, robot ``i``'s from its response ``cals[i]``
    (None: the built-in fit; see :func:`ir_ray_table_mm`)."""
    import numpy as np

    r = np.clip(np.asarray(readings, dtype=np.int64), 0, 1023) >> 2
    if cals is None:
        return ir_ray_table_mm()[np.arange(8), r]
    tables = np.stack([ir_ray_table_mm(c) for c in cals])  # (n, 8, 256)
    return tables[np.arange(len(r))[:, None], np.arange(8), r]


def ir_ray_segments(cal: IRCalibration | None = None) -> list[list[Any]]:
    """Per sensor and reading level, the ray's two robot-frame ``foxglove.Point3`` (the
    sensor on the rim, the end), as one pre-encoded ``orjson.Fragment`` ``{start},{end}``:
    built once per response for its 8 x 256 rays, so a message costs no float formatting.
    What :func:`ir_rays` takes per robot."""
    from khsim.sim.sensors.ir import calibration

    return _cached(_SEGMENTS, cal or calibration(), _segments)


def _segments(cal: IRCalibration) -> list[list[Any]]:
    import numpy as np
    import orjson

    from khsim.base.body import IR_DIRECTION_DEG, IR_POLAR_DEG

    polar = np.radians(IR_POLAR_DEG)
    look = np.radians(IR_DIRECTION_DEG)
    z = round(BODY_HEIGHT_MM / 2 * MM, 5)  # the rays' height (khsim.sim.world.ROBOT_Z_MM)
    start = BODY_RADIUS_MM * np.column_stack((np.cos(polar), np.sin(polar)))  # (8, 2)
    look_dir = np.column_stack((np.cos(look), np.sin(look)))
    ends = start[:, None] + ir_ray_table_mm(cal)[..., None] * look_dir[:, None]  # (8, 256, 2)
    table = []
    for (sx, sy), row in zip(
        (start * MM).round(5).tolist(), (ends * MM).round(5).tolist(), strict=True
    ):
        first = orjson.dumps({"x": sx, "y": sy, "z": z})
        table.append(
            [orjson.Fragment(first + b"," + orjson.dumps({"x": x, "y": y, "z": z})) for x, y in row]
        )
    return table


def ir_rays(
    t: float,
    ids: list[int],
    readings: list[list[int]],
    segments: Sequence[list[list[Any]]] | None = None,
) -> JSON:
    """``foxglove.SceneUpdate`` drawing every robot's 8 IR rays: one ``LINE_LIST`` per
    robot in its own frame (``frame_locked``, so the rays move with the body), each ray
    from the sensor on the rim outwards, as long as :func:`ir_ray_table_mm` says for its
    reading (short: something close; full reach: nothing seen). ``readings``: 0..1023;
    ``segments``: each robot's :func:`ir_ray_segments` (None: the built-in fit's for all).

    On the recorder's hot path (every sensor sample), so every ray is pre-encoded: a
    line's ``points`` holds 8 ``orjson.Fragment`` (each a start and an end point), which
    ``orjson.dumps`` (the publisher's encoder) writes out as the 16 points; the published
    bytes are ordinary JSON. Read the points from the encoded bytes, not from the dict."""
    ts = stamp(t)
    entities = []
    if segments is None:
        segments = [ir_ray_segments()] * len(ids)
    for i, (r0, r1, r2, r3, r4, r5, r6, r7), (t0, t1, t2, t3, t4, t5, t6, t7) in zip(
        ids, readings, segments, strict=True
    ):
        points = [
            t0[r0 >> 2], t1[r1 >> 2], t2[r2 >> 2], t3[r3 >> 2],
            t4[r4 >> 2], t5[r5 >> 2], t6[r6 >> 2], t7[r7 >> 2],
        ]  # fmt: skip
        entities.append(
            {
                **_RAY_ENTITY,
                "timestamp": ts,
                "frame_id": _frame_name(i),
                "id": _ray_entity(i),
                "lines": [{**_RAY_LINE, "points": points}],
            }
        )
    return {"deletions": [], "entities": entities}


_RAY_ENTITY: JSON = {  # the key order of _entity (the schema's)
    "timestamp": None,
    "frame_id": None,
    "id": None,
    "lifetime": {"sec": 0, "nsec": 0},
    "frame_locked": True,
    "metadata": [],
    "arrows": [],
    "cubes": [],
    "spheres": [],
    "cylinders": [],
    "lines": None,
    "triangles": [],
    "texts": [],
    "models": [],
}
_RAY_LINE: JSON = {
    "type": 2,  # LINE_LIST: the points pair up into segments
    "pose": {"position": dict(_ORIGIN), "orientation": dict(_IDENTITY_Q)},
    "thickness": IR_RAY_THICKNESS_M,
    "scale_invariant": False,
    "points": None,
    "color": IR_RAY_COLOR,
    "colors": [],
    "indices": [],
}


@functools.cache
def _ray_entity(robot_id: int) -> str:
    return f"ir{robot_id}"
