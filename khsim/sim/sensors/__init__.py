"""The robots' sensors: IR proximity (``ir``) and ambient light / ADC (``ambient``).

One sensing tick (``SensorSuite.sense``), every 20 ms:

1. the next block row of noise, and with it every sensor's reading if it sees nothing
   (``noise``): a robot with nothing within ray reach costs nothing more;
2. which rays may hit anything (``kernels.plan_rays``, the per-robot culling grids of
   ``culling``): robots with nothing within reach cast nothing; rays that cannot pass
   near another robot are cast against the static bodies only
   (``World.static_ray_fractions``); rays that start inside a wall, an obstacle or a
   robot hit at their start (``contact``) and are not cast;
3. one or two batched ray tests (PyBullet's ``rayTestBatch``), with the light rays;
4. the readings of the sensors whose rays hit (``kernels.readings``).

The culling is conservative and the arithmetic is the plain model's, so the readings are
the same bits as casting every ray (``tests/test_world_fast_paths.py``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from khsim.base.body import BODY_RADIUS_MM, IR_COUNT
from khsim.base.signals import WRITE_GATE
from khsim.sim.calibration import RAY_START_MM, SATURATION, STEP
from khsim.sim.scenario import Scenario
from khsim.sim.scenario.profile import robot_calibrations
from khsim.sim.sensors import kernels
from khsim.sim.sensors.ambient import BRIGHT, DARK, NOISE_STD, REF_MM, AmbientSensors
from khsim.sim.sensors.contact import HULL_MARGIN_MM, StartInside
from khsim.sim.sensors.culling import (
    PAD_MM,
    ROBOT_REACH_MM,
    CullingGrids,
    StaticField,
    sample_fractions,
)
from khsim.sim.sensors.ir import FAN, RAY_LENGTH_MM, IRSensors

RayTest = Callable[[NDArray, NDArray], NDArray]
# A ray that passes the grid test is cast only if it comes this close to a wall or an
# obstacle's boundary (exactly; Bullet's hull surface lies 0.1 mm out, a miss this close
# or closer is cast as it would be).
EXACT_MARGIN_MM = 2.0
EXACT_EDGES_MAX = 256  # obstacles with more vertices skip the exact edge test
QUICK_CHECK_MAX = 4  # fleets up to this size test "nothing near" on Python floats first
# A ray this close to a movable body's disc (an object's footprint circle, a gripper part's
# bounding circle) is cast against every body.
MOVER_MARGIN_MM = 5.0
# A light ray leaving its sensor at least this far outward (the cosine between its
# direction and the way from the robot's centre to its start, in the plane) never meets
# its own robot; one less outward is cast.
LIGHT_OUTWARD = 0.2
_NO_PAIRS = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.bool_))
_NO_ROBOTS = np.zeros(0, np.int64)
_NO_FRACTIONS = np.zeros(0)


class RayCaster(Protocol):
    """What sensing casts rays with (``khsim.sim.world.World``): against every body, or
    against the static bodies only (for rays that cannot reach a robot); hit fractions
    of rays given in mm."""

    def ray_fractions(self, origins_mm: NDArray, ends_mm: NDArray) -> NDArray: ...

    def static_ray_fractions(self, origins_mm: NDArray, ends_mm: NDArray) -> NDArray: ...


def obstacle_edges(scenario: Scenario) -> tuple[NDArray, NDArray]:
    """The obstacles' boundary segments ``(E, 4)`` and, per obstacle, its bounding box and
    range of segments ``(O, 6)`` (for ``kernels.plan_rays``); their heights are
    :func:`obstacle_heights`."""
    edges, boxes = [], []
    for o in scenario.obstacles:
        ring = np.asarray(o.polygon, dtype=float).reshape(-1, 2)
        first = len(edges)
        if len(ring) <= EXACT_EDGES_MAX:
            edges += [(*ring[i], *ring[(i + 1) % len(ring)]) for i in range(len(ring))]
        lo, hi = ring.min(axis=0), ring.max(axis=0)
        # An obstacle listed with no edges counts as near wherever its box is near.
        boxes.append((lo[0], lo[1], hi[0], hi[1], first, len(edges)))
    return np.array(edges, dtype=float).reshape(-1, 4), np.array(boxes, dtype=float).reshape(-1, 6)


def obstacle_heights(scenario: Scenario) -> NDArray[np.float64]:
    """Each obstacle's height ``(O,)`` (mm), in :func:`obstacle_edges`' order."""
    return np.array([o.height for o in scenario.obstacles], dtype=float)


def _has_movers(rays: object) -> bool:
    """Whether the world ``rays`` casts in has movable bodies other than the robots."""
    return getattr(rays, "objects", None) is not None or bool(getattr(rays, "grippers", None))


def _with_movers(poses: NDArray, movers: NDArray, pairs: tuple) -> tuple:
    """The robot pairs ``pairs`` and each robot's pairs with the movable bodies' discs
    within its rays' reach (not its own gripper's), indexed after the robots; sorted by
    robot, the robot pairs first (a stable sort)."""
    n = len(poses)
    dx = movers[None, :, 0] - poses[:, None, 0]
    dy = movers[None, :, 1] - poses[:, None, 1]
    reach = ROBOT_REACH_MM + movers[None, :, 2] + MOVER_MARGIN_MM
    near = (dx * dx + dy * dy < reach * reach) & (movers[None, :, 3] != np.arange(n)[:, None])
    i, k = np.nonzero(near)
    pi = np.concatenate((pairs[0], i))
    order = np.argsort(pi, kind="stable")
    pj = np.concatenate((pairs[1], n + k))
    pt = np.concatenate((pairs[2], np.zeros(len(i), np.bool_)))
    return pi[order], pj[order], pt[order]


def _masked_fractions(caster, start: NDArray, end: NDArray, owners: NDArray) -> NDArray:
    """``caster.ray_fractions`` of rays owned by robots ``owners``, each robot's rays cast
    with its own ``ray_mask`` (a robot with a gripper does not see it with its own rays)."""
    out = np.empty(len(start))
    masks = np.array([caster.ray_mask(int(i)) for i in range(int(owners.max()) + 1)])
    ray_masks = masks[owners]
    for mask in np.unique(ray_masks).tolist():
        pick = np.flatnonzero(ray_masks == mask)
        out[pick] = caster.ray_fractions(start[pick], end[pick], mask=mask)
    return out


class _OneRayTest:
    """A plain ray-test function used for both kinds of ray (every ray sees every body)."""

    def __init__(self, ray_test: RayTest) -> None:
        self.ray_fractions = self.static_ray_fractions = ray_test


def as_caster(rays: RayCaster | RayTest) -> RayCaster:
    """``rays`` if it can cast against the static bodies alone, else a wrapper that casts
    every ray with the one function."""
    if hasattr(rays, "static_ray_fractions"):
        return rays  # type: ignore[return-value]
    return _OneRayTest(rays)  # type: ignore[arg-type]


class SensorSuite:
    """IR and ambient sensors of a scenario's ``n`` robots.

    ``cull=False`` casts every ray of every robot against every body (for tests that
    check the culling changes nothing).
    """

    def __init__(
        self,
        scenario: Scenario,
        z_mm: float,
        ir_rng: np.random.Generator,
        gain_rng: np.random.Generator,
        ambient_rng: np.random.Generator,
        cull: bool = True,
    ) -> None:
        n = len(scenario.robots)
        self.n = n
        self.ir = IRSensors(n, z_mm, ir_rng, gain_rng, robot_calibrations(scenario))
        self.ambient = AmbientSensors(n, scenario.lights, z_mm, ambient_rng)
        self.cull = bool(cull)
        self._z = z_mm
        field = StaticField(scenario)
        culling = CullingGrids(field, RAY_LENGTH_MM)
        self._inside = StartInside(scenario)
        self._grids = culling.stacked()
        self._grid_geometry = np.array([field.inv, PAD_MM * field.inv, field.nx, field.ny])
        self._table = np.array([scenario.width, scenario.height])
        self._reach, self._touch = culling.robot_reach, culling.robot_touch
        self._hit_radius = culling.hit_radius
        self._reach_bytes = culling.reach_grid.tobytes()
        self._quick_geometry = (field.inv, PAD_MM * field.inv, field.nx, field.ny)
        self._lights = bool(self.ambient.rays_per_robot)
        self._edges, self._boxes = obstacle_edges(scenario)
        self._heights = obstacle_heights(scenario)
        self._one_table = np.zeros(n, np.int64)  # (light_ray_verdicts' tables: this one)
        self._all_boxes = np.array([[0, len(self._boxes)]], np.int64)
        # the light rays planned and their readings computed in one call each (culled
        # sensing of a few lights: kernels.light_plan, kernels.ambient_readings_at)
        self._fused_lights = self.cull and self.ambient.compiled_readings
        self._verdict_args = (  # kernels.light_ray_verdicts' table geometry and margins
            self._one_table,
            self._all_boxes,
            self._table,
            self._edges,
            self._boxes,
            self._heights,
            EXACT_MARGIN_MM,
            BODY_RADIUS_MM,
            LIGHT_OUTWARD,
        )
        geometry = self.ambient.kernel_geometry()
        self._light_plan_args = (*geometry, RAY_START_MM, *self._verdict_args)
        self._reading_args = (REF_MM, BRIGHT, DARK, NOISE_STD)
        start, end = self.ir.start_local, self.ir.end_local
        self._local = np.ascontiguousarray(
            np.concatenate((start, end, (end - start) / RAY_LENGTH_MM), axis=1)
        )
        t = sample_fractions()
        self._samples = np.ascontiguousarray(
            start[:, None, :] + t[None, :, None] * (end - start)[:, None, :]
        )
        a, c, neg_p, tail = (np.ascontiguousarray(v) for v in self.ir.ray_params)
        self._amplitude, self._offset, self._neg_p, self._tail = a, c, neg_p, tail
        self._floor = np.ascontiguousarray(self.ir.floor)
        self._noise_std = np.ascontiguousarray(self.ir.noise_std)
        self._weights = np.ascontiguousarray(self.ir.weights)
        self._gain = np.ascontiguousarray(self.ir.gain)
        self.last_cast = 0  # IR rays cast at the last sensing tick (the rest were culled)
        self._last_robot = np.zeros(0, np.int64)
        self._warm_up()

    def _warm_up(self) -> None:
        """Compile the kernels now (or load them from numba's cache), not at the first
        sensing tick that needs them."""
        one = np.zeros((1, 3))
        kernels.neighbours(np.zeros(2), np.ones(2), 1.0, 0.5)
        if self._lights:
            self._light_to_cast(one, np.zeros(1, np.int64), one, one)
        self._plan_rays(one, np.ones(1), np.zeros(1), _NO_PAIRS, every=False)
        f = np.ones(1)
        zero = np.zeros(1, np.int64)
        kernels.response_bases(f, zero, zero, self._offset, RAY_START_MM, 1.0)
        self.ambient.warm_up()
        noise = np.zeros((1, IR_COUNT))
        noise.flags.writeable = False  # as the noise block's rows are
        if self._fused_lights:
            planned = kernels.light_plan(one, np.ones(1), np.zeros(1), *self._light_plan_args)
            dist, cos, _, lit, _, _, shaded = planned
            light = np.ones(len(lit))
            kernels.ambient_readings_at(lit, light, shaded, dist, cos, noise, *self._reading_args)
        no_hits = np.zeros(0, np.int64)
        kernels.readings(
            np.zeros((1, IR_COUNT), np.int64),
            no_hits,
            no_hits,
            np.zeros(0),
            self._amplitude,
            self._tail,
            self._floor,
            self._weights,
            np.ones((1, IR_COUNT)),
            noise,
            self._noise_std,
            FAN,
            SATURATION,
            STEP,
        )

    @property
    def last_robots(self) -> int:
        """Robots that had IR rays considered at the last sensing tick (the others had
        nothing within reach)."""
        return len(np.unique(self._last_robot))

    def sense(self, poses: NDArray, rays: RayCaster | RayTest) -> tuple[NDArray, NDArray]:
        """Proximity ``(n, 8)`` and ambient ``(n, 8)`` readings for robot poses ``(n, 3)``,
        casting with ``rays`` (a ``World``, or one ray-test function for every ray).

        The arrays may be read-only views; copy them before changing them. A stop signal
        (Ctrl-C, SIGTERM under ``khsim.base.signals.interrupt_on_sigterm``) that lands in the
        compiled kernels is raised when sensing is done (:data:`khsim.base.signals.WRITE_GATE`).
        """
        WRITE_GATE.enter()
        try:
            return self._sense(poses, rays)
        finally:
            WRITE_GATE.leave()

    def _plan_rays(
        self,
        poses: NDArray,
        c: NDArray,
        s: NDArray,
        pairs: tuple,
        every: bool,
        movers: NDArray | None = None,
    ) -> tuple:
        """``kernels.plan_rays`` with this table's geometry: which rays to cast, for robots
        at ``poses`` (headings' cos ``c`` and sin ``s``; ``pairs`` from
        ``kernels.neighbours``, and, with ``movers`` (``World.movers``), the robots' pairs
        with the movable bodies' discs); ``every``: plan every ray, culling none."""
        n = len(poses)
        m = 0 if movers is None else len(movers)
        targets = np.empty((n + m, 3))
        targets[:n, :2] = poses[:, :2]
        targets[:n, 2] = self._hit_radius * self._hit_radius
        if m:
            targets[n:, :2] = movers[:, :2]
            targets[n:, 2] = (movers[:, 2] + MOVER_MARGIN_MM) ** 2
            pairs = _with_movers(poses, movers, pairs)
        return kernels.plan_rays(
            poses,
            c,
            s,
            self._local,
            self._samples,
            self._edges,
            self._boxes,
            EXACT_MARGIN_MM,
            HULL_MARGIN_MM,
            self._grids,
            self._grid_geometry,
            self._table,
            *pairs,
            targets,
            BODY_RADIUS_MM,
            RAY_LENGTH_MM,
            self._z,
            every,
        )

    def _sense(self, poses: NDArray, rays: RayCaster | RayTest) -> tuple[NDArray, NDArray]:
        ir_noise, prox = self.ir.noise.next()
        amb_noise, amb = self.ambient.noise.next()
        if (
            self.n <= QUICK_CHECK_MAX and self.cull and not _has_movers(rays) and self._quiet(poses)
        ):  # no IR ray to cast: the light rays alone, if any
            self._last_robot, self.last_cast = _NO_ROBOTS, 0
            return prox, self._ambient_alone(poses, rays, amb_noise, amb) if self._lights else amb
        caster = as_caster(rays)
        poses = np.ascontiguousarray(poses)
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        if self.n > 1:
            pi, pj, pt = kernels.neighbours(
                poses[:, 0].copy(), poses[:, 1].copy(), self._reach, self._touch
            )
        else:
            pi, pj, pt = _NO_PAIRS
        movers = rays.movers() if _has_movers(rays) else None
        planned = self._plan_rays(poses, c, s, (pi, pj, pt), not self.cull, movers)
        robot, ray, start, end, n_static, n_robot, check = planned
        self._last_robot = robot
        fused = self._fused_lights and movers is None
        if fused:  # facing: sensors facing a light; their rays decided without a cast: not cast
            dist, cos, facing, lit, light_start, light_end, shaded = kernels.light_plan(
                poses, c, s, *self._light_plan_args
            )
        else:
            lit, light_start, light_end, geometry = self._light_rays(poses)
            facing = len(lit)
            shaded = _NO_ROBOTS
            if facing and self.cull and movers is None:
                lit, light_start, light_end, shaded = self._light_to_cast(
                    poses, lit, light_start, light_end
                )
        self.last_cast = n_static + n_robot
        if not len(ray) and not facing:
            return prox, amb
        owners = None
        if getattr(rays, "grippers", None):
            per_robot = self.ambient.rays_per_robot or 1
            owners = np.concatenate((robot[n_static : n_static + n_robot], lit // per_robot))
        f, light = self._cast(caster, start, end, n_static, n_robot, light_start, light_end, owners)
        if len(check):
            inside = self._inside.in_obstacle(start[check, :2])
            f[check[inside]] = 0.0
        objects = getattr(rays, "objects", None)
        if objects is not None and len(ray):  # movable objects (never culled): touching
            f[objects.contains(start)] = 0.0
        if len(ray):
            prox = self._readings(robot, ray, f, ir_noise, prox)
        if fused:
            noise = np.ascontiguousarray(amb_noise)
            amb = kernels.ambient_readings_at(
                lit, light, shaded, dist, cos, noise, *self._reading_args
            )
        elif self.ambient.rays_per_robot:
            lights = np.ones(self.n * self.ambient.rays_per_robot)
            lights[lit] = light
            lights[shaded] = 0.0
            amb = self.ambient.readings(poses, lights, geometry, amb_noise)
        return prox, amb

    def _ambient_alone(self, poses: NDArray, rays, noise: NDArray, dark: NDArray) -> NDArray:
        """The ambient readings when no IR ray is cast: the lit light rays in one batch,
        as the full pass casts them after its (here empty) IR rays; ``dark`` if no
        sensor faces a light."""
        if self._fused_lights:
            p = np.ascontiguousarray(poses)
            dist, cos, facing, lit, start, end, shaded = kernels.light_plan(
                p, np.cos(p[:, 2]), np.sin(p[:, 2]), *self._light_plan_args
            )
            if not facing:
                return dark
            light = as_caster(rays).ray_fractions(start, end) if len(lit) else _NO_FRACTIONS
            noise = np.ascontiguousarray(noise)
            return kernels.ambient_readings_at(
                lit, light, shaded, dist, cos, noise, *self._reading_args
            )
        lit, start, end, geometry = self._light_rays(poses)
        if not len(lit):
            return dark
        lit, start, end, shaded = self._light_to_cast(poses, lit, start, end)
        lights = np.ones(self.n * self.ambient.rays_per_robot)
        if len(lit):
            lights[lit] = as_caster(rays).ray_fractions(start, end)
        lights[shaded] = 0.0
        return self.ambient.readings(poses, lights, geometry, noise)

    def _light_to_cast(self, poses: NDArray, lit: NDArray, start: NDArray, end: NDArray):
        """The light rays of ``lit`` (with their starts and ends) that must be cast, and
        those that surely meet an obstacle (``kernels.light_ray_verdicts``; a fraction of
        0.0 stands for theirs); the others meet nothing (fraction 1.0)."""
        owner = lit // self.ambient.rays_per_robot
        cast, blocked = kernels.light_ray_verdicts(start, end, owner, poses, *self._verdict_args)
        return lit[cast], start[cast], end[cast], lit[blocked]

    def _quiet(self, poses: NDArray) -> bool:
        """Whether no robot of a small fleet has anything within ray reach (the kernels'
        per-robot test on Python floats: cheaper than calling them when nothing is near)."""
        rows = poses.tolist()
        inv, off, nx, ny = self._quick_geometry
        grid, reach2 = self._reach_bytes, self._reach * self._reach
        for i, (x, y, _) in enumerate(rows):
            ix = min(max(int(x * inv + off), 0), nx - 1)
            iy = min(max(int(y * inv + off), 0), ny - 1)
            if grid[ix * ny + iy]:
                return False
            for x2, y2, _ in rows[i + 1 :]:
                if (x2 - x) * (x2 - x) + (y2 - y) * (y2 - y) < reach2:
                    return False
        return True

    def _cast(self, caster, start, end, n_static, n_robot, light_start, light_end, owners):
        """Hit fractions: the first ``n_static`` rays against the static bodies, the next
        ``n_robot`` and the light rays against every body, the rest (starting inside
        something) 0 without casting. ``owners``: the robots of the rays cast against every
        body (those rays, then the light rays), whose own gripper they do not see, or None
        (no grippers in the world)."""
        f = np.zeros(len(start))
        if n_static:
            f[:n_static] = caster.static_ray_fractions(start[:n_static], end[:n_static])
        light = np.zeros(0)
        if n_robot or len(light_start):
            a = np.concatenate((start[n_static : n_static + n_robot], light_start))
            b = np.concatenate((end[n_static : n_static + n_robot], light_end))
            if owners is None:
                both = caster.ray_fractions(a, b)
            else:
                both = _masked_fractions(caster, a, b, owners)
            f[n_static : n_static + n_robot] = both[:n_robot]
            light = both[n_robot:]
        return f, light

    def _readings(self, robot, ray, f, noise, quiet) -> NDArray[np.int64]:
        hit, base = kernels.response_bases(f, robot, ray, self._offset, RAY_START_MM, RAY_LENGTH_MM)
        if not len(hit):
            return quiet
        rays, robots = ray[hit], robot[hit]
        power = np.power(base, self._neg_p[robots, rays])
        out = quiet.copy()
        kernels.readings(
            out,
            robots,
            rays,
            power,
            self._amplitude,
            self._tail,
            self._floor,
            self._weights,
            self._gain,
            noise,
            self._noise_std,
            FAN,
            SATURATION,
            STEP,
        )
        return out

    def _light_rays(self, poses: NDArray) -> tuple[NDArray, NDArray, NDArray, tuple | None]:
        """The light rays to cast (flat indices, starts, ends) and the sensor-to-light
        geometry; a sensor facing away from a light casts no ray to it."""
        if not self.ambient.rays_per_robot:
            none = np.zeros((0, 3))
            return np.zeros(0, dtype=np.intp), none, none, None
        if not self.cull:
            start, end, geometry = self.ambient.rays_and_geometry(poses)
            return np.arange(len(start)), start, end, geometry
        return self.ambient.lit_rays_and_geometry(poses)


__all__ = ["SensorSuite", "IRSensors", "AmbientSensors", "IR_COUNT", "FAN", "as_caster"]
