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
        self._zone = None
        if scenario.obstacles:
            import shapely
            from shapely.geometry import Polygon

            grow = HULL_MARGIN_MM
            polys = [Polygon(o.polygon).buffer(grow, quad_segs=8) for o in scenario.obstacles]
            self._zone = shapely.union_all(polys)
            shapely.prepare(self._zone)

    def mask(
        self,
        start: NDArray,
        owner: NDArray,
        robots: NDArray,
        static: bool = True,
        obstacles: bool = True,
        pairs: tuple[NDArray, NDArray] | None = None,
    ) -> NDArray[np.bool_]:
        """``static``/``obstacles``: whether to test the walls and obstacles / the obstacles;
        ``pairs``: the ordered pairs ``(i, j)`` of robots whose ray starts (robot ``i``'s) may
        lie inside robot ``j`` (default: every pair). A caller that knows no start can be
        inside something skips that work."""
        inside = np.zeros(len(start), dtype=bool)
        if static:
            x, y = start[:, 0], start[:, 1]
            inside |= (np.minimum(x, y) < 0.0) | (x > self.width) | (y > self.height)
            if obstacles and self._zone is not None:
                inside |= self.in_obstacle(start)
        if pairs is None:
            every = np.nonzero(~np.eye(len(robots), dtype=bool))
            pairs = (every[0], every[1])
        if len(pairs[0]):
            inside |= self._in_other_robot(start, owner, robots, *pairs)
        return inside

    def in_obstacle(self, start: NDArray) -> NDArray[np.bool_]:
        """Starts ``(m, 2)`` inside an obstacle (grown by its collision margin)."""
        if self._zone is None:
            return np.zeros(len(start), dtype=bool)
        import shapely

        return shapely.contains_xy(self._zone, start[:, 0], start[:, 1])

    @staticmethod
    def _in_other_robot(
        start: NDArray, owner: NDArray, robots: NDArray, pi: NDArray, pj: NDArray
    ) -> NDArray[np.bool_]:
        """Starts of robot ``pi``'s rays within a body radius of robot ``pj``'s centre
        (``dx * dx + dy * dy < R * R``, the plain model's arithmetic)."""
        order = np.argsort(owner, kind="stable")
        sorted_owner = owner[order]
        lo = np.searchsorted(sorted_owner, pi, "left")
        count = np.searchsorted(sorted_owner, pi, "right") - lo
        total = int(count.sum())
        out = np.zeros(len(start), dtype=bool)
        if not total:
            return out
        pair = np.repeat(np.arange(len(pi)), count)
        first = np.cumsum(count) - count
        ray = order[np.repeat(lo, count) + np.arange(total) - np.repeat(first, count)]
        other = pj[pair]
        dx = start[ray, 0] - robots[other, 0]
        dy = start[ray, 1] - robots[other, 1]
        out[ray[dx * dx + dy * dy < BODY_RADIUS_MM**2]] = True
        return out
