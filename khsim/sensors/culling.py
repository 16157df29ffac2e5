"""Which robots can see anything at all this sensing tick (so only their rays are cast).

Every IR ray lies within ``reach`` of its robot's centre (rim + ray length). A robot
whose centre is farther than ``reach`` from every wall and obstacle, and farther than
``reach + body radius`` from every other robot, cannot hit anything: its rays would all
report "no hit", so skipping them gives bit-identical readings. The test is conservative
(a margin is added), and static geometry is rasterised once into a boolean grid.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from khsim.body import BODY_RADIUS_MM
from khsim.scenario import Scenario

CELL_MM = 10.0
MARGIN_MM = 2.0
BRUTE_FORCE_MAX = 256  # robots; above this, neighbours come from a k-d tree


class NearbyFilter:
    """``near(poses) -> (n,) bool``: robots with something within ray reach."""

    def __init__(self, scenario: Scenario, reach_mm: float) -> None:
        self.reach = reach_mm + MARGIN_MM
        self.robot_reach = self.reach + BODY_RADIUS_MM
        self.width, self.height = scenario.width, scenario.height
        self._grid = self._rasterise(scenario)

    def _rasterise(self, scenario: Scenario) -> NDArray[np.bool_] | None:
        """Cells whose whole square lies within ``reach`` of an obstacle (conservative)."""
        if not scenario.obstacles:
            return None
        import shapely
        from shapely.geometry import Polygon

        grow = self.reach + CELL_MM * np.sqrt(0.5)  # cell centre -> any point in the cell
        zone = shapely.union_all(
            [Polygon(o.polygon).buffer(grow, quad_segs=8) for o in scenario.obstacles]
        )
        nx = int(np.ceil(scenario.width / CELL_MM)) + 1
        ny = int(np.ceil(scenario.height / CELL_MM)) + 1
        xs = (np.arange(nx) + 0.5) * CELL_MM
        ys = (np.arange(ny) + 0.5) * CELL_MM
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        shapely.prepare(zone)
        return shapely.contains_xy(zone, gx.ravel(), gy.ravel()).reshape(nx, ny)

    def near(self, poses: NDArray) -> NDArray[np.bool_]:
        x, y = poses[:, 0], poses[:, 1]
        r = self.reach
        near = (x < r) | (y < r) | (x > self.width - r) | (y > self.height - r)
        if self._grid is not None:
            nx, ny = self._grid.shape
            ix = (x * (1.0 / CELL_MM)).astype(np.intp)
            iy = (y * (1.0 / CELL_MM)).astype(np.intp)
            inside = (ix >= 0) & (iy >= 0) & (ix < nx) & (iy < ny)  # robots are always inside
            near[inside] |= self._grid[ix[inside], iy[inside]]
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
