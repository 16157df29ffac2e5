"""Scenarios: the table, its obstacles, robots, goals and lights.

All coordinates are millimetres after loading (the file's optional ``scale`` has been
applied), origin at the table's lower-left corner, x right, y up. Headings in files are
degrees counter-clockwise from +x; in these dataclasses ``heading_deg`` keeps degrees.

File format (TOML; every key below is the complete set allowed at its level)::

    name = "my-table"            # optional, default: the file's stem
    description = "one line"     # optional
    scale = 1.0                  # optional: multiplies every coordinate and size
    [arena]
    width = 1000                 # walled table, x extent
    height = 800                 # y extent
    [[obstacle]]
    polygon = [[100, 100], [300, 100], [200, 250]]   # simple polygon, concave allowed
    height = 50                  # optional, times scale (default: 50 mm, not scaled)
    [[robot]]
    start = [500, 400, 90]       # x, y, heading in degrees CCW from +x ([x, y] = heading 0)
    goal = [800, 600]            # optional
    [[light]]
    position = [500, 700]
    height = 50                  # optional, times scale (default: 50 mm, not scaled)

Every problem raises :class:`khsim.errors.ScenarioError` with ``file: field: reason``;
indices in fields count from 0 in file order (``obstacle[2]`` is the third obstacle).
Coordinates quoted in messages are in the file's own units; distances are in mm.
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from khsim import geometry
from khsim.body import BODY_RADIUS_MM
from khsim.errors import ScenarioError

Point = tuple[float, float]

DEFAULT_OBSTACLE_HEIGHT_MM = 50.0
DEFAULT_LIGHT_HEIGHT_MM = 50.0
CLUTTER_NAME = re.compile(r"^clutter-(\d+)x(\d+)(?:-s(\d+))?$")
CLUTTER_PATTERN = "clutter-<OBSTACLES>x<ROBOTS>[-s<SEED>]"
MAX_CLUTTER_OBSTACLES = 2000  # by name; placement slows down steeply beyond this
MAX_CLUTTER_ROBOTS = 20000


@dataclass(frozen=True)
class Obstacle:
    polygon: tuple[Point, ...]  # simple polygon, counter-clockwise, not closed (last != first)
    height: float = 50.0  # mm


@dataclass(frozen=True)
class RobotSpec:
    start: tuple[float, float, float]  # x_mm, y_mm, heading_deg
    goal: Point | None = None


@dataclass(frozen=True)
class Light:
    position: Point
    height: float = 50.0  # mm above the table


@dataclass(frozen=True)
class Scenario:
    name: str
    width: float  # mm, x extent of the walled table
    height: float  # mm, y extent
    obstacles: tuple[Obstacle, ...] = ()
    robots: tuple[RobotSpec, ...] = ()
    lights: tuple[Light, ...] = ()
    scale: float = 1.0  # the file's scale (already applied to every coordinate above)
    source: str = "<dict>"  # path, "builtin:NAME" or "<dict>"
    text: str | None = field(default=None, compare=False)  # original TOML text, if any
    description: str = ""  # one line, from the file's optional `description`


# --------------------------------------------------------------------------- public API


def load_scenario(source: str | os.PathLike | Mapping[str, Any]) -> Scenario:
    """Load and validate a scenario.

    ``source`` is a path to a ``.toml`` file, a built-in name (see
    :func:`list_builtin_scenarios`; random clutter is ``clutter-<O>x<R>[-s<SEED>]``, e.g.
    ``clutter-20x10-s3`` = 20 obstacles, 10 robots, seed 3), or a dict shaped like the
    TOML. Raises :class:`ScenarioError` (``file: field: reason``) for any problem.
    """
    if isinstance(source, Mapping):
        scenario = parse_scenario(source, "<dict>", default_name="scenario")
        return dataclasses.replace(scenario, text=scenario_to_toml(scenario))
    if isinstance(source, os.PathLike) or os.path.exists(str(source)):
        return _load_file(Path(source), str(source))
    name = str(source)
    match = CLUTTER_NAME.match(name)
    if match:
        from khsim.clutter import random_clutter

        n_obs, n_rob, seed = int(match[1]), int(match[2]), int(match[3] or 0)
        if n_obs > MAX_CLUTTER_OBSTACLES or n_rob > MAX_CLUTTER_ROBOTS:
            raise ScenarioError(
                name,
                "name",
                f"at most {MAX_CLUTTER_OBSTACLES} obstacles and {MAX_CLUTTER_ROBOTS} robots "
                "in random clutter",
            )
        return random_clutter(n_obs, n_rob, seed)
    builtin = _builtin_files().get(name)
    if builtin is not None:
        return _load_text(builtin.read_text(encoding="utf-8"), f"builtin:{name}", name)
    if name.endswith(".toml") or os.sep in name or "/" in name:
        raise ScenarioError(name, "file", "no such file")
    known = ", ".join([n for n, _ in list_builtin_scenarios()])
    raise ScenarioError(name, "name", f"not a file or a built-in scenario (built-ins: {known})")


def list_builtin_scenarios() -> list[tuple[str, str]]:
    """``(name, one-line description)`` of every built-in, the clutter pattern last."""
    out = []
    for name, path in sorted(_builtin_files().items()):
        try:
            desc = str(tomllib.loads(path.read_text(encoding="utf-8")).get("description", ""))
        except (OSError, tomllib.TOMLDecodeError):
            desc = "(unreadable)"
        out.append((name, desc))
    out.append(
        (
            CLUTTER_PATTERN,
            "seeded random clutter: e.g. clutter-20x10-s3 = 20 convex/concave obstacles, "
            "10 robots, seed 3; feasible starts and goals, arena sized for the robot count",
        )
    )
    return out


def parse_scenario(
    raw: Mapping[str, Any], source: str, default_name: str = "scenario", text: str | None = None
) -> Scenario:
    """Check a TOML-shaped mapping, validate it and return it in millimetres."""
    unscaled = _Parser(source).scenario(raw, default_name)
    _validate(unscaled, source, mm_per_unit=unscaled.scale)
    return dataclasses.replace(_apply_scale(unscaled), source=source, text=text)


def validate_scenario(scenario: Scenario) -> None:
    """Run the geometric checks on a scenario already in millimetres (raises on failure)."""
    _validate(dataclasses.replace(scenario, scale=1.0), scenario.source, mm_per_unit=1.0)


def scenario_to_toml(s: Scenario) -> str:
    """TOML text for ``s`` in millimetres (``scale`` = 1) that loads back to an equal scenario."""
    lines = [f"name = {json.dumps(s.name)}"]
    if s.description:
        lines.append(f"description = {json.dumps(s.description)}")
    if s.scale != 1.0:
        lines.append(f"# written in millimetres; the original file had scale = {s.scale!r}")
    lines += ["", "[arena]", f"width = {_num(s.width)}", f"height = {_num(s.height)}"]
    for o in s.obstacles:
        pts = ", ".join(f"[{_num(x)}, {_num(y)}]" for x, y in o.polygon)
        lines += ["", "[[obstacle]]", f"polygon = [{pts}]", f"height = {_num(o.height)}"]
    for r in s.robots:
        lines += ["", "[[robot]]", f"start = [{', '.join(_num(v) for v in r.start)}]"]
        if r.goal is not None:
            lines.append(f"goal = [{_num(r.goal[0])}, {_num(r.goal[1])}]")
    for light in s.lights:
        x, y = light.position
        lines += ["", "[[light]]", f"position = [{_num(x)}, {_num(y)}]"]
        lines.append(f"height = {_num(light.height)}")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- reading


def _builtin_files() -> dict[str, Any]:
    folder = resources.files("khsim") / "scenarios"
    return {
        p.name[: -len(".toml")]: p
        for p in folder.iterdir()
        if p.name.endswith(".toml") and p.is_file()
    }


def _load_file(path: Path, label: str) -> Scenario:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(label, "file", "no such file") from None
    except IsADirectoryError:
        raise ScenarioError(label, "file", "is a directory, not a TOML file") from None
    except UnicodeDecodeError as err:
        raise ScenarioError(label, "file", f"not UTF-8 text ({err.reason})") from None
    except OSError as err:
        raise ScenarioError(label, "file", err.strerror or str(err)) from None
    return _load_text(text, label, path.stem)


def _load_text(text: str, label: str, default_name: str) -> Scenario:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        msg = str(err)
        m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        where = f"line {m[1]}" if m else "end of file" if "end of document" in msg else "toml"
        reason = re.sub(r"\s*\(at (line \d+, column \d+|end of document)\)", "", msg)
        if m:
            reason += f" (column {m[2]})"
        raise ScenarioError(label, where, f"TOML syntax error: {reason}") from None
    return parse_scenario(raw, label, default_name, text=text)


def _num(v: float) -> str:
    f = float(v)
    return str(int(f)) if f.is_integer() and abs(f) < 1e15 else repr(f)


# --------------------------------------------------------------------------- parsing


class _Parser:
    """Type and key checks; builds a Scenario in the file's units (scale not applied),
    except heights, which are already in mm (so that a default height is not scaled)."""

    TOP = ("name", "description", "scale", "arena", "obstacle", "robot", "light")

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, fld: str, reason: str) -> ScenarioError:
        return ScenarioError(self.source, fld, reason)

    def keys(self, table: Any, where: str, allowed: tuple[str, ...], required=()) -> None:
        if not isinstance(table, Mapping):
            raise self.fail(where or "file", f"expected a table, got {_kind(table)}")
        for key in table:
            if key not in allowed:
                prefix = f"{where}." if where else ""
                raise self.fail(
                    f"{prefix}{key}", f"unknown key (allowed here: {', '.join(allowed)})"
                )
        for key in required:
            if key not in table:
                prefix = f"{where}." if where else ""
                raise self.fail(f"{prefix}{key}", "missing")

    def number(self, value: Any, fld: str, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise self.fail(fld, f"expected a number, got {_kind(value)}")
        v = float(value)
        if not math.isfinite(v):
            raise self.fail(fld, f"must be finite, got {v}")
        if positive and v <= 0:
            raise self.fail(fld, f"must be positive, got {_num(v)}")
        return v

    def string(self, value: Any, fld: str) -> str:
        if not isinstance(value, str):
            raise self.fail(fld, f"expected a string, got {_kind(value)}")
        return value

    def vector(self, value: Any, fld: str, sizes: tuple[int, ...]) -> tuple[float, ...]:
        if hasattr(value, "tolist"):
            value = value.tolist()
        want = " or ".join(str(n) for n in sizes)
        if not isinstance(value, list | tuple) or len(value) not in sizes:
            got = f"{len(value)} values" if isinstance(value, list | tuple) else _kind(value)
            raise self.fail(
                fld, f"expected [x, y{', heading_deg' * (3 in sizes)}] ({want} numbers), got {got}"
            )
        return tuple(self.number(v, f"{fld}[{i}]") for i, v in enumerate(value))

    def array_of_tables(self, raw: Mapping[str, Any], key: str) -> list[Any]:
        items = raw.get(key, [])
        if hasattr(items, "tolist"):
            items = items.tolist()
        if not isinstance(items, list | tuple):
            raise self.fail(key, f"expected an array of tables ([[{key}]]), got {_kind(items)}")
        return list(items)

    def scenario(self, raw: Any, default_name: str) -> Scenario:
        self.keys(raw, "", self.TOP, required=("arena",))
        name = self.string(raw.get("name", default_name), "name")
        description = self.string(raw.get("description", ""), "description")
        scale = self.number(raw.get("scale", 1.0), "scale", positive=True)
        self.keys(raw["arena"], "arena", ("width", "height"), required=("width", "height"))
        width = self.number(raw["arena"]["width"], "arena.width", positive=True)
        height = self.number(raw["arena"]["height"], "arena.height", positive=True)
        obstacles = tuple(
            self.obstacle(o, f"obstacle[{i}]", scale)
            for i, o in enumerate(self.array_of_tables(raw, "obstacle"))
        )
        robots = tuple(
            self.robot(r, f"robot[{i}]") for i, r in enumerate(self.array_of_tables(raw, "robot"))
        )
        lights = tuple(
            self.light(li, f"light[{i}]", scale)
            for i, li in enumerate(self.array_of_tables(raw, "light"))
        )
        return Scenario(
            name,
            width,
            height,
            obstacles,
            robots,
            lights,
            scale,
            self.source,
            description=description,
        )

    def obstacle(self, raw: Any, where: str, scale: float) -> Obstacle:
        self.keys(raw, where, ("polygon", "height"), required=("polygon",))
        fld = f"{where}.polygon"
        verts = raw["polygon"]
        if hasattr(verts, "tolist"):
            verts = verts.tolist()
        if not isinstance(verts, list | tuple):
            raise self.fail(fld, f"expected an array of [x, y] vertices, got {_kind(verts)}")
        pts = [self.vector(v, f"{fld}[{i}]", (2,)) for i, v in enumerate(verts)]
        if len(pts) > 1 and pts[0] == pts[-1]:
            pts = pts[:-1]  # a closed ring: drop the repeated first vertex
        if len(pts) < 3:
            raise self.fail(fld, f"needs at least 3 distinct vertices, got {len(pts)}")
        ring = np.asarray(pts, dtype=float)
        if _collinear(ring):
            raise self.fail(fld, "zero area (all vertices on one line)")
        bad = geometry.self_intersection(ring)
        if bad is not None:
            raise self.fail(fld, f"self-intersecting at ({bad[0]:.1f}, {bad[1]:.1f})")
        ring = geometry.ccw(ring)
        polygon = tuple((float(x), float(y)) for x, y in ring)
        return Obstacle(polygon, self.height(raw, where, scale, DEFAULT_OBSTACLE_HEIGHT_MM))

    def robot(self, raw: Any, where: str) -> RobotSpec:
        self.keys(raw, where, ("start", "goal"), required=("start",))
        start = self.vector(raw["start"], f"{where}.start", (2, 3))
        if len(start) == 2:
            start = (*start, 0.0)
        goal = raw.get("goal")
        goal = None if goal is None else self.vector(goal, f"{where}.goal", (2,))
        return RobotSpec(start, goal)

    def light(self, raw: Any, where: str, scale: float) -> Light:
        self.keys(raw, where, ("position", "height"), required=("position",))
        pos = self.vector(raw["position"], f"{where}.position", (2,))
        return Light(pos, self.height(raw, where, scale, DEFAULT_LIGHT_HEIGHT_MM))

    def height(self, raw: Mapping[str, Any], where: str, scale: float, default: float) -> float:
        """A height in mm: the file's value times ``scale``, or the default (not scaled)."""
        if "height" not in raw:
            return default
        return self.number(raw["height"], f"{where}.height", positive=True) * scale


