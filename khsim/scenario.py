"""Scenarios: the table, its obstacles, robots, goals and lights.

All coordinates are millimetres after loading (the file's optional ``scale`` has been
applied), origin at the table's lower-left corner, x right, y up. Headings in files are
degrees counter-clockwise from +x; in these dataclasses ``heading_deg`` keeps degrees.
"""

from __future__ import annotations

from dataclasses import dataclass, field

Point = tuple[float, float]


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
