"""IR sensing of the robots that have something near, with numpy over the whole set.

Per sensing tick, for the ``m`` robots :class:`~khsim.sensors.culling.NearbyFilter` lists:

1. every ray's start and end in the world, the model's arithmetic (``x + (c px - s py)``,
   one numpy operation per term, so the bits do not depend on which robots are computed
   together);
2. which rays can hit anything (``culling``): sample points against the static grid (in
   grid units, complex arithmetic: culling only needs to be conservative, not exact) and
   the exact segment distance to nearby robots;
3. rays that start inside something get a hit at their start without being cast
   (``contact``); the others are cast, against the static bodies only when they cannot
   reach a robot;
4. the response of every ray of the ``m`` robots (a ray not cast, or a miss, ``f = 1``,
   responds exactly 0: ``x = 100`` gives ``a (100 + c)^-p - tail = 0``) and the readings.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from khsim.body import IR_COUNT
from khsim.calibration import RAY_START_MM
from khsim.sensors.contact import StartInside
from khsim.sensors.culling import PAD_MM, SAMPLES, Nearby, RayFilter, StaticField, sample_fractions
from khsim.sensors.ir import FAN, RAY_LENGTH_MM, RAYS_PER_ROBOT, IRSensors

_R = RAYS_PER_ROBOT
TWO_STAGE_RAYS = 6000  # (pair, ray) tests above which the robot test goes fan by fan
RayTest = Callable[[NDArray, NDArray], NDArray]


class RayCaster(Protocol):
    """What sensing casts rays with (``khsim.world.World``): every body, or the static
    bodies only (for rays that cannot reach a robot); hit fractions of mm rays."""

    def ray_fractions(self, origins_mm: NDArray, ends_mm: NDArray) -> NDArray: ...

    def static_ray_fractions(self, origins_mm: NDArray, ends_mm: NDArray) -> NDArray: ...


class ArrayFleetIR:
    """``rays(poses, nb)`` then ``readings(...)``: the IR of the listed robots."""

    def __init__(
        self, ir: IRSensors, field: StaticField, inside: StartInside, z_mm: float, cull: bool
    ) -> None:
        self.ir, self.field, self._inside, self._z, self.cull = ir, field, inside, z_mm, cull
        self._filter = RayFilter(field, RAY_LENGTH_MM)
        start, end = ir.start_local, ir.end_local
        ends = np.stack((start, end), axis=1).reshape(-1, 2)  # ray q: rows 2q, 2q + 1
        self._ends_x, self._ends_y = ends[:, 0].copy(), ends[:, 1].copy()
        t = sample_fractions()
        samples = start[:, None, :] + t[None, :, None] * (end - start)[:, None, :]
        self._samples_cells = (samples.reshape(-1, 2) * field.inv) @ (1.0, 1j)  # complex
        self._dir_local = (end - start) / RAY_LENGTH_MM
        self._tiled: dict[int, NDArray] = {}
        # A disc around each sensor's fan of rays (centre, radius), for the robot test.
        fans = np.stack((start, end)).reshape(2, IR_COUNT, FAN, 2)
        centre = 0.5 * (fans[0, :, FAN // 2] + fans[1, :, FAN // 2])
        radius = float(np.linalg.norm(fans - centre[None, :, None, :], axis=-1).max())
        self._fans_x, self._fans_y = centre[:, 0].copy(), centre[:, 1].copy()
        self._fan_robot2 = (radius + self._filter.hit_radius) ** 2

    # ----------------------------------------------------------------- which rays
    def rays(self, poses: NDArray, nb: Nearby) -> tuple[NDArray, NDArray, NDArray]:
        """The rays to cast: flat indices into the listed robots' ``m * rays`` rays, whether
        each may reach a robot, and every ray's start and end ``(m, 2 rays)`` x and y."""
        robots = nb.robots
        m = len(robots)
        p = poses[robots] if m < len(poses) else poses
        c, s = np.cos(p[:, 2])[:, None], np.sin(p[:, 2])[:, None]
        ex = p[:, :1] + (c * self._ends_x - s * self._ends_y)
        ey = p[:, 1:2] + (s * self._ends_x + c * self._ends_y)
        if not self.cull:
            flat = np.arange(m * _R)
            return flat, np.ones(m * _R, dtype=bool), np.stack((ex, ey))
        need = self._static_need(p, c, s, nb)
        if len(nb.pair_i):
            to_robot = self._robot_need(poses, robots, p, c, s, nb.pair_i, nb.pair_j)
            need = to_robot if need is None else need | to_robot
            flat = np.flatnonzero(need)
            return flat, to_robot.reshape(-1)[flat], np.stack((ex, ey))
        if need is None:
            return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=bool), np.stack((ex, ey))
        flat = np.flatnonzero(need)
        return flat, np.zeros(len(flat), dtype=bool), np.stack((ex, ey))

    def _static_need(self, p: NDArray, c: NDArray, s: NDArray, nb: Nearby) -> NDArray | None:
        """Rays whose sample points may lie near a wall or an obstacle ``(m, rays)``, or
        None if no listed robot is near static geometry."""
        if nb.static_count == 0:
            return None
        rows = None
        if nb.static_count < len(nb.robots):
            rows = np.flatnonzero(nb.static)
            p, c, s = p[rows], c[rows], s[rows]
        if nb.clip:
            sx = p[:, :1] + self.field.cell * (
                c * self._samples_cells.real - s * self._samples_cells.imag
            )
            sy = p[:, 1:2] + self.field.cell * (
                s * self._samples_cells.real + c * self._samples_cells.imag
            )
            hit = self._filter.grid[self.field.cells(sx, sy, clip=True)]
        else:  # grid coordinates straight from the centre's (no clipping needed)
            centre = (p[:, :1] + PAD_MM) * self.field.inv + 1j * (
                (p[:, 1:2] + PAD_MM) * self.field.inv
            )
            g = centre + (c + 1j * s) * self._samples_cells
            hit = self._filter.grid[g.real.astype(np.intp) * self.field.ny + g.imag.astype(np.intp)]
        # any of a ray's SAMPLES (= 8) bools: one 64-bit word per ray
        need = hit.reshape(len(p), _R, SAMPLES).view(np.uint64)[..., 0] != 0
        if rows is None:
            return need
        out = np.zeros((len(nb.robots), _R), dtype=bool)
        out[rows] = need
        return out

    def _robot_need(self, poses, robots, p, c, s, pi, pj) -> NDArray[np.bool_]:
        """Rays of each listed robot passing near another robot (pairs ``pi -> pj``).
        Many pairs: first a disc around each sensor's fan against the other centre, then
        the exact segment test for the fans that pass it."""
        rank = np.empty(len(poses), dtype=np.intp)
        rank[robots] = np.arange(len(robots))
        r = rank[pi]
        need = np.zeros((len(robots), _R), dtype=bool)
        sl, dl = self.ir.start_local, self._dir_local
        if len(pi) * _R <= TWO_STAGE_RAYS:
            cr, sr = c[r], s[r]
            sx = p[r, :1] + (cr * sl[:, 0] - sr * sl[:, 1])
            sy = p[r, 1:2] + (sr * sl[:, 0] + cr * sl[:, 1])
            dx, dy = cr * dl[:, 0] - sr * dl[:, 1], sr * dl[:, 0] + cr * dl[:, 1]
            cx, cy = poses[pj, :1], poses[pj, 1:2]
            hit = self._filter.robot_need(sx, sy, dx, dy, RAY_LENGTH_MM, cx, cy)
            rows, rays = np.nonzero(hit)
            need[r[rows], rays] = True
            return need
        fx = p[:, :1] + (c * self._fans_x - s * self._fans_y)  # (m, 8) fan disc centres
        fy = p[:, 1:2] + (s * self._fans_x + c * self._fans_y)
        ox, oy = fx[r] - poses[pj, :1], fy[r] - poses[pj, 1:2]
        pair, sensor = np.nonzero(ox * ox + oy * oy < self._fan_robot2)
        ray = (sensor[:, None] * FAN + np.arange(FAN)).reshape(-1)
        pair = np.repeat(pair, FAN)
        row = r[pair]
        cr, sr = c[row, 0], s[row, 0]
        sx = p[row, 0] + (cr * sl[ray, 0] - sr * sl[ray, 1])
        sy = p[row, 1] + (sr * sl[ray, 0] + cr * sl[ray, 1])
        dx, dy = cr * dl[ray, 0] - sr * dl[ray, 1], sr * dl[ray, 0] + cr * dl[ray, 1]
        other = pj[pair]
        hit = self._filter.robot_need(
            sx, sy, dx, dy, RAY_LENGTH_MM, poses[other, 0], poses[other, 1]
        )
        need[row[hit], ray[hit]] = True
        return need

    # ----------------------------------------------------------------- casting
    def cast(
        self,
        caster: RayCaster,
        poses: NDArray,
        nb: Nearby,
        flat: NDArray,
        to_robot: NDArray,
        ends: NDArray,
        light: tuple[NDArray, NDArray],
    ) -> tuple[NDArray, NDArray, int]:
        """Hit fractions of the rays ``flat`` (those starting inside something: 0, not
        cast) and of the light rays (cast against every body: robots cast shadows)."""
        ex, ey = ends[0].reshape(-1), ends[1].reshape(-1)
        start = np.empty((len(flat), 3))
        end = np.empty((len(flat), 3))
        i = 2 * flat
        start[:, 0], start[:, 1], start[:, 2] = ex[i], ey[i], self._z
        i += 1
        end[:, 0], end[:, 1], end[:, 2] = ex[i], ey[i], self._z
        f = np.ones(len(flat))
        cast = None
        if nb.touch_count:
            inside = self._starts_inside(poses, nb, flat, start)
            if inside is not None:
                f[inside] = 0.0
                cast = ~inside
        light_start, light_end = light
        if cast is None and not len(light_start) and not to_robot.any():
            f = caster.static_ray_fractions(start, end) if len(flat) else f
            return f, np.ones(0), len(flat)
        if cast is None:
            cast = np.ones(len(flat), dtype=bool)
        rest = np.flatnonzero(cast & ~to_robot)
        via = np.flatnonzero(cast & to_robot)
        if len(rest):
            f[rest] = caster.static_ray_fractions(start[rest], end[rest])
        lights = np.ones(0)
        if len(via) or len(light_start):
            both = caster.ray_fractions(
                np.concatenate((start[via], light_start)), np.concatenate((end[via], light_end))
            )
            f[via] = both[: len(via)]
            lights = both[len(via) :]
        return f, lights, len(rest) + len(via)

    def _starts_inside(self, poses, nb: Nearby, flat: NDArray, start: NDArray) -> NDArray | None:
        """Which rays start inside something (only robots that may touch are tested)."""
        row = flat // _R
        test = np.flatnonzero(nb.touching[row])
        if not len(test):
            return None
        inside = self._inside.mask(
            start[test, :2],
            nb.robots[row[test]],
            poses[:, :2],
            static=nb.touch_static_count > 0,
            obstacles=nb.touch_obstacle_count > 0,
            pairs=(nb.touch_i, nb.touch_j),
        )
        if not inside.any():
            return None
        out = np.zeros(len(flat), dtype=bool)
        out[test[inside]] = True
        return out

    # ----------------------------------------------------------------- readings
    def readings(
        self, nb: Nearby, flat: NDArray, f: NDArray, noise: NDArray, quiet: NDArray
    ) -> NDArray[np.int64]:
        """``quiet`` with the listed robots' readings recomputed from the rays' fractions."""
        if not len(f) or f.min() >= 1.0:
            return quiet
        robots = nb.robots
        m = len(robots)
        full = np.ones(m * _R)
        full[flat] = f
        a, c, neg_p, tail = self._params(m)
        x = RAY_START_MM + full * RAY_LENGTH_MM
        h = np.maximum(a * (x + c) ** neg_p - tail, 0.0).reshape(m, IR_COUNT, FAN)
        out = quiet.copy()
        out[robots] = self.ir.sensor_readings(h, self.ir.gain[robots], noise[robots])
        return out

    def _params(self, m: int) -> NDArray:
        """The response parameters of every ray of ``m`` robots, ``(4, m * rays)``."""
        if m not in self._tiled:
            if len(self._tiled) > 64:
                self._tiled.clear()
            self._tiled[m] = np.tile(self.ir.ray_params, m)
        return self._tiled[m]
