"""Which IR rays can hit anything at all this sensing tick (so only those are cast).

Two conservative tests, both giving bit-identical readings (a skipped ray would report
"no hit" anyway):

* per robot (:class:`NearbyFilter`): every IR ray lies within ``reach`` of its robot's
  centre (rim + ray length). A robot whose centre is farther than ``reach`` from every
  wall and obstacle, and farther than ``reach + body radius`` from every other robot,
  cannot hit anything;
* per ray (:class:`RayFilter`), for the robots left: every point of a ray lies within
  half its length of its midpoint, so a ray whose midpoint is farther than that from every
  wall and obstacle, and farther than that plus a body radius from every other robot,
  misses. On a 6-robot clutter map this leaves 38 % of the rays instead of 85 %.

A margin is added to each distance, and static geometry is rasterised once into boolean
grids of the cells lying wholly within reach of an obstacle.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from khsim.body import BODY_RADIUS_MM
from khsim.scenario import Scenario

CELL_MM = 10.0
MARGIN_MM = 2.0
BRUTE_FORCE_MAX = 256  # robots; above this, neighbours come from a k-d tree
BRUTE_FORCE_PAIRS = 4096  # (ray, robot) pairs; above this, the per-ray test uses a k-d tree
BUFFER_MAX_VERTICES = 64  # obstacles with more vertices: exact distances, not a buffer


class NearbyFilter:
    """``near(poses) -> (n,) bool``: robots with something within ray reach."""

    def __init__(self, scenario: Scenario, reach_mm: float) -> None:
        self.reach = reach_mm + MARGIN_MM
        self.robot_reach = self.reach + BODY_RADIUS_MM
        self.width, self.height = scenario.width, scenario.height
        self._grid = self._rasterise(scenario)

    def _rasterise(self, scenario: Scenario) -> NDArray[np.bool_] | None:
        return obstacle_grid(scenario, self.reach)

    def near(self, poses: NDArray) -> NDArray[np.bool_]:
        near = near_static(poses[:, :2], self.reach, self.width, self.height, self._grid)
        if len(poses) > 1:
            near |= self._near_robots(poses[:, :2])
        return near

    def _near_robots(self, xy: NDArray) -> NDArray[np.bool_]:
        n = len(xy)
        out = np.zeros(n, dtype=bool)
        if n <= BRUTE_FORCE_MAX:
            d2 = ((xy[:, None, :] - xy[None, :, :]) ** 2).sum(-1)
            np.fill_diagonal(d2, np.inf)
            return (d2 < self.robot_reach**2).any(axis=1)
        from scipy.spatial import cKDTree

        pairs = cKDTree(xy).query_pairs(self.robot_reach, output_type="ndarray")
        out[pairs.ravel()] = True
        return out


class RayFilter:
    """``needed(mid, owner, robots) -> (m,) bool``: rays that may hit something, from
    their midpoints ``(m, 2)``, the index of the robot casting each, and every robot's
    centre ``(n, 2)``. ``half_mm`` is half a ray's length."""

    def __init__(self, scenario: Scenario, half_mm: float) -> None:
        self.reach = half_mm + MARGIN_MM
        self.robot_reach = self.reach + BODY_RADIUS_MM
        self.width, self.height = scenario.width, scenario.height
        self._grid = obstacle_grid(scenario, self.reach)

    def needed(self, mid: NDArray, owner: NDArray, robots: NDArray) -> NDArray[np.bool_]:
        need = near_static(mid, self.reach, self.width, self.height, self._grid)
        if len(robots) > 1:
            need |= self._near_other_robot(mid, owner, robots)
        return need

    def _near_other_robot(self, mid: NDArray, owner: NDArray, robots: NDArray) -> NDArray:
        if len(mid) * len(robots) <= BRUTE_FORCE_PAIRS:
            d2 = ((mid[:, None, :] - robots[None, :, :]) ** 2).sum(-1)
            d2[np.arange(len(mid)), owner] = np.inf
            return d2.min(axis=1) < self.robot_reach**2
        from scipy.spatial import cKDTree

        # The two nearest centres: one of them may be the ray's own robot.
        dist, idx = cKDTree(robots).query(mid, k=2, distance_upper_bound=self.robot_reach)
        first = np.where(idx[:, 0] == owner, dist[:, 1], dist[:, 0])
        return first < self.robot_reach


def obstacle_grid(scenario: Scenario, reach: float) -> NDArray[np.bool_] | None:
    """Cells whose whole square lies within ``reach`` of an obstacle (conservative):
    ``grid[ix, iy]`` for the cell ``[ix, ix + 1) × [iy, iy + 1)`` in ``CELL_MM`` units."""
    if not scenario.obstacles:
        return None
    import shapely
    from shapely.geometry import Polygon

    grow = reach + CELL_MM * np.sqrt(0.5)  # cell centre -> any point in the cell
    nx = int(np.ceil(scenario.width / CELL_MM)) + 1
    ny = int(np.ceil(scenario.height / CELL_MM)) + 1
    xs = (np.arange(nx) + 0.5) * CELL_MM
    ys = (np.arange(ny) + 0.5) * CELL_MM
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    grid = np.zeros((nx, ny), dtype=bool)
    small = [o.polygon for o in scenario.obstacles if len(o.polygon) <= BUFFER_MAX_VERTICES]
    if small:
        zone = shapely.union_all([Polygon(p).buffer(grow, quad_segs=8) for p in small])
        shapely.prepare(zone)
        grid |= shapely.contains_xy(zone, gx.ravel(), gy.ravel()).reshape(nx, ny)
    for o in scenario.obstacles:
        if len(o.polygon) > BUFFER_MAX_VERTICES:
            grid |= _within(o.polygon, grow, gx, gy)
    return grid


def _within(polygon, grow: float, gx: NDArray, gy: NDArray) -> NDArray[np.bool_]:
    """Grid points within ``grow`` of a polygon of many vertices, by exact distances in
    its bounding box (buffering thousands of concave vertices takes seconds)."""
    import shapely

    poly = shapely.polygons(polygon)
    shapely.prepare(poly)
    x0, y0, x1, y1 = shapely.bounds(poly)
    box = (gx >= x0 - grow) & (gx <= x1 + grow) & (gy >= y0 - grow) & (gy <= y1 + grow)
    out = np.zeros(gx.shape, dtype=bool)
    out[box] = shapely.dwithin(poly, shapely.points(gx[box], gy[box]), grow)
    return out


def near_static(
    xy: NDArray, reach: float, width: float, height: float, grid: NDArray[np.bool_] | None
) -> NDArray[np.bool_]:
    """Points ``(m, 2)`` within ``reach`` of a wall or (by ``grid``) of an obstacle.
    A point off the grid (a ray end beyond the table) counts as near."""
    x, y = xy[:, 0], xy[:, 1]
    near = (x < reach) | (y < reach) | (x > width - reach) | (y > height - reach)
    if grid is not None:
        nx, ny = grid.shape
        ix = np.floor(x * (1.0 / CELL_MM)).astype(np.intp)
        iy = np.floor(y * (1.0 / CELL_MM)).astype(np.intp)
        inside = (ix >= 0) & (iy >= 0) & (ix < nx) & (iy < ny)
        near |= ~inside
        near[inside] |= grid[ix[inside], iy[inside]]
    return near
