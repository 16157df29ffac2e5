"""Which IR rays can hit anything at all this sensing tick (so only those are cast).

Every test is conservative, so the readings are bit-identical to casting every ray (a
skipped ray would report "no hit" anyway; tested against the plain model in
``tests/test_world_fast_paths.py``):

* per robot (:class:`NearbyFilter`): every IR ray lies within ``ROBOT_REACH_MM`` of its
  robot's centre. A robot whose centre is farther than that (+ margin) from every wall and
  obstacle, and farther than that plus a body radius from every other robot, casts
  nothing. The filter also says which robots are near static geometry, which pairs of
  robots are near each other, and which robots may touch something (a ray may then start
  inside it, see ``contact``);
* per ray (:class:`RayFilter`), for the robots left: a ray is cast if one of ``SAMPLES``
  points spread along it lies within ``L / (2 SAMPLES)`` (+ margin) of a wall or an
  obstacle (each point covers that much of the ray either side), or if the ray passes
  within a body radius (+ margin) of a nearby robot's centre (the exact distance from the
  segment; Bullet's capsule hits lie within 0.06 mm of the body radius, measured).

Static geometry (the outside of the table and the obstacles) is rasterised once per reach
into boolean grids of ``CELL_MM`` cells (see :class:`StaticField`) that may hold a point within that reach. The
grids extend ``PAD_MM`` beyond the table (all of it near the walls), which holds every ray
of a robot whose centre is on the table; a robot placed off the table makes its tick take
the clipped lookup instead.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from khsim.body import BODY_RADIUS_MM
from khsim.calibration import RAY_START_MM, REACH_MM
from khsim.scenario import Scenario

CELL_MM = 5.0
MAX_CELLS = 4_000_000  # grid cells; larger tables get larger cells
MARGIN_MM = 2.0
SAMPLES = 8  # points per ray for the static test
BRUTE_FORCE_MAX = 256  # robots; above this, neighbours come from a k-d tree
ROBOT_REACH_MM = BODY_RADIUS_MM + REACH_MM  # every ray point lies this close to its robot
TOUCH_MM = BODY_RADIUS_MM + RAY_START_MM + 0.1  # ray starts (+ hull margin) lie this close
PAD_MM = 200.0  # the grids reach this far beyond the table


class StaticField:
    """Rasterised static geometry: which points may lie within a reach of a wall (the
    outside of the table) or an obstacle. Grids are flat, cell ``ix * ny + iy`` covering
    ``[ix C - PAD, (ix + 1) C - PAD) x ...`` for a cell size ``C`` of ``CELL_MM`` (larger on
    tables so big that the grid would pass ``MAX_CELLS``); :meth:`cells` maps points to cells.

    Obstacles: cells whose centre lies within half a cell diagonal of a polygon are marked,
    and a Euclidean distance transform gives every cell centre's distance to the nearest
    marked centre; a point within ``r`` of an obstacle lies in a cell whose centre is within
    ``r`` + one diagonal of a marked centre, so ``distance <= r + diagonal`` is conservative.
    """

    def __init__(self, scenario: Scenario) -> None:
        self.width, self.height = scenario.width, scenario.height
        self.obstacles = tuple(o.polygon for o in scenario.obstacles)
        area = (self.width + 2 * PAD_MM) * (self.height + 2 * PAD_MM)
        self.cell = max(CELL_MM, float(np.sqrt(area / MAX_CELLS)))
        self.inv = 1.0 / self.cell
        self.nx = int(np.ceil((self.width + 2 * PAD_MM) * self.inv))
        self.ny = int(np.ceil((self.height + 2 * PAD_MM) * self.inv))
        self.diagonal = self.cell * float(np.sqrt(2.0))
        self._grids: dict[tuple[float, bool], NDArray[np.bool_]] = {}
        self._obstacle_distance: NDArray | None = None

    def grid(self, reach: float, walls: bool = True) -> NDArray[np.bool_]:
        """Flat grid of the cells that may hold a point within ``reach`` of an obstacle (or,
        with ``walls``, of the outside of the table)."""
        key = (float(reach), walls)
        if key not in self._grids:
            near = np.zeros((self.nx, self.ny), dtype=bool)
            if walls:
                near |= self._wall_distance() < reach + 0.5 * self.diagonal
            if self.obstacles:
                near |= self._obstacle_dist() <= reach + self.diagonal
            self._grids[key] = near.ravel()
        return self._grids[key]

    def _centres(self) -> tuple[NDArray, NDArray]:
        xs = (np.arange(self.nx) + 0.5) * self.cell - PAD_MM
        ys = (np.arange(self.ny) + 0.5) * self.cell - PAD_MM
        return xs, ys

    def _wall_distance(self) -> NDArray:
        """Each cell centre's distance into the table (negative off it)."""
        xs, ys = self._centres()
        dx = np.minimum(xs, self.width - xs)[:, None]
        dy = np.minimum(ys, self.height - ys)[None, :]
        return np.minimum(dx, dy)

    def _obstacle_dist(self) -> NDArray:
        if self._obstacle_distance is None:
            import shapely
            from scipy.ndimage import distance_transform_edt
            from shapely.geometry import Polygon

            xs, ys = self._centres()
            marked = np.zeros((self.nx, self.ny), dtype=bool)
            for polygon in self.obstacles:
                zone = Polygon(polygon).buffer(0.5 * self.diagonal, quad_segs=8)
                x0, y0, x1, y1 = zone.bounds
                i = np.flatnonzero((xs >= x0) & (xs <= x1))
                j = np.flatnonzero((ys >= y0) & (ys <= y1))
                if len(i) and len(j):
                    gx, gy = np.meshgrid(xs[i], ys[j], indexing="ij")
                    inside = shapely.contains_xy(zone, gx.ravel(), gy.ravel())
                    marked[np.ix_(i, j)] |= inside.reshape(len(i), len(j))
            self._obstacle_distance = distance_transform_edt(~marked) * self.cell
        return self._obstacle_distance

    def on_table(self, x: NDArray, y: NDArray) -> bool:
        """Whether centres ``x, y`` are on the table (their rays then all lie on the grids)."""
        if len(x) == 0:
            return True
        return bool(
            x.min() >= 0.0 and y.min() >= 0.0 and x.max() <= self.width and y.max() <= self.height
        )

    def cells(self, x: NDArray, y: NDArray, clip: bool = False) -> NDArray[np.intp]:
        """Cell index of points ``x, y`` (any shape); ``clip`` for points that may lie off
        the grids (they take the nearest border cell, which is near the walls)."""
        gx = (x + PAD_MM) * self.inv
        gy = (y + PAD_MM) * self.inv
        if clip:
            gx = np.minimum(np.maximum(gx, 0.0), self.nx - 1)
            gy = np.minimum(np.maximum(gy, 0.0), self.ny - 1)
        return gx.astype(np.intp) * self.ny + gy.astype(np.intp)


