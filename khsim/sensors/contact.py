"""IR rays that start inside something: a sensor touching a wall, an obstacle or a robot.

A ray starts ``RAY_START_MM`` outside its sensor, so a sensor closer than that to a
surface, or pressed into it as far as the contact solver lets bodies overlap, starts its
rays inside the other body. Bullet's ray test reports no hit for a ray that starts inside
a box or deeper than its 0.1 mm collision margin inside a hull (inside the margin it
reports a hit at fraction 0). :class:`StartInside` finds those rays, and the sensor gives
them a hit at their start (fraction 0): a sensor at contact reads contact, not nothing.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from khsim.body import BODY_RADIUS_MM
from khsim.scenario import Scenario
from khsim.sensors.culling import BRUTE_FORCE_PAIRS, CELL_MM, obstacle_grid

# Bullet's collision margin around an obstacle hull (0.001 world units of 1 dm): its ray
# test surface lies this far outside the polygon (measured: a ray along +x toward a face
# at x = 400 mm hits at 399.9 mm).
HULL_MARGIN_MM = 0.1


class StartInside:
    """``mask(start, owner, robots) -> (m,) bool``: rays whose start point ``(m, 2)`` lies
    beyond a wall, inside an obstacle (grown by its collision margin) or inside another
    robot's body (``owner``: the robot casting each ray; ``robots``: every centre ``(n, 2)``).
    """

    def __init__(self, scenario: Scenario) -> None:
        self.width, self.height = scenario.width, scenario.height
        self._grid = obstacle_grid(scenario, HULL_MARGIN_MM)
        self._zone = None
        if scenario.obstacles:
            import shapely
            from shapely.geometry import Polygon

            grow = HULL_MARGIN_MM
            polys = [Polygon(o.polygon).buffer(grow, quad_segs=8) for o in scenario.obstacles]
            self._zone = shapely.union_all(polys)
            shapely.prepare(self._zone)

    def mask(self, start: NDArray, owner: NDArray, robots: NDArray) -> NDArray[np.bool_]:
        x, y = start[:, 0], start[:, 1]
        inside = (x < 0.0) | (y < 0.0) | (x > self.width) | (y > self.height)
        if self._zone is not None:
            inside |= self._in_obstacle(start)
        if len(robots) > 1:
            inside |= self._in_other_robot(start, owner, robots)
        return inside

    def _in_obstacle(self, start: NDArray) -> NDArray[np.bool_]:
        import shapely

        nx, ny = self._grid.shape
        ix = np.floor(start[:, 0] * (1.0 / CELL_MM)).astype(np.intp)
        iy = np.floor(start[:, 1] * (1.0 / CELL_MM)).astype(np.intp)
        ok = (ix >= 0) & (iy >= 0) & (ix < nx) & (iy < ny)
        cand = np.flatnonzero(ok)
        cand = cand[self._grid[ix[cand], iy[cand]]]
        out = np.zeros(len(start), dtype=bool)
        if len(cand):
            out[cand] = shapely.contains_xy(self._zone, start[cand, 0], start[cand, 1])
        return out

    @staticmethod
    def _in_other_robot(start: NDArray, owner: NDArray, robots: NDArray) -> NDArray[np.bool_]:
        if len(start) * len(robots) <= BRUTE_FORCE_PAIRS:
            d2 = ((start[:, None, :] - robots[None, :, :]) ** 2).sum(-1)
            d2[np.arange(len(start)), owner] = np.inf
            return d2.min(axis=1) < BODY_RADIUS_MM**2
        from scipy.spatial import cKDTree

        # The two nearest centres: one of them may be the ray's own robot.
        dist, idx = cKDTree(robots).query(start, k=2, distance_upper_bound=BODY_RADIUS_MM)
        return np.where(idx[:, 0] == owner, dist[:, 1], dist[:, 0]) < BODY_RADIUS_MM
