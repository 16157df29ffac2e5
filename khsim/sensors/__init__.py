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
from khsim.sensors.contact import StartInside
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
        self._inside = StartInside(scenario)
        self._per_robot = self.ir.rays_per_robot
        self.last_cast = 0  # IR rays cast at the last sensing tick (the rest were culled)

    def sense(self, poses: NDArray, ray_test: RayTest) -> tuple[NDArray, NDArray]:
        """Proximity ``(n, 8)`` and ambient ``(n, 8)`` readings for robot poses ``(n, 3)``."""
        ir_idx, ir_start, ir_end = self._ir_rays(poses)
        lit, light_start, light_end, geometry = self._light_rays(poses)
        m = len(ir_idx)
        self.last_cast = m
        if len(lit):
            ir_start = np.concatenate((ir_start, light_start))
            ir_end = np.concatenate((ir_end, light_end))
        fractions = ray_test(ir_start, ir_end) if len(ir_start) else np.ones(0)
        ir = np.ones(len(poses) * self._per_robot)  # a ray not cast is a miss
        ir[ir_idx] = fractions[:m]
        if m:  # a ray starting inside something hits it at its start
            owner = ir_idx // self._per_robot
            ir[ir_idx[self._inside.mask(ir_start[:m, :2], owner, poses[:, :2])]] = 0.0
        light = np.ones(len(poses) * self.ambient.rays_per_robot)
        light[lit] = fractions[m:]
        return self.ir.readings(ir), self.ambient.readings(poses, light, geometry)

    def _ir_rays(self, poses: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """The IR rays to cast: flat indices into all ``n * 8 * F`` rays, starts, ends."""
        k = self._per_robot
        if self._nearby is None:
            robots = np.arange(len(poses))
        else:
            robots = np.flatnonzero(self._nearby.near(poses))
        start, end = self.ir.rays(poses[robots] if len(robots) < len(poses) else poses)
        idx = (robots[:, None] * k + np.arange(k)).reshape(-1)
        if self._rays is not None and len(idx):
            mid = 0.5 * (start[:, :2] + end[:, :2])
            need = self._rays.needed(mid, np.repeat(robots, k), poses[:, :2])
            idx, start, end = idx[need], start[need], end[need]
        return idx, start, end

    def _light_rays(self, poses: NDArray) -> tuple[NDArray, NDArray, NDArray, tuple | None]:
        """The light rays to cast (flat indices, starts, ends) and the sensor-to-light
        geometry; a sensor facing away from a light casts no ray to it."""
        if not self.ambient.rays_per_robot:
            none = np.zeros((0, 3))
            return np.zeros(0, dtype=np.intp), none, none, None
        start, end = self.ambient.rays(poses)
        geometry = self.ambient.geometry(poses)
        if self._rays is None:
            return np.arange(len(start)), start, end, geometry
        lit = np.flatnonzero(geometry[1].reshape(-1) > 0.0)
        return lit, start[lit], end[lit], geometry


__all__ = ["SensorSuite", "IRSensors", "AmbientSensors"]