def _collinear(ring: np.ndarray) -> bool:
    centred = ring - ring.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    return bool(sv[-1] <= 1e-9 * max(float(sv[0]), 1e-300))


def _kind(value: Any) -> str:
    if isinstance(value, Mapping):
        return "a table"
    if isinstance(value, list | tuple):
        return "an array"
    if isinstance(value, bool):
        return f"a boolean ({str(value).lower()})"
    if isinstance(value, str):
        return f"a string ({json.dumps(value)})"
    return type(value).__name__


def _apply_scale(s: Scenario) -> Scenario:
    k = s.scale
    if k == 1.0:
        return s

    def pt(p):
        return tuple(float(v) * k for v in p)

    return dataclasses.replace(
        s,
        width=s.width * k,
        height=s.height * k,
        obstacles=tuple(Obstacle(tuple(pt(p) for p in o.polygon), o.height) for o in s.obstacles),
        robots=tuple(
            RobotSpec(
                (r.start[0] * k, r.start[1] * k, r.start[2]), None if r.goal is None else pt(r.goal)
            )
            for r in s.robots
        ),
        lights=tuple(Light(pt(li.position), li.height) for li in s.lights),
    )


# --------------------------------------------------------------------------- geometry checks


def _validate(s: Scenario, source: str, mm_per_unit: float) -> None:
    """Geometric checks on a scenario in file units; the robot radius is converted."""
    radius = BODY_RADIUS_MM / mm_per_unit
    _check_obstacles_in_arena(s, source)
    polygons = [np.asarray(o.polygon) for o in s.obstacles]
    _check_starts(s, source, polygons, radius, mm_per_unit)
    _check_goals(s, source, polygons, radius, mm_per_unit)
    for i, light in enumerate(s.lights):
        x, y = light.position
        if not (0 <= x <= s.width and 0 <= y <= s.height):
            raise ScenarioError(
                source, f"light[{i}].position", f"({x:g}, {y:g}) is outside the arena{_arena(s)}"
            )


