"""Seeded random clutter: convex and concave obstacles, robots with feasible starts and goals.

Used by the paper's Table 8 experiments (10-30 obstacles x 5-25 robots) and by the
simulator benchmark (up to 1000 robots). Every draw comes from one
``numpy.random.default_rng(seed)``, so a seed gives the same scenario in any process.

How feasibility is guaranteed:

* obstacles are placed so their bounding circles keep a gap of at least one robot
  diameter (plus a margin) between each other and to the walls, so robots can pass
  between any two obstacles;
* starts and goals are drawn only inside the largest connected piece of the free space
  for a robot inflated by a small margin (concave pockets that a robot cannot enter are
  never used), starts pairwise apart, goals pairwise apart;
* the finished scenario goes through the same validator as a file
  (:func:`khsim.sim.scenario.validate.validate_scenario`).
"""

from __future__ import annotations

import math

import numpy as np
import shapely

from khsim.base import geometry
from khsim.base.body import BODY_RADIUS_MM
from khsim.base.errors import ScenarioError
from khsim.sim.scenario.model import Obstacle, RobotSpec, Scenario
from khsim.sim.scenario.validate import validate_scenario
from khsim.sim.scenario.write import scenario_to_toml

MARGIN_MM = 5.0  # extra clearance around starts and goals
PASSAGE_MM = 2 * BODY_RADIUS_MM + 10.0  # minimum gap between obstacles and to the walls
OBSTACLE_RADIUS_MM = (70.0, 180.0)  # bounding-circle radius range of an obstacle
ROBOT_AREA_MM2 = 60_000.0  # table area allowed per robot when auto-sizing
MIN_SIDE_MM = 800.0
OBSTACLE_HEIGHT_MM = 50.0


def clutter_name(n_obstacles: int, n_robots: int, seed: int) -> str:
    """The built-in name that :func:`khsim.sim.scenario.load_scenario` maps to these arguments."""
    return f"clutter-{n_obstacles}x{n_robots}-s{seed}"


def auto_arena(n_obstacles: int, n_robots: int) -> float:
    """Side (mm) of the square table used when no size is given."""
    r_mean = sum(OBSTACLE_RADIUS_MM) / 2
    per_obstacle = 1.6 * math.pi * (r_mean + PASSAGE_MM) ** 2
    area = n_obstacles * per_obstacle + n_robots * ROBOT_AREA_MM2
    return round(max(MIN_SIDE_MM, math.sqrt(area)), -1)


def random_clutter(
    n_obstacles: int,
    n_robots: int,
    seed: int,
    width: float | None = None,
    height: float | None = None,
) -> Scenario:
    """A feasible random scenario: ``n_obstacles`` polygons and ``n_robots`` robots with goals.

    The table is square and sized for the counts (:func:`auto_arena`) unless ``width``
    and/or ``height`` are given (one given: the other is the same). Raises
    :class:`ScenarioError` if the obstacles or robots cannot be fitted into the table.
    """
    if n_obstacles < 0 or n_robots < 0:
        raise ValueError("counts must be non-negative")
    name = clutter_name(n_obstacles, n_robots, seed)
    sized = width is not None or height is not None
    side = auto_arena(n_obstacles, n_robots)
    w = float(width if width is not None else height if height is not None else side)
    h = float(height if height is not None else w)
    source = f"clutter:{name}:{w:g}x{h:g}" if sized else f"builtin:{name}"
    rng = np.random.default_rng(seed)
    polygons = _place_obstacles(rng, n_obstacles, w, h, source)
    starts, goals = _place_robots(rng, n_robots, w, h, polygons, source)
    headings = np.round(rng.uniform(0.0, 360.0, n_robots), 1)
    scenario = Scenario(
        name=name,
        width=w,
        height=h,
        obstacles=tuple(
            Obstacle(tuple((float(x), float(y)) for x, y in p), OBSTACLE_HEIGHT_MM)
            for p in polygons
        ),
        robots=tuple(
            RobotSpec((float(s[0]), float(s[1]), float(a)), (float(g[0]), float(g[1])))
            for s, g, a in zip(starts, goals, headings, strict=True)
        ),
        source=source,
        description=f"random clutter: {n_obstacles} obstacles, {n_robots} robots, seed {seed}",
    )
    validate_scenario(scenario)
    return _with_text(scenario)


def _with_text(s: Scenario) -> Scenario:
    from dataclasses import replace

    return replace(s, text=scenario_to_toml(s))


