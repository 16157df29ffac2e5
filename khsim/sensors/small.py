"""IR sensing of small fleets on Python floats (numpy calls cost more than tiny arrays save).

For fleets up to ``SMALL_FLEET_SENSE`` robots the per-robot culling runs here, and when at
most ``SMALL_NEAR`` robots have something within reach their rays are built, culled,
cast and turned into readings here too. It is the array path's model operation for
operation (``x + (c * px - s * py)`` for a point, ``RAY_START + f * L`` for a hit, numpy's
``power`` for the response, the same sums and quantisation), so the readings are the same
bits (tested against the plain model). Culling is conservative, as on the array path:
per robot (ray reach), per sensor (a disc holding the sensor's fan), per ray (two sample
points, and the exact distance to a nearby robot's centre).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from khsim.body import BODY_RADIUS_MM, IR_COUNT
from khsim.calibration import RAY_START_MM, SATURATION, STEP
from khsim.sensors.contact import StartInside
from khsim.sensors.culling import MARGIN_MM, PAD_MM, Nearby, NearbyFilter
from khsim.sensors.ir import FAN, RAY_LENGTH_MM, IRSensors

SMALL_FLEET_SENSE = 8  # fleets up to this size do their per-robot culling here
SMALL_NEAR = 2  # ... and sense here when at most this many robots have something near
_QUARTER = 0.25  # the two per-ray sample points sit at 1/4 and 3/4 of the ray
_TOP = int(SATURATION) // STEP
_STATIC, _ROBOT = 1, 2


class Near(NamedTuple):
    """A robot with something within ray reach (see :class:`khsim.sensors.culling.Nearby`)."""

    index: int
    static: bool
    others: list[int]
    touch_static: bool
    touch_obstacle: bool
    touching: list[int]  # other robots this one's ray starts may lie inside


def _cos_sin() -> tuple[Callable[[float], float], Callable[[float], float]]:
    from khsim.world import _cos, _sin  # math's functions where they give numpy's bits

    return _cos, _sin


class SmallFleetIR:
    """Per-robot culling (:meth:`near`) and sensing (:meth:`sense`) on Python floats."""

    def __init__(
        self, ir: IRSensors, nearby: NearbyFilter, inside: StartInside, z_mm: float
    ) -> None:
        self.ir, self._inside, self._z = ir, inside, z_mm
        field = nearby.field
        self._field = field
        self._nx, self._ny, self._inv = field.nx, field.ny, field.inv
        self._off = PAD_MM * field.inv  # a point's cell is int(x * inv + off) * ny + ...
        self._w, self._h = field.width, field.height
        self._reach_grid = nearby.reach_grid.tobytes()
        self._touch_grid = nearby.touch_grid.tobytes()
        self._obstacle_touch_grid = nearby.obstacle_touch_grid.tobytes()
        self._robot_reach2 = nearby.robot_reach**2
        self._robot_touch2 = nearby.robot_touch**2
        start, end = ir.start_local, ir.end_local
        self._rays = [tuple(v) for v in np.concatenate((start, end), axis=1).tolist()]
        self._dirs = [tuple(v) for v in ((end - start) / RAY_LENGTH_MM).tolist()]
        q1, q3 = start + _QUARTER * (end - start), end - _QUARTER * (end - start)
        self._samples = [tuple(v) for v in np.concatenate((q1, q3), axis=1).tolist()]
        self._ray_grid = field.grid(_QUARTER * RAY_LENGTH_MM + MARGIN_MM).tobytes()
        # Per sensor: a disc holding its fan of rays (centre, radius).
        fans = np.stack((start, end)).reshape(2, IR_COUNT, FAN, 2)
        centre = 0.5 * (fans[0, :, FAN // 2] + fans[1, :, FAN // 2])
        radius = float(np.linalg.norm(fans - centre[None, :, None, :], axis=-1).max())
        self._fans = [tuple(v) for v in centre.tolist()]
        self._fan_grid = field.grid(radius + MARGIN_MM).tobytes()
        self._fan_robot2 = (radius + MARGIN_MM + BODY_RADIUS_MM) ** 2
        self._hit2 = (BODY_RADIUS_MM + MARGIN_MM) ** 2
        self._params = [tuple(v) for v in ir.ray_params.T.tolist()]
        self._floor = ir.cal.floor.tolist()
        self._weights = ir.weights.tolist()
        self._noise_std = ir.cal.noise_std
        self._gain = ir.gain.tolist()

    def _cell(self, x: float, y: float) -> int:
        """Grid cell of a point that may lie off the grids (clamped to the border)."""
        ix = min(max(int((x + PAD_MM) * self._inv), 0), self._nx - 1)
        iy = min(max(int((y + PAD_MM) * self._inv), 0), self._ny - 1)
        return ix * self._ny + iy

    # ----------------------------------------------------------------- per robot
    def near(self, rows: list[list[float]]) -> list[Near]:
        """Robots with something within ray reach, from poses as lists ``[x, y, h]``."""
        out = []
        n = len(rows)
        for i in range(n):
            x, y, _ = rows[i]
            cell = self._cell(x, y)
            static = bool(self._reach_grid[cell])
            others, touching = [], []
            for j in range(n):
                if j != i:
                    dx, dy = rows[j][0] - x, rows[j][1] - y
                    d2 = dx * dx + dy * dy
                    if d2 < self._robot_reach2:
                        others.append(j)
                        if d2 < self._robot_touch2:
                            touching.append(j)
            if static or others:
                touch = static and bool(self._touch_grid[cell])
                obstacle = touch and bool(self._obstacle_touch_grid[cell])
                out.append(Near(i, static, others, touch, obstacle, touching))
        return out

    def nearby(self, near: list[Near], rows: list[list[float]]) -> Nearby:
        """The same as a :class:`Nearby`, for the array path."""
        pi = [r.index for r in near for _ in r.others]
        pj = [j for r in near for j in r.others]
        return Nearby(
            np.array([r.index for r in near], dtype=np.intp),
            np.array([r.static for r in near]),
            np.array(pi, dtype=np.intp),
            np.array(pj, dtype=np.intp),
            np.array([r.touch_static for r in near]),
            np.array([r.touch_obstacle for r in near]),
            np.array([r.index for r in near for _ in r.touching], dtype=np.intp),
            np.array([j for r in near for j in r.touching], dtype=np.intp),
            not all(0.0 <= x <= self._w and 0.0 <= y <= self._h for x, y, _ in rows),
        )

    # ----------------------------------------------------------------- sensing
    def sense(
        self,
        rows: list[list[float]],
        near: list[Near],
        caster,
        noise: NDArray,
        quiet: NDArray,
    ) -> tuple[NDArray, int]:
        """Readings ``(n, 8)`` and the number of rays cast, for the robots in ``near``."""
        static_rays: list[tuple] = []  # (robot, ray, start, end): cannot reach a robot
        robot_rays: list[tuple] = []  # ... may reach one
        contact: list[tuple[int, int]] = []  # (robot, ray) starting inside something
        for r in near:
            self._robot_rays(r, rows, static_rays, robot_rays, contact)
        if any(r.touch_obstacle for r in near):  # starts inside an obstacle (touching one)
            static_rays, robot_rays, inside = self._in_obstacles(static_rays, robot_rays)
            contact += inside
        hits = [(i, q, 0.0) for i, q in contact]
        for group, cast in (
            (static_rays, caster.static_ray_fractions),
            (robot_rays, caster.ray_fractions),
        ):
            if group:
                f = cast(np.array([g[2] for g in group]), np.array([g[3] for g in group]))
                hits += [(g[0], g[1], v) for g, v in zip(group, f.tolist(), strict=True) if v < 1.0]
        cast_count = len(static_rays) + len(robot_rays)
        return (self._readings(hits, noise, quiet) if hits else quiet), cast_count

    def _robot_rays(
        self, r: Near, rows: list, static_rays: list, robot_rays: list, contact: list
    ) -> None:
        """Sort robot ``r``'s rays that may hit something into the three lists."""
        cos, sin = _cos_sin()
        i, static, z = r.index, r.static, self._z
        x, y, h = rows[i]
        c, s = cos(h), sin(h)
        others = [rows[j] for j in r.others]
        cell = self._cell if not (0.0 <= x <= self._w and 0.0 <= y <= self._h) else self._cell_on
        check = r.touch_static or r.touching
        for k in range(IR_COUNT):
            if not self._fan_needed(k, x, y, c, s, static, others, cell):
                continue
            for q in range(k * FAN, k * FAN + FAN):
                to_robot = bool(others) and self._near_robot(q, x, y, c, s, others)
                if not to_robot and not (static and self._near_static(q, x, y, c, s, cell)):
                    continue
                ox, oy, ex, ey = self._rays[q]
                sx, sy = x + (c * ox - s * oy), y + (s * ox + c * oy)
                if check and self._inside_simple(sx, sy, r, rows):
                    contact.append((i, q))
                    continue
                ray = (i, q, (sx, sy, z), (x + (c * ex - s * ey), y + (s * ex + c * ey), z))
                (robot_rays if to_robot else static_rays).append(ray)

    def _cell_on(self, x: float, y: float) -> int:
        """Grid cell of a point that lies on the grids (any ray point of a robot whose
        centre is on the table)."""
        inv, off = self._inv, self._off
        return int(x * inv + off) * self._ny + int(y * inv + off)

    def _fan_needed(self, k: int, x, y, c, s, static: bool, others: list, cell) -> bool:
        """Whether sensor ``k``'s fan disc may hold something."""
        px, py = self._fans[k]
        fx, fy = x + (c * px - s * py), y + (s * px + c * py)
        if static and self._fan_grid[cell(fx, fy)]:
            return True
        return bool(others) and self._fan_near_robot(fx, fy, others)

    def _near_static(self, q: int, x, y, c, s, cell) -> bool:
        """Whether one of ray ``q``'s two sample points may lie near static geometry."""
        ax, ay, bx, by = self._samples[q]
        grid = self._ray_grid
        return bool(
            grid[cell(x + (c * ax - s * ay), y + (s * ax + c * ay))]
            or grid[cell(x + (c * bx - s * by), y + (s * bx + c * by))]
        )

    def _fan_near_robot(self, fx: float, fy: float, others: list) -> bool:
        for ox, oy, _ in others:
            dx, dy = ox - fx, oy - fy
            if dx * dx + dy * dy < self._fan_robot2:
                return True
        return False

    def _near_robot(self, q: int, x, y, c, s, others: list) -> bool:
        """Whether ray ``q`` passes within a body radius (+ margin) of another robot."""
        ox, oy = self._rays[q][:2]
        sx, sy = x + (c * ox - s * oy), y + (s * ox + c * oy)
        lx, ly = self._dirs[q]
        dx, dy = c * lx - s * ly, s * lx + c * ly
        for px, py, _ in others:
            px, py = px - sx, py - sy
            t = min(max(px * dx + py * dy, 0.0), RAY_LENGTH_MM)
            ex, ey = px - t * dx, py - t * dy
            if ex * ex + ey * ey < self._hit2:
                return True
        return False

    def _inside_simple(self, sx: float, sy: float, r: Near, rows: list) -> bool:
        """A start beyond a wall or inside a robot it may touch (the plain model's tests)."""
        if r.touch_static and (sx < 0.0 or sy < 0.0 or sx > self._w or sy > self._h):
            return True
        for j in r.touching:
            dx, dy = sx - rows[j][0], sy - rows[j][1]
            if dx * dx + dy * dy < BODY_RADIUS_MM**2:
                return True
        return False

    def _in_obstacles(self, static_rays: list, robot_rays: list) -> tuple[list, list, list]:
        starts = np.array([g[2][:2] for g in static_rays + robot_rays]).reshape(-1, 2)
        inside = self._inside.in_obstacle(starts).tolist() if len(starts) else []
        ns = len(static_rays)
        contact = [(g[0], g[1]) for g, v in zip(static_rays + robot_rays, inside, strict=True) if v]
        keep_s = [g for g, v in zip(static_rays, inside[:ns], strict=True) if not v]
        keep_r = [g for g, v in zip(robot_rays, inside[ns:], strict=True) if not v]
        return keep_s, keep_r, contact

    def _readings(self, hits: list, noise: NDArray, quiet: NDArray) -> NDArray:
        """``quiet`` with the sensors that got hits ``(robot, ray, fraction)`` recomputed."""
        params = self._params
        base = [RAY_START_MM + f * RAY_LENGTH_MM + params[q][1] for _, q, f in hits]
        power = np.power(np.array(base), np.array([params[q][2] for _, q, _ in hits])).tolist()
        sensors: dict[tuple[int, int], list[float]] = {}
        for (i, q, _), pw in zip(hits, power, strict=True):
            a, _, _, tail = params[q]
            k = q // FAN
            sensors.setdefault((i, k), [0.0] * FAN)[q - k * FAN] = max(a * pw - tail, 0.0)
        out = quiet.copy()
        w, ns = self._weights, self._noise_std
        for (i, k), h in sensors.items():
            weighted = h[0] * w[0]
            for r in range(1, FAN):
                weighted = weighted + h[r] * w[r]
            v = (self._floor[k] + weighted) * self._gain[i][k] + ns * float(noise[i, k])
            out[i, k] = min(max(math.floor(v / STEP), 0), _TOP) * STEP
        return out