def _arena(s: Scenario) -> str:
    return f" (0..{s.width:g} x 0..{s.height:g})"


def _check_obstacles_in_arena(s: Scenario, source: str) -> None:
    for i, o in enumerate(s.obstacles):
        p = np.asarray(o.polygon)
        out = (p[:, 0] < 0) | (p[:, 0] > s.width) | (p[:, 1] < 0) | (p[:, 1] > s.height)
        if out.any():
            x, y = p[np.flatnonzero(out)[0]]
            raise ScenarioError(
                source,
                f"obstacle[{i}].polygon",
                f"vertex ({x:g}, {y:g}) is outside the arena{_arena(s)}",
            )


def _wall_distance(xy: np.ndarray, s: Scenario) -> np.ndarray:
    return np.minimum.reduce([xy[:, 0], s.width - xy[:, 0], xy[:, 1], s.height - xy[:, 1]])


def _nearest_obstacle(point: np.ndarray, polygons: list[np.ndarray]) -> tuple[int, float]:
    d = [float(geometry.distance_to_polygons(point[None], [p])[0]) for p in polygons]
    k = int(np.argmin(d))
    return k, d[k]


def _check_starts(s, source, polygons, radius, mm) -> None:
    if not s.robots:
        return
    xy = np.array([r.start[:2] for r in s.robots], dtype=float)
    bad: dict[int, str] = {}
    d_wall = _wall_distance(xy, s)
    for i in np.flatnonzero(d_wall <= radius)[:1]:
        where = (
            "outside the arena"
            if d_wall[i] < 0
            else (
                f"touches the wall (centre {d_wall[i] * mm:.1f} mm from it, robot radius "
                f"{BODY_RADIUS_MM:g} mm)"
            )
        )
        bad[int(i)] = where
    if polygons:
        d_obs = geometry.distance_to_polygons(xy, polygons)
        for i in np.flatnonzero(d_obs <= radius)[:1]:
            k, d = _nearest_obstacle(xy[i], polygons)
            bad.setdefault(
                int(i),
                f"inside obstacle[{k}]"
                if d <= 0
                else (
                    f"overlaps obstacle[{k}] (centre {d * mm:.1f} mm from it, robot radius "
                    f"{BODY_RADIUS_MM:g} mm)"
                ),
            )
    if len(xy) > 1:
        from scipy.spatial import cKDTree

        pairs = cKDTree(xy).query_pairs(2 * radius, output_type="ndarray")
        if len(pairs):
            pairs = np.sort(pairs, axis=1)
            a, b = pairs[np.lexsort((pairs[:, 0], pairs[:, 1]))[0]]
            gap = float(np.hypot(*(xy[a] - xy[b]))) * mm
            bad.setdefault(
                int(b),
                f"overlaps robot[{a}] (centres {gap:.1f} mm apart, "
                f"need more than {2 * BODY_RADIUS_MM:g} mm)",
            )
    if bad:
        i = min(bad)
        raise ScenarioError(source, f"robot[{i}].start", bad[i])


