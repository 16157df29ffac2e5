"""The PyBullet world: table, walls, obstacle prisms and Khepera II bodies.

Units: PyBullet works in *world units* of 1 dm (``MM_PER_UNIT = 100``), so a robot is
0.7 units across and arenas are 1-60 units: inside the 0.1-10 range Bullet is tuned for.
Everything outside this module speaks millimetres; conversion happens here only.

Robots are velocity-driven rigid bodies (maximal coordinates, no gravity): each control
tick sets their planar velocity from the wheel speeds and Bullet's contact solver stops
them at walls, obstacles and each other. The collision shape is a capsule of the body's
radius with a 1 mm straight part, vertical, centred at mid-height: its contact normals
against vertical walls and other robots are horizontal, so robots never climb over each
other (measured: with Bullet's cylinder shape, robots driven into each other slid on top
of one another), and capsule pairs, unlike sphere pairs, get speculative contacts, so fast
robots stop at each other instead of sinking in for a tick. The visual shape is the real
70 x 30 mm cylinder. ``docs/world.md`` has the measurements.

A second PyBullet client holds the static bodies only (built by the same code, so a ray's
hit on a static body is the same bits in both): sensing casts there the rays that cannot
reach any robot, sparing Bullet the test against each ray's own capsule.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from itertools import chain, repeat
from operator import itemgetter

import numpy as np
from numpy.typing import NDArray

from khsim.base.body import BODY_HEIGHT_MM, BODY_MASS_KG, BODY_RADIUS_MM, CONTROL_DT
from khsim.base.geometry import convex_decompose
from khsim.base.palette import robot_color_rgba
from khsim.sim._pybullet import pb
from khsim.sim.drive import DrivePlan
from khsim.sim.objects import GROUP_OBJECT, ObjectBodies
from khsim.sim.scenario import Scenario
from khsim.sim.turrets.gripper_body import GripperBody, group_bit

MM_PER_UNIT = 100.0  # 1 world unit = 1 dm
WALL_THICKNESS_MM = 100.0
WALL_HEIGHT_MM = 60.0
TABLE_THICKNESS_MM = 20.0
ROBOT_Z_MM = BODY_HEIGHT_MM / 2  # body centre height; the IR rays are cast at this height
RAY_BATCH_MAX = 16_383  # PyBullet's limit for one rayTestBatch call
# Ray batches this large are cast with numThreads=0 (all cores); smaller ones on one
# thread, where starting the threads costs more than it saves (measured: 144 rays).
RAY_THREADS_MIN = 1_000
SOLVER_ITERATIONS = 10
# Contacts with obstacle hulls tilt a robot by ~1e-4 per tick; it is levelled again once
# z is 0.2 mm off or the tilt reaches ~0.2 degrees (quaternion x/y components).
OFF_PLANE_TOL = 2e-3
TWO_PI = 2.0 * np.pi
# Contacts closer than this are handed to the solver before they touch (speculative
# contacts), so a robot moving 10 mm per tick (1 m/s) or two closing at 20 mm per tick
# stop at the surface instead of sinking in and being pushed back out the next tick.
CONTACT_THRESHOLD_MM = 25.0

GROUP_ROBOT = 1
GROUP_STATIC = 2

_hit_fraction = itemgetter(2)

# Fleets up to this size are advanced with per-robot Python arithmetic (see World.advance).
SMALL_FLEET = 16


def _libm_trig() -> bool:
    """Whether ``math.cos``/``math.sin`` give numpy's bits here (both call the C library on
    the platforms measured; a numpy built with its own vector trig would not): probed once.
    Where they differ, the small-fleet path uses numpy's functions instead."""
    x = np.linspace(-7.0, 7.0, 4097)
    return bool(
        np.array_equal(np.cos(x), [math.cos(v) for v in x])
        and np.array_equal(np.sin(x), [math.sin(v) for v in x])
    )


if _libm_trig():
    _cos, _sin = math.cos, math.sin
else:  # pragma: no cover - platform dependent

    def _cos(x: float) -> float:
        return float(np.cos(x))

    def _sin(x: float) -> float:
        return float(np.sin(x))