def random_polygon(rng: np.random.Generator, radius: float) -> np.ndarray:
    """A random simple polygon within ``radius`` of the origin, CCW: convex, star or L."""
    kind = rng.integers(3)
    if kind == 0:  # convex: jittered points on the circle
        n = int(rng.integers(3, 9))
        ang = (np.arange(n) + rng.uniform(-0.3, 0.3, n)) * (2 * np.pi / n)
        pts = radius * np.column_stack([np.cos(ang), np.sin(ang)])
    elif kind == 1:  # concave star: alternating outer and inner radii, sorted angles
        n = 2 * int(rng.integers(3, 6))
        ang = (np.arange(n) + rng.uniform(-0.2, 0.2, n)) * (2 * np.pi / n)
        r = np.where(np.arange(n) % 2 == 0, radius, radius * rng.uniform(0.35, 0.65, n))
        pts = np.column_stack([r * np.cos(ang), r * np.sin(ang)])
    else:  # L shape with arm thickness t
        a, b = rng.uniform(0.7, 1.0, 2)
        t = rng.uniform(0.3, 0.5) * min(a, b)
        pts = np.array([[0, 0], [a, 0], [a, t], [t, t], [t, b], [0, b]]) - [a / 2, b / 2]
        pts *= radius / np.hypot(pts[:, 0], pts[:, 1]).max()
    rot = rng.uniform(0, 2 * np.pi)
    c, s = math.cos(rot), math.sin(rot)
    pts = pts @ np.array([[c, s], [-s, c]])
    return geometry.ccw(pts)


def _place_obstacles(rng, n: int, w: float, h: float, source: str) -> list[np.ndarray]:
    centres = np.zeros((0, 2))
    radii = np.zeros(0)
    polygons: list[np.ndarray] = []
    lo, hi = OBSTACLE_RADIUS_MM
    for k in range(n):
        for attempt in range(400):
            r = rng.uniform(lo, hi) * 0.85 ** (attempt // 80)
            margin = r + PASSAGE_MM
            if w <= 2 * margin or h <= 2 * margin:
                continue
            c = rng.uniform([margin, margin], [w - margin, h - margin])
            if len(centres) and np.any(np.hypot(*(centres - c).T) < radii + r + PASSAGE_MM):
                continue
            break
        else:
            raise ScenarioError(source, "arena", f"too small to place obstacle {k + 1} of {n}")
        poly = np.round(random_polygon(rng, r) + c, 1)
        centres = np.vstack([centres, c])
        radii = np.append(radii, r)
        polygons.append(geometry.ccw(poly))
    return polygons


def _place_robots(rng, n: int, w: float, h: float, polygons, source: str):
    if n == 0:
        return np.zeros((0, 2)), np.zeros((0, 2))
    clearance = BODY_RADIUS_MM + MARGIN_MM
    comps = geometry.free_space_components(w, h, polygons, clearance)
    if not comps:
        raise ScenarioError(source, "arena", "no free space for a robot")
    main = comps[0]
    shapely.prepare(main)
    starts = _sample_apart(rng, n, main, 2 * BODY_RADIUS_MM + MARGIN_MM, source, "starts")
    goals = _sample_apart(rng, n, main, 2 * BODY_RADIUS_MM + MARGIN_MM, source, "goals")
    return starts, goals


def _sample_apart(rng, n: int, region, sep: float, source: str, what: str) -> np.ndarray:
    """``n`` points in ``region``, pairwise more than ``sep`` apart, rounded to 0.1 mm.

    Batched rejection sampling: each batch is filtered by region membership (shapely,
    vectorised), by distance to the points already taken (KD-tree) and within itself
    (every conflicting pair drops its later point).
    """
    from scipy.spatial import cKDTree  # 0.7 s to import: only when points are drawn

    x0, y0, x1, y1 = region.bounds
    taken = np.zeros((0, 2))
    for _ in range(60):
        need = n - len(taken)
        if need <= 0:
            break
        cand = np.round(rng.uniform([x0, y0], [x1, y1], size=(max(64, 3 * need), 2)), 1)
        cand = cand[shapely.contains_xy(region, cand[:, 0], cand[:, 1])]
        if len(taken) and len(cand):
            d, _ = cKDTree(taken).query(cand, distance_upper_bound=sep * 1.0001)
            cand = cand[np.isinf(d)]
        if len(cand) > 1:
            pairs = cKDTree(cand).query_pairs(sep * 1.0001, output_type="ndarray")
            if len(pairs):
                cand = np.delete(cand, np.unique(pairs.max(axis=1)), axis=0)
        taken = np.vstack([taken, cand[:need]])
    if len(taken) < n:
        raise ScenarioError(source, "arena", f"too small to fit {n} robot {what}")
    return taken
