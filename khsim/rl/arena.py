"""Many tables in one PyBullet world: the episodes of a vector env, side by side.

``tile_scenario(tiles)`` lays ``N`` tables (scenarios of one size) out on a grid, each
one's robots and obstacles shifted to its place, with a wall ``TILE_WALL_MM`` thick
between neighbours (an obstacle prism as high as the table's walls): bodies of different
tables never touch, and no IR ray (100 mm reach) crosses a wall. The result is one
scenario for one :class:`khsim.sim.simulation.Simulation`, so the tables' robots are stepped
and sensed together: one ``stepSimulation`` per 10 ms tick for all of them, one batched
ray test per sensing instant.

Ambient light: every table has the lights of the first one, in its own frame. One table
is its scenario as it is (the simulation's own lights, the firmware's readings); the
tiled scenario of several holds no lights (a lamp must not shine across tables); :class:`Arena`
computes the ambient readings with the project's :class:`~khsim.sim.sensors.ambient.AmbientSensors`
on table-frame poses, casting each sensor's ray to its own table's lamp in the shared
world (so robots and obstacles occlude it as in the single-table simulation).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from khsim.base.body import BODY_RADIUS_MM, CONTROL_DT, IR_COUNT
from khsim.base.errors import KhsimError
from khsim.sim._pybullet import pb
from khsim.sim.scenario import Obstacle, Scenario
from khsim.sim.sensors import (
    EXACT_MARGIN_MM,
    LIGHT_OUTWARD,
    kernels,
    obstacle_edges,
    obstacle_heights,
)
from khsim.sim.sensors.ambient import AmbientSensors
from khsim.sim.simulation import Simulation
from khsim.sim.world import MM_PER_UNIT, ROBOT_Z_MM, WALL_HEIGHT_MM

TILE_WALL_MM = 100.0  # the wall between neighbouring tables (thicker than an IR ray's reach)
CONTACT_MM = 0.5  # a gap this small counts as contact (PyBullet's collision margin)


class ArenaError(KhsimError):
    """Tables that cannot share one world (different sizes or lights, none)."""


def tile_grid(n: int) -> tuple[int, int]:
    """Columns and rows for ``n`` tables: as square as possible."""
    cols = max(1, math.ceil(math.sqrt(n)))
    return cols, max(1, math.ceil(n / cols))


def tile_offsets(n: int, width: float, height: float) -> NDArray[np.float64]:
    """Lower-left corner ``(n, 2)`` of each table in the shared world (mm)."""
    cols, _ = tile_grid(n)
    k = np.arange(n)
    return np.column_stack(
        ((k % cols) * (width + TILE_WALL_MM), (k // cols) * (height + TILE_WALL_MM))
    ).astype(float)


def _rectangle(x0: float, y0: float, x1: float, y1: float) -> Obstacle:
    return Obstacle(((x0, y0), (x1, y0), (x1, y1), (x0, y1)), WALL_HEIGHT_MM)


def tile_scenario(tiles: list[Scenario]) -> tuple[Scenario, NDArray[np.float64]]:
    """One scenario holding every table of ``tiles`` side by side, and their offsets."""
    if not tiles:
        raise ArenaError("no tables to lay out")
    w, h = tiles[0].width, tiles[0].height
    for t in tiles:
        if (t.width, t.height) != (w, h):
            raise ArenaError(f"tables of one world must share a size: {t.width}x{t.height}")
    if len(tiles) == 1:
        return tiles[0], np.zeros((1, 2))
    if any(t.objects for t in tiles):
        raise ArenaError("tables with objects cannot share a world: one table each")
    offsets = tile_offsets(len(tiles), w, h)
    cols, rows = tile_grid(len(tiles))
    width = cols * w + (cols - 1) * TILE_WALL_MM
    height = rows * h + (rows - 1) * TILE_WALL_MM
    obstacles: list[Obstacle] = []
    robots = []
    for t, (dx, dy) in zip(tiles, offsets.tolist(), strict=True):
        obstacles += [
            Obstacle(tuple((x + dx, y + dy) for x, y in o.polygon), o.height) for o in t.obstacles
        ]
        robots += [
            replace(
                r,
                start=(r.start[0] + dx, r.start[1] + dy, r.start[2]),
                goal=None if r.goal is None else (r.goal[0] + dx, r.goal[1] + dy),
            )
            for r in t.robots
        ]
    for c in range(1, cols):
        x = c * (w + TILE_WALL_MM)
        obstacles.append(_rectangle(x - TILE_WALL_MM, 0.0, x, height))
    for r in range(1, rows):
        y = r * (h + TILE_WALL_MM)
        obstacles.append(_rectangle(0.0, y - TILE_WALL_MM, width, y))
    if cols * rows > len(tiles):  # the empty places of the last row: walled off whole
        x0 = float(offsets[-1, 0] + w)
        y0 = float(offsets[-1, 1])
        obstacles.append(_rectangle(x0, y0, width, y0 + h))
    name = f"{tiles[0].name}-x{len(tiles)}"
    return (
        Scenario(name, width, height, tuple(obstacles), tuple(robots), (), source="<tiled>"),
        offsets,
    )


def tile_edges(tiles: list[Scenario]) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray]:
    """Each table's obstacle boundaries in its own frame, for
    :func:`khsim.sim.sensors.kernels.light_ray_verdicts`: every table's range of boxes
    ``(T, 2)``, the table's size, and the edges, boxes and heights of all (tables with
    the same obstacles share them)."""
    edges, boxes, heights, ranges, seen = [], [], [], [], {}
    for t in tiles:
        if t.obstacles not in seen:
            e, b = obstacle_edges(t)
            b = b.copy()
            b[:, 4:] += sum(len(x) for x in edges)  # edge ranges into the joined edges
            first = sum(len(x) for x in boxes)
            seen[t.obstacles] = (first, first + len(b))
            edges.append(e)
            boxes.append(b)
            heights.append(obstacle_heights(t))
        ranges.append(seen[t.obstacles])
    size = np.array([tiles[0].width, tiles[0].height])
    return (
        np.array(ranges, np.int64).reshape(-1, 2),
        size,
        np.concatenate(edges).reshape(-1, 4),
        np.concatenate(boxes).reshape(-1, 6),
        np.concatenate(heights),
    )


class Arena:
    """``tiles`` (tables of one size, with the same lights) stepped in one world.

    Robot ``k`` of the world is robot ``k - first[t]`` of table ``t = table_of[k]``.
    Poses cross this class in each table's own frame (mm, rad). Sensing is on demand
    (``sense()``), once per control period: the readings the 20 ms sensing of the
    firmware's world gives at that instant.
    """

    def __init__(
        self,
        tiles: list[Scenario],
        seed: int,
        *,
        control_period: float = 0.1,
        slip_std: float = 0.0,
    ) -> None:
        lights = tiles[0].lights
        if any(t.lights != lights for t in tiles):
            raise ArenaError("tables of one world must have the same lights")
        ticks = round(control_period / CONTROL_DT)
        if ticks < 1 or abs(ticks * CONTROL_DT - control_period) > 1e-9:
            raise ArenaError(
                f"control period must be a whole number of 10 ms ticks, not {control_period}"
            )
        self.tiles = list(tiles)
        self.ticks = ticks
        self.control_period = ticks * CONTROL_DT
        scenario, self.offsets = tile_scenario(self.tiles)
        self.scenario = scenario
        counts = [len(t.robots) for t in tiles]
        self.table_of = np.repeat(np.arange(len(tiles)), counts)
        self.first = np.concatenate(([0], np.cumsum(counts)[:-1])).astype(np.int64)
        self.n = int(sum(counts))
        amb_seed, sim_seed = np.random.SeedSequence(seed).spawn(2)
        self.sim = Simulation(
            scenario, seed=int(sim_seed.generate_state(1)[0]), sensing=False, slip_std=slip_std
        )
        self.shift = np.zeros((self.n, 3))  # each robot's table offset: world = table + shift
        self.shift[:, :2] = self.offsets[self.table_of]
        self._ambient = AmbientSensors(self.n, lights, ROBOT_Z_MM, np.random.default_rng(amb_seed))
        self._ray_shift = np.repeat(self.shift, self._ambient.rays_per_robot, axis=0)
        self._ray_shift[:, 2] = 0.0  # each light ray's table offset (world = table + shift)
        self._body_robot = {b: i for i, b in enumerate(self.sim.world.robot_ids)}
        none = np.zeros((self.n, IR_COUNT), np.int64)
        self.last_readings: tuple[NDArray, NDArray] = (none, none)
        self._robot_body = set(self._body_robot)
        self._movers = bool(self.sim.world.grippers) or self.sim.world.objects is not None
        self._light_geometry = tile_edges(self.tiles)

    # ----------------------------------------------------------------- state
    def poses(self) -> NDArray[np.float64]:
        """Every robot's pose ``(n, 3)`` in its table's frame."""
        return self.sim.poses() - self.shift

    def place(self, k: int, x_mm: float, y_mm: float, heading_rad: float) -> None:
        """Teleport robot ``k`` (table frame), stopped."""
        dx, dy = self.offsets[self.table_of[k]].tolist()
        self.sim.robots[k].place(x_mm + dx, y_mm + dy, heading_rad)
        self.sim.robots[k].set_wheel_speeds(0.0, 0.0)

    def encoders(self) -> NDArray[np.int64]:
        return self.sim.encoders_array()

    def wheel_speeds(self) -> NDArray[np.float64]:
        return self.sim.wheel_speeds_array()

    # ----------------------------------------------------------------- stepping
    def step(self, speeds_mm_s: NDArray) -> None:
        """Command every robot's wheel speeds ``(n, 2)`` and run one control period."""
        self.sim.set_wheel_speeds_array(speeds_mm_s)
        self.sim.step_ticks(self.ticks)  # = step(control_period), bit for bit

    def sense(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Proximity and ambient readings ``(n, 8)`` now (0..1023, as the firmware
        reports); kept as ``last_readings`` (what a recording of the env writes)."""
        prox = self.sim.proximity_array()
        if len(self.tiles) == 1:  # the simulation's own lights: the firmware's readings
            amb = self.sim.ambient_array()
        elif not self._ambient.rays_per_robot:
            amb = self._ambient.noise.next()[1].copy()
        else:
            amb = self._sense_ambient()
        self.last_readings = prox, amb
        return prox, amb

    def _sense_ambient(self) -> NDArray[np.int64]:
        local = self.poses()
        noise = self._ambient.noise.next()[0]
        lit, start, end, geometry = self._ambient.lit_rays_and_geometry(local)
        fractions = np.ones(self.n * self._ambient.rays_per_robot)
        if len(lit) and not self._movers:  # rays decided without a cast are not cast
            cast, blocked = kernels.light_ray_verdicts(
                start,
                end,
                lit // self._ambient.rays_per_robot,
                local,
                self.table_of,
                *self._light_geometry,
                EXACT_MARGIN_MM,
                BODY_RADIUS_MM,
                LIGHT_OUTWARD,
            )
            fractions[lit[blocked]] = 0.0
            lit, start, end = lit[cast], start[cast], end[cast]
        if len(lit):
            shift = self._ray_shift[lit]
            fractions[lit] = self.sim.world.ray_fractions(start + shift, end + shift)
        return self._ambient.readings(local, fractions, geometry, noise)

    def contacts(self) -> NDArray[np.bool_]:
        """Which robots touch a wall, an obstacle or another robot now (within
        ``CONTACT_MM``), from PyBullet's contact points of the last step."""
        out = np.zeros(self.n, dtype=bool)
        limit = CONTACT_MM / MM_PER_UNIT
        for p in pb.getContactPoints(physicsClientId=self.sim.world.client):
            if p[8] < limit:
                for body in (p[1], p[2]):
                    k = self._body_robot.get(body)
                    if k is not None:
                        out[k] = True
        return out

    def close(self) -> None:
        self.sim.close()


__all__ = ["Arena", "ArenaError", "IR_COUNT", "TILE_WALL_MM", "tile_scenario", "tile_offsets"]