class Nearby:
    """What :meth:`NearbyFilter.near` found: the robots with something within ray reach
    (sorted indices), which of them are near static geometry, ordered pairs ``(i, j)`` of
    robots (global indices) with ``j`` within reach of ``i``'s rays, which listed robots
    may have ray starts inside a wall or an obstacle (``touch_static``, ``touch_obstacle``)
    and the ordered pairs of robots that may touch (``touch_i``, ``touch_j``: a ray of
    ``touch_i`` may start inside ``touch_j``). ``clip``: some centre is off the table.
    ``touching``: listed robots with a ray start that may lie inside something; the counts
    are Python ints (cheaper to test than arrays)."""

    __slots__ = (
        "robots",
        "static",
        "pair_i",
        "pair_j",
        "touch_static",
        "touch_obstacle",
        "touch_i",
        "touch_j",
        "clip",
        "static_count",
        "touch_static_count",
        "touch_obstacle_count",
        "touching",
        "touch_count",
    )

    def __init__(
        self,
        robots: NDArray[np.intp],
        static: NDArray[np.bool_],
        pair_i: NDArray[np.intp],
        pair_j: NDArray[np.intp],
        touch_static: NDArray[np.bool_],
        touch_obstacle: NDArray[np.bool_],
        touch_i: NDArray[np.intp],
        touch_j: NDArray[np.intp],
        clip: bool = False,
    ) -> None:
        self.robots, self.static, self.pair_i, self.pair_j = robots, static, pair_i, pair_j
        self.touch_static, self.touch_obstacle = touch_static, touch_obstacle
        self.touch_i, self.touch_j, self.clip = touch_i, touch_j, clip
        self.static_count = int(np.count_nonzero(static))
        self.touch_static_count = int(np.count_nonzero(touch_static))
        self.touch_obstacle_count = int(np.count_nonzero(touch_obstacle))
        self.touching = touch_static
        if len(touch_i):
            self.touching = touch_static | np.isin(robots, touch_i)
        self.touch_count = int(np.count_nonzero(self.touching))