def _check_goals(s, source, polygons, radius, mm) -> None:
    idx = [i for i, r in enumerate(s.robots) if r.goal is not None]
    if not idx:
        return
    goals = np.array([s.robots[i].goal for i in idx], dtype=float)
    d_wall = _wall_distance(goals, s)
    d_obs = (
        geometry.distance_to_polygons(goals, polygons) if polygons else np.full(len(goals), np.inf)
    )
    bad = np.flatnonzero((d_wall <= radius) | (d_obs <= radius))
    for n in bad[:1]:
        i = idx[n]
        fld = f"robot[{i}].goal"
        if d_wall[n] < 0:
            raise ScenarioError(source, fld, f"{_pair(goals[n])} is outside the arena{_arena(s)}")
        if d_obs[n] <= 0:
            k, _ = _nearest_obstacle(goals[n], polygons)
            raise ScenarioError(source, fld, f"{_pair(goals[n])} is inside obstacle[{k}]")
        if d_wall[n] <= radius:
            raise ScenarioError(
                source,
                fld,
                f"unreachable for a robot of radius "
                f"{BODY_RADIUS_MM:g} mm: {d_wall[n] * mm:.1f} mm from the wall",
            )
        if d_obs[n] <= radius:
            k, d = _nearest_obstacle(goals[n], polygons)
            raise ScenarioError(
                source,
                fld,
                f"unreachable for a robot of radius "
                f"{BODY_RADIUS_MM:g} mm: {d * mm:.1f} mm from obstacle[{k}]",
            )
    comps = geometry.free_space_components(s.width, s.height, polygons, radius)
    starts = np.array([s.robots[i].start[:2] for i in idx], dtype=float)
    c_start = geometry.component_index(comps, starts)
    c_goal = geometry.component_index(comps, goals)
    for n in np.flatnonzero((c_start != c_goal) | (c_goal < 0)):
        i = idx[n]
        raise ScenarioError(
            source,
            f"robot[{i}].goal",
            f"unreachable from robot[{i}].start for a robot of radius "
            f"{BODY_RADIUS_MM:g} mm (obstacles and walls close every way)",
        )


def _pair(p) -> str:
    return f"({p[0]:g}, {p[1]:g})"