def _libm_atan2() -> bool:
    """Whether ``math.atan2`` gives numpy's ``arctan2`` bits here (probed once); the
    repeated small-fleet ticks (``World.advance_repeat``) need it, else they fall back to
    ``advance``."""
    rng = np.random.default_rng(0)
    y, x = rng.normal(size=(2, 4096)) * rng.choice([1e-3, 1.0, 1e3], size=(2, 4096))
    return bool(
        np.array_equal(np.arctan2(y, x), [math.atan2(a, b) for a, b in zip(y, x, strict=True)])
    )


FAST_TICKS = _libm_atan2() and _libm_trig()


def ray_threads(rays: int) -> int:
    """``numThreads`` for a ``rayTestBatch`` of ``rays`` rays (0 = all cores)."""
    return 0 if rays >= RAY_THREADS_MIN else 1


def u(mm: float) -> float:
    """Millimetres to world units."""
    return mm / MM_PER_UNIT


class World:
    """A PyBullet DIRECT client holding one scenario's static geometry and robot bodies.

    Robot state crosses this boundary as numpy arrays in millimetres and radians.
    """

    def __init__(
        self,
        scenario: Scenario,
        robots: bool = True,
        pieces: list[list[tuple[tuple[float, float], ...]]] | None = None,
    ) -> None:
        self.scenario = scenario
        self._static_world: World | None = None
        # Convex pieces of each obstacle (shared with the static ray world).
        self._pieces = pieces or [convex_decompose(o.polygon) for o in scenario.obstacles]
        self.client = pb.connect(pb.DIRECT)
        self._closed = False
        pb.setGravity(0, 0, 0, physicsClientId=self.client)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=CONTROL_DT,
            numSubSteps=1,
            numSolverIterations=SOLVER_ITERATIONS,
            deterministicOverlappingPairs=1,
            contactBreakingThreshold=u(CONTACT_THRESHOLD_MM),
            physicsClientId=self.client,
        )
        self.table_id = self._add_table()
        self.wall_ids = self._add_walls()
        self.obstacle_ids: list[list[int]] = [
            [self._add_prism(piece, o.height) for piece in pieces]
            for o, pieces in zip(scenario.obstacles, self._pieces, strict=True)
        ]
        self._put_to_sleep([self.table_id, *self.wall_ids, *chain(*self.obstacle_ids)])
        self.robot_ids: list[int] = self._add_robots() if robots else []
        # Movable objects live in the full world only (the static ray world never sees
        # them); robots and static bodies then collide with them too.
        self.objects: ObjectBodies | None = None
        # The gripper turrets' arms and fingers (khsim.sim.turrets.gripper_body), by robot.
        self.grippers: dict[int, GripperBody] = {}
        self._gripper_groups = 0  # every gripper's collision group bit
        self._step = self._physics_step
        if robots and any("gripper" in r.turrets for r in scenario.robots):
            self._gripper_groups = self._gripper_group_bits()
        if robots and scenario.objects:
            self._add_objects()
        if self._gripper_groups:
            self._add_grippers()
        self._z0 = u(ROBOT_Z_MM)
        self._level_state = np.array([self._z0, 0.0, 0.0])
        n = len(self.robot_ids)
        self._yaw_num, self._yaw_den, self._yaw = np.empty(n), np.empty(n), np.empty(n)

    # ----------------------------------------------------------------- building
    def _static_box(self, centre_mm: Sequence[float], half_mm: Sequence[float], rgba) -> int:
        c = self.client
        half = [u(h) for h in half_mm]
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=c)
        body = pb.createMultiBody(
            0,
            col,
            vis,
            basePosition=[u(v) for v in centre_mm],
            useMaximalCoordinates=True,
            physicsClientId=c,
        )
        pb.setCollisionFilterGroupMask(body, -1, GROUP_STATIC, GROUP_ROBOT, physicsClientId=c)
        return body

    def _add_table(self) -> int:
        w, h = self.scenario.width, self.scenario.height
        t = TABLE_THICKNESS_MM
        body = self._static_box(
            (w / 2, h / 2, -t / 2),
            (w / 2 + WALL_THICKNESS_MM, h / 2 + WALL_THICKNESS_MM, t / 2),
            (0.92, 0.9, 0.85, 1.0),
        )
        # The robots glide just on the table; nothing collides with it (saves contacts).
        pb.setCollisionFilterGroupMask(body, -1, 0, 0, physicsClientId=self.client)
        return body

    def _add_walls(self) -> list[int]:
        w, h, t, z = self.scenario.width, self.scenario.height, WALL_THICKNESS_MM, WALL_HEIGHT_MM
        grey = (0.55, 0.55, 0.6, 1.0)
        return [
            self._static_box((-t / 2, h / 2, z / 2), (t / 2, h / 2 + t, z / 2), grey),
            self._static_box((w + t / 2, h / 2, z / 2), (t / 2, h / 2 + t, z / 2), grey),
            self._static_box((w / 2, -t / 2, z / 2), (w / 2, t / 2, z / 2), grey),
            self._static_box((w / 2, h + t / 2, z / 2), (w / 2, t / 2, z / 2), grey),
        ]

    def _add_prism(self, polygon: Sequence[tuple[float, float]], height_mm: float) -> int:
        c = self.client
        n = len(polygon)
        verts = [[u(x), u(y), 0.0] for x, y in polygon] + [
            [u(x), u(y), u(height_mm)] for x, y in polygon
        ]
        col = pb.createCollisionShape(pb.GEOM_MESH, vertices=verts, physicsClientId=c)
        tris: list[int] = []
        for i in range(1, n - 1):
            tris += [0, i + 1, i, n, n + i, n + i + 1]  # bottom (down), top (up)
        for i in range(n):
            j = (i + 1) % n
            tris += [i, j, n + j, i, n + j, n + i]
        vis = pb.createVisualShape(
            pb.GEOM_MESH,
            vertices=verts,
            indices=tris,
            rgbaColor=(0.35, 0.35, 0.4, 1.0),
            physicsClientId=c,
        )
        body = pb.createMultiBody(0, col, vis, useMaximalCoordinates=True, physicsClientId=c)
        pb.setCollisionFilterGroupMask(body, -1, GROUP_STATIC, GROUP_ROBOT, physicsClientId=c)
        return body

    def _put_to_sleep(self, bodies: list[int]) -> None:
        """Mark the static ``bodies`` asleep. Awake (PyBullet's default for them), every
        ``stepSimulation`` recomputes each one's bounding box and moves it in the
        broadphase tree, and queues a moved-body notification for it: on a tiled world of
        256 tables (2,595 static bodies) that was most of a step. Asleep they are skipped;
        robots (never asleep) still meet them: a pair is tested when either body is
        awake. The same bits either way (``tests/test_world_fast_paths.py``)."""
        c, sleep = self.client, pb.ACTIVATION_STATE_SLEEP
        for body in bodies:
            pb.changeDynamics(body, -1, activationState=sleep, physicsClientId=c)

    def _add_robots(self) -> list[int]:
        c = self.client
        r = u(BODY_RADIUS_MM)
        col = pb.createCollisionShape(pb.GEOM_CAPSULE, radius=r, height=u(1.0), physicsClientId=c)
        visuals = [
            pb.createVisualShape(
                pb.GEOM_CYLINDER,
                radius=r,
                length=u(BODY_HEIGHT_MM),
                rgbaColor=robot_color_rgba(i),
                physicsClientId=c,
            )
            for i in range(len(self.scenario.robots))
        ]
        ids = []
        for i, spec in enumerate(self.scenario.robots):
            x, y, heading_deg = spec.start
            body = pb.createMultiBody(
                BODY_MASS_KG,
                col,
                visuals[i],
                basePosition=[u(x), u(y), u(ROBOT_Z_MM)],
                baseOrientation=pb.getQuaternionFromEuler([0, 0, np.radians(heading_deg)]),
                useMaximalCoordinates=True,
                physicsClientId=c,
            )
            pb.changeDynamics(
                body,
                -1,
                lateralFriction=0.3,
                restitution=0.0,
                linearDamping=0.0,
                angularDamping=0.0,
                activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING,
                physicsClientId=c,
            )
            pb.setCollisionFilterGroupMask(
                body, -1, GROUP_ROBOT, GROUP_ROBOT | GROUP_STATIC, physicsClientId=c
            )
            ids.append(body)
        return ids

    def _gripper_group_bits(self) -> int:
        bits = 0
        for k, _ in enumerate(self._gripper_robots()):
            bits |= group_bit(k)
        return bits

    def _gripper_robots(self) -> list[int]:
        return [i for i, r in enumerate(self.scenario.robots) if "gripper" in r.turrets]

    def _add_grippers(self) -> None:
        """The gripper turrets' arms and fingers; every body but the table collides with
        them."""
        c, bits = self.client, self._gripper_groups
        moving = GROUP_ROBOT | GROUP_OBJECT | bits
        for body in self.wall_ids + [b for bodies in self.obstacle_ids for b in bodies]:
            pb.setCollisionFilterGroupMask(body, -1, GROUP_STATIC, moving, physicsClientId=c)
        everything = GROUP_ROBOT | GROUP_STATIC | GROUP_OBJECT | bits
        for body in self.robot_ids:
            pb.setCollisionFilterGroupMask(body, -1, GROUP_ROBOT, everything, physicsClientId=c)
        for k, i in enumerate(self._gripper_robots()):
            self.grippers[i] = GripperBody(c, self.robot_ids[i], group_bit(k), everything)
        self._step = self._step_with_hooks

    def ray_mask(self, index: int) -> int:
        """The ``collisionFilterMask`` of robot ``index``'s own rays: everything but its
        own gripper (-1 for a robot without one)."""
        gripper = self.grippers.get(index)
        return -1 if gripper is None else ~gripper.group

    def _add_objects(self) -> None:
        c = self.client
        everything = GROUP_ROBOT | GROUP_STATIC | GROUP_OBJECT | self._gripper_groups
        self.objects = ObjectBodies(c, self.scenario.objects, everything)
        for body in self.wall_ids + [b for bodies in self.obstacle_ids for b in bodies]:
            pb.setCollisionFilterGroupMask(
                body, -1, GROUP_STATIC, GROUP_ROBOT | GROUP_OBJECT, physicsClientId=c
            )
        for body in self.robot_ids:
            pb.setCollisionFilterGroupMask(body, -1, GROUP_ROBOT, everything, physicsClientId=c)
        self._step = self._step_with_hooks

    def _physics_step(self) -> None:
        pb.stepSimulation(physicsClientId=self.client)

    def _step_with_hooks(self) -> None:
        """A physics step with the objects' table friction and the grippers' parts."""
        for gripper in self.grippers.values():
            gripper.before_step()
        if self.objects is not None:
            self.objects.before_step()
        pb.stepSimulation(physicsClientId=self.client)
        if self.objects is not None:
            self.objects.after_step()
        for gripper in self.grippers.values():
            gripper.settle(self._untouchable)

    def movers(self) -> NDArray[np.float64]:
        """``(m, 4)``: every movable body a ray may meet besides the robots, as a disc: x,
        y, planar bounding radius (mm) and the robot it belongs to (its own rays do not
        see it; -1 for an object). Objects lifted clear are left out."""
        parts = [np.zeros((0, 4))]
        if self.objects is not None:
            parts.append(self.objects.discs())
        for i, gripper in self.grippers.items():
            parts.append(np.array([(x, y, r, float(i)) for x, y, r in gripper.discs()]))
        return np.concatenate(parts)

    def _untouchable(self, body: int) -> bool:
        """Bodies nothing collides with: the table, a lifted object."""
        if body == self.table_id:
            return True
        objects = self.objects
        if objects is None:
            return False
        k = objects.index_of(body)
        return k is not None and objects.is_clear(k)

    # ----------------------------------------------------------------- robot state
    def read_poses(self) -> NDArray[np.float64]:
        """``(n, 3)`` array of x_mm, y_mm, heading_rad for every robot (one call each).

        Any robot knocked off the plane (it should not happen: contacts are horizontal)
        is put back at table height, level, keeping its x, y and heading.
        """
        poses = np.empty((len(self.robot_ids), 3))
        self._read_poses_array(poses)
        return poses

    def _read_poses_array(self, poses: NDArray) -> None:
        n = len(self.robot_ids)
        states = map(pb.getBasePositionAndOrientation, self.robot_ids, repeat(self.client, n))
        raw = np.fromiter(chain.from_iterable(chain.from_iterable(states)), float, 7 * n)
        raw = raw.reshape(n, 7)
        np.multiply(raw[:, :2], MM_PER_UNIT, out=poses[:, :2])
        qz, qw = raw[:, 5], raw[:, 6]
        np.arctan2(qz * qw * 2.0, (qw - qz) * (qw + qz), out=poses[:, 2])  # yaw of a level body
        off = raw[:, 2:5] - self._level_state  # z, qx, qy against a level body on the table
        if n and np.abs(off, out=off).max() > OFF_PLANE_TOL:
            self._level(raw, poses)

    def advance(self, plan: DrivePlan, poses: NDArray[np.float64]) -> None:
        """One control tick: every robot's planar velocity from ``plan`` and its heading in
        ``poses`` (mid-tick direction, as :func:`khsim.sim.drive.body_velocity`), one physics
        step, and every pose read back into ``poses`` (in place).

        Fleets up to ``SMALL_FLEET`` robots do the per-robot arithmetic on Python floats
        (cheaper than numpy calls on tiny arrays); the arithmetic, operation for operation,
        is the numpy path's, so both give the same bits (tested).
        """
        if len(self.robot_ids) <= SMALL_FLEET:
            self._advance_small(plan, poses)
        else:
            self._advance_array(plan, poses)

    def _advance_array(self, plan: DrivePlan, poses: NDArray) -> None:
        mid = poses[:, 2] + plan.half_turn
        vx = (plan.v * np.cos(mid) * (1.0 / MM_PER_UNIT)).tolist()
        vy = (plan.v * np.sin(mid) * (1.0 / MM_PER_UNIT)).tolist()
        c = self.client
        linear = zip(vx, vy, repeat(0.0))
        angular = zip(repeat(0.0), repeat(0.0), plan.omega_list)
        deque(map(pb.resetBaseVelocity, self.robot_ids, linear, angular, repeat(c)), maxlen=0)
        self._step()
        self._read_poses_array(poses)

    def _advance_small(self, plan: DrivePlan, poses: NDArray) -> None:
        reset, get, c = pb.resetBaseVelocity, pb.getBasePositionAndOrientation, self.client
        cos, sin, scale = _cos, _sin, 1.0 / MM_PER_UNIT
        for body, v, h, half, spin in zip(
            self.robot_ids,
            plan.v_list,
            poses[:, 2].tolist(),
            plan.half_turn_list,
            plan.spin,
            strict=True,
        ):
            mid = h + half
            reset(body, (v * cos(mid) * scale, v * sin(mid) * scale, 0.0), spin, c)
        self._step()
        xy, num, den = [], self._yaw_num, self._yaw_den
        z0, tol, level = self._z0, OFF_PLANE_TOL, True
        for i, body in enumerate(self.robot_ids):
            (x, y, z), (qx, qy, qz, qw) = get(body, c)
            xy.append((x * MM_PER_UNIT, y * MM_PER_UNIT))
            num[i] = qz * qw * 2.0
            den[i] = (qw - qz) * (qw + qz)
            if abs(z - z0) > tol or abs(qx) > tol or abs(qy) > tol:
                level = False
        poses[:, :2] = xy
        np.arctan2(num, den, out=poses[:, 2])
        if not level:  # rare: re-read with the array path, which levels the bodies
            self._read_poses_array(poses)

    def advance_repeat(self, plan: DrivePlan, poses: NDArray[np.float64], ticks: int) -> None:
        """``ticks`` calls of :meth:`advance` with the same ``plan`` (the same bits: each
        tick's arithmetic is :meth:`_advance_small`'s, the headings carried between ticks
        on Python floats instead of through ``poses``); fleets above ``SMALL_FLEET``, or
        where ``math`` and numpy trigonometry differ, just call ``advance``."""
        if len(self.robot_ids) > SMALL_FLEET or not FAST_TICKS or self._step != self._physics_step:
            for _ in range(ticks):
                self.advance(plan, poses)
            return
        reset, get, step, c = (
            pb.resetBaseVelocity,
            pb.getBasePositionAndOrientation,
            pb.stepSimulation,
            self.client,
        )
        if len(self.robot_ids) == 1:
            self._repeat_one(plan, poses, ticks)
            return
        cos, sin, atan2, scale = _cos, _sin, math.atan2, 1.0 / MM_PER_UNIT
        ids, z0, tol = self.robot_ids, self._z0, OFF_PLANE_TOL
        motion = list(zip(ids, plan.v_list, plan.half_turn_list, plan.spin, strict=True))
        heads = poses[:, 2].tolist()
        xy: list[tuple[float, float]] = []
        for _ in range(ticks):
            for i, (body, v, half, spin) in enumerate(motion):
                mid = heads[i] + half
                reset(body, (v * cos(mid) * scale, v * sin(mid) * scale, 0.0), spin, c)
            step(c)
            xy, level = [], True
            for i, body in enumerate(ids):
                (x, y, z), (qx, qy, qz, qw) = get(body, c)
                xy.append((x * MM_PER_UNIT, y * MM_PER_UNIT))
                heads[i] = atan2(qz * qw * 2.0, (qw - qz) * (qw + qz))
                if abs(z - z0) > tol or abs(qx) > tol or abs(qy) > tol:
                    level = False
            if not level:  # rare: as _advance_small, re-read with the array path
                poses[:, :2] = xy
                poses[:, 2] = heads
                self._read_poses_array(poses)
                heads, xy = poses[:, 2].tolist(), poses[:, :2].tolist()
        if ticks:
            poses[:, :2] = xy
            poses[:, 2] = heads

    def _repeat_one(self, plan: DrivePlan, poses: NDArray[np.float64], ticks: int) -> None:
        """:meth:`advance_repeat`'s loop for a world of one robot (a single-robot env):
        the same operations on the same floats, without the per-robot loops."""
        reset, get, step, c = (
            pb.resetBaseVelocity,
            pb.getBasePositionAndOrientation,
            pb.stepSimulation,
            self.client,
        )
        cos, sin, atan2, scale = _cos, _sin, math.atan2, 1.0 / MM_PER_UNIT
        body, z0, tol = self.robot_ids[0], self._z0, OFF_PLANE_TOL
        v, half, spin = plan.v_list[0], plan.half_turn_list[0], plan.spin[0]
        mx, my, h = poses[0].tolist()
        for _ in range(ticks):
            mid = h + half
            reset(body, (v * cos(mid) * scale, v * sin(mid) * scale, 0.0), spin, c)
            step(c)
            (x, y, z), (qx, qy, qz, qw) = get(body, c)
            mx, my = x * MM_PER_UNIT, y * MM_PER_UNIT
            h = atan2(qz * qw * 2.0, (qw - qz) * (qw + qz))
            if abs(z - z0) > tol or abs(qx) > tol or abs(qy) > tol:  # rare: re-read, levelled
                poses[0] = (mx, my, h)
                self._read_poses_array(poses)
                mx, my, h = poses[0].tolist()
        poses[0] = (mx, my, h)

    def _level(self, raw: NDArray, poses: NDArray) -> None:
        """Put robots that left the plane back on it (their yaw from the full quaternion)."""
        x, y, z, qx, qy, qz, qw = raw.T
        off = np.flatnonzero(
            (np.abs(z - self._z0) > OFF_PLANE_TOL) | (np.abs(qx) + np.abs(qy) > OFF_PLANE_TOL)
        )
        for i in off:
            heading = float(
                np.arctan2(2 * (qw[i] * qz[i] + qx[i] * qy[i]), 1 - 2 * (qy[i] ** 2 + qz[i] ** 2))
            )
            poses[i, 2] = heading
            self.set_pose(int(i), poses[i, 0], poses[i, 1], heading)

    def set_velocities(self, vx_mm_s: NDArray, vy_mm_s: NDArray, omega: NDArray) -> None:
        """Set every robot's planar velocity (world frame, mm/s and rad/s) for the next step."""
        reset, c = pb.resetBaseVelocity, self.client
        vx = (vx_mm_s * (1.0 / MM_PER_UNIT)).tolist()
        vy = (vy_mm_s * (1.0 / MM_PER_UNIT)).tolist()
        for body, x, y, w in zip(self.robot_ids, vx, vy, omega.tolist(), strict=True):
            reset(body, (x, y, 0.0), (0.0, 0.0, w), c)

    def set_pose(self, index: int, x_mm: float, y_mm: float, heading_rad: float) -> None:
        """Teleport robot ``index`` (level, on the table) and stop it."""
        c = self.client
        body = self.robot_ids[index]
        quat = pb.getQuaternionFromEuler([0.0, 0.0, float(heading_rad)])
        pb.resetBasePositionAndOrientation(
            body, [u(x_mm), u(y_mm), self._z0], quat, physicsClientId=c
        )
        pb.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=c)
        if index in self.grippers:
            self.grippers[index].snap()

    def step(self) -> None:
        """Advance the physics by one control tick."""
        self._step()

    def object_poses(self) -> NDArray[np.float64]:
        """``(k, 4)`` object poses: x_mm, y_mm, z_mm, yaw_rad (``(0, 4)`` without objects)."""
        return self.objects.poses() if self.objects is not None else np.zeros((0, 4))

    # ----------------------------------------------------------------- sensing
    def ray_fractions(
        self, origins_mm: NDArray, ends_mm: NDArray, mask: int = -1
    ) -> NDArray[np.float64]:
        """Hit fraction along each ray (1.0 = nothing hit), in batches of <= 16,383 rays;
        ``mask``: the rays' ``collisionFilterMask`` (``ray_mask``: a robot's own rays do not
        see its own gripper).

        Batches of at least ``RAY_THREADS_MIN`` rays are cast on all cores
        (``numThreads=0``); each ray's result does not depend on the thread count.
        """
        n = len(origins_mm)
        a = np.ascontiguousarray(origins_mm, dtype=float) / MM_PER_UNIT
        b = np.ascontiguousarray(ends_mm, dtype=float) / MM_PER_UNIT
        ray, cid = pb.rayTestBatch, self.client
        extra = {} if mask == -1 else {"collisionFilterMask": mask}
        if 0 < n <= RAY_BATCH_MAX:  # one batch (what sensing casts, but for huge fleets)
            res = ray(a, b, numThreads=ray_threads(n), physicsClientId=cid, **extra)
            return np.fromiter(map(_hit_fraction, res), float, n)
        out = np.empty(n)
        for s in range(0, n, RAY_BATCH_MAX):
            ca, cb = a[s : s + RAY_BATCH_MAX], b[s : s + RAY_BATCH_MAX]
            res = ray(ca, cb, numThreads=ray_threads(len(ca)), physicsClientId=cid, **extra)
            out[s : s + len(res)] = np.fromiter(map(_hit_fraction, res), float, len(res))
        return out

    def static_ray_fractions(self, origins_mm: NDArray, ends_mm: NDArray) -> NDArray[np.float64]:
        """``ray_fractions`` for rays that cannot reach any robot: cast in a second client
        holding only the static bodies (built by the same code, so each static hit is the
        same bits), where no robot's capsule is tested against them (its own robot's is,
        in this world, for every ray: it starts inside that robot's bounding box)."""
        return self.static_world().ray_fractions(origins_mm, ends_mm)

    def static_world(self) -> World:
        """The static-bodies-only client for ``static_ray_fractions`` (built on first use)."""
        if self._static_world is None:
            self._static_world = World(self.scenario, robots=False, pieces=self._pieces)
        return self._static_world

    def close(self) -> None:
        """Disconnect the PyBullet client(s) (idempotent)."""
        if not self._closed:
            self._closed = True
            pb.disconnect(physicsClientId=self.client)
            if self._static_world is not None:
                self._static_world.close()
