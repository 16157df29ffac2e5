"""The robots' sensors: IR proximity (``ir``) and ambient light / ADC (``ambient``).

``SensorSuite.sense`` casts every robot's IR and light rays in one batched ray test per
sensing tick (PyBullet's ``rayTestBatch``, split only at its 16,383-ray limit). IR rays of
robots that have nothing within reach, and single rays with nothing near them, are not
cast (``culling``): they would all miss, so the readings are the same bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from khsim.body import BODY_RADIUS_MM
from khsim.scenario import Scenario
from khsim.sensors.ambient import AmbientSensors
from khsim.sensors.culling import NearbyFilter, RayFilter
from khsim.sensors.ir import REACH_MM, IRSensors

RayTest = Callable[[NDArray, NDArray], NDArray]


class SensorSuite:
    """IR and ambient sensors of a scenario's ``n`` robots sharing one ray batch.

    ``cull=False`` casts every ray even for robots with nothing near (for tests that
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
        self.ir = IRSensors(n, z_mm, ir_rng, gain_rng)
        self.ambient = AmbientSensors(n, scenario.lights, z_mm, ambient_rng)
        self._nearby = NearbyFilter(scenario, BODY_RADIUS_MM + REACH_MM) if cull else None
        self._rays = RayFilter(scenario, 0.5 * self.ir.ray_length) if cull else None
        self._per_robot = self.ir.rays_per_robot
        self.last_cast = 0  # IR rays cast at the last sensing tick (the rest were culled)

    def sense(self, poses: NDArray, ray_test: RayTest) -> tuple[NDArray, NDArray]:
        """Proximity ``(n, 8)`` and ambient ``(n, 8)`` readings for robot poses ``(n, 3)``."""
        n, k = len(poses), self._per_robot
        robots = np.arange(n) if self._nearby is None else np.flatnonzero(self._nearby.near(poses))
        start, end = self.ir.rays(poses[robots])
        cast = None  # indices (into the rays of ``robots``) actually cast; None: all
        if self._rays is not None and len(start):
            mid = 0.5 * (start[:, :2] + end[:, :2])
            need = self._rays.needed(mid, np.repeat(robots, k), poses[:, :2])
            if not need.all():
                cast = np.flatnonzero(need)
                start, end = start[cast], end[cast]
        m = len(start)
        self.last_cast = m
        geometry = lit = None
        if self.ambient.rays_per_robot:
            a_start, a_end = self.ambient.rays(poses)
            if self._rays is not None:  # only sensors facing a light need its ray
                geometry = self.ambient.geometry(poses)
                lit = np.flatnonzero(geometry[1].reshape(-1) > 0.0)
                a_start, a_end = a_start[lit], a_end[lit]
            start = np.concatenate((start, a_start))
            end = np.concatenate((end, a_end))
        fractions = ray_test(start, end) if len(start) else np.ones(0)
        ir_robots = fractions[:m]
        if cast is not None:
            ir_robots = np.ones(len(robots) * k)
            ir_robots[cast] = fractions[:m]
        if len(robots) == n:
            ir_fractions = ir_robots.reshape(n, k)
        else:
            ir_fractions = np.ones((n, k))
            ir_fractions[robots] = ir_robots.reshape(-1, k)
        prox = self.ir.readings(ir_fractions.reshape(-1))
        amb_fractions = fractions[m:]
        if lit is not None:
            amb_fractions = np.ones(n * self.ambient.rays_per_robot)
            amb_fractions[lit] = fractions[m:]
        amb = self.ambient.readings(poses, amb_fractions, geometry)
        return prox, amb


__all__ = ["SensorSuite", "IRSensors", "AmbientSensors"]