class NearbyFilter:
    """``near(poses) -> Nearby``: robots with something within ray reach."""

    def __init__(self, field: StaticField) -> None:
        self.field = field
        self.reach_grid = field.grid(ROBOT_REACH_MM + MARGIN_MM)
        self.touch_grid = field.grid(TOUCH_MM + MARGIN_MM)
        self.obstacle_touch_grid = field.grid(TOUCH_MM + MARGIN_MM, walls=False)
        self.robot_reach = ROBOT_REACH_MM + BODY_RADIUS_MM + MARGIN_MM
        self.robot_touch = TOUCH_MM + BODY_RADIUS_MM + MARGIN_MM

    def near(self, poses: NDArray) -> Nearby:
        x, y = poses[:, 0], poses[:, 1]
        clip = not self.field.on_table(x, y)
        cell = self.field.cells(x, y, clip)
        static = self.reach_grid[cell]
        pi, pj, d2 = self._pairs(poses[:, :2])
        if len(pi):
            near = static.copy()
            near[pi] = True
            robots = np.flatnonzero(near)
        else:
            robots = np.flatnonzero(static)
        c = cell[robots]
        touch = d2 < self.robot_touch**2
        return Nearby(
            robots,
            static[robots],
            pi,
            pj,
            self.touch_grid[c],
            self.obstacle_touch_grid[c],
            pi[touch],
            pj[touch],
            clip,
        )

    def _pairs(self, xy: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """Ordered pairs of robots closer than ``robot_reach``, and their squared distance."""
        n = len(xy)
        if n < 2:
            none = np.zeros(0, dtype=np.intp)
            return none, none, np.zeros(0)
        if n <= BRUTE_FORCE_MAX:
            d = xy[:, None, :] - xy[None, :, :]
            d2 = np.einsum("ijk,ijk->ij", d, d)
            d2.flat[:: n + 1] = np.inf
            pi, pj = np.nonzero(d2 < self.robot_reach**2)
            return pi, pj, d2[pi, pj]
        from scipy.spatial import cKDTree

        pairs = cKDTree(xy).query_pairs(self.robot_reach, output_type="ndarray")
        pi = np.concatenate((pairs[:, 0], pairs[:, 1]))
        pj = np.concatenate((pairs[:, 1], pairs[:, 0]))
        d = xy[pi] - xy[pj]
        return pi, pj, np.einsum("ij,ij->i", d, d)


def sample_fractions() -> NDArray[np.float64]:
    """Where along a ray its static-test points lie (fractions of its length)."""
    return (np.arange(SAMPLES) + 0.5) / SAMPLES


class RayFilter:
    """Which rays of the near robots to cast: ``static_need`` from the world positions
    ``(m, rays, SAMPLES)`` of each ray's sample points, ``robot_need`` for rays passing near
    another robot."""

    def __init__(self, field: StaticField, ray_length: float) -> None:
        self.field = field
        self.grid = field.grid(0.5 * ray_length / SAMPLES + MARGIN_MM)
        self.hit_radius = BODY_RADIUS_MM + MARGIN_MM

    def static_need(self, sx: NDArray, sy: NDArray, clip: bool = False) -> NDArray[np.bool_]:
        return self.grid[self.field.cells(sx, sy, clip)].any(axis=-1)

    def robot_need(
        self,
        sx: NDArray,
        sy: NDArray,
        dx: NDArray,
        dy: NDArray,
        length: float,
        cx: NDArray,
        cy: NDArray,
    ) -> NDArray[np.bool_]:
        """Rays (starts ``sx, sy``, unit directions ``dx, dy``, all ``(p, rays)``) passing
        within ``hit_radius`` of the centres ``cx, cy`` ``(p, 1)`` (one robot per row)."""
        ox, oy = cx - sx, cy - sy
        t = np.minimum(np.maximum(ox * dx + oy * dy, 0.0), length)
        ex, ey = ox - t * dx, oy - t * dy
        return ex * ex + ey * ey < self.hit_radius**2
