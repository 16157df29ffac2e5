"""The robots' sensors: IR proximity (``ir``) and ambient light / ADC (``ambient``).

``SensorSuite.sense`` casts every robot's IR and light rays in one batched ray test per
sensing tick (PyBullet's ``rayTestBatch``, split only at its 16,383-ray limit). IR rays of
robots that have nothing within reach are not cast (``culling``): they would all miss, so
the readings are the same bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from khsim.body import BODY_RADIUS_MM
from khsim.scenario import Scenario
from khsim.sensors.ambient import AmbientSensors
from khsim.sensors.culling import NearbyFilter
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
        self._per_robot = self.ir.rays_per_robot

    def sense(self, poses: NDArray, ray_test: RayTest) -> tuple[NDArray, NDArray]:
        """Proximity ``(n, 8)`` and ambient ``(n, 8)`` readings for robot poses ``(n, 3)``."""
        n, k = len(poses), self._per_robot
        near = None if self._nearby is None else self._nearby.near(poses)
        if near is None or near.all():
            near = None
            start, end = self.ir.rays(poses)
        else:
            start, end = self.ir.rays(poses[near])
        m = len(start)
        if self.ambient.rays_per_robot:
            a_start, a_end = self.ambient.rays(poses)
            start = np.concatenate((start, a_start))
            end = np.concatenate((end, a_end))
        fractions = ray_test(start, end) if len(start) else np.ones(0)
        if near is None:
            ir_fractions = fractions[:m]
        else:
            ir_fractions = np.ones((n, k))
            ir_fractions[near] = fractions[:m].reshape(-1, k)
        prox = self.ir.readings(ir_fractions.reshape(-1))
        amb = self.ambient.readings(poses, fractions[m:])
        return prox, amb


__all__ = ["SensorSuite", "IRSensors", "AmbientSensors"]
