"""The robots' sensors: IR proximity (``ir``) and ambient light / ADC (``ambient``).

``SensorSuite.sense`` casts the IR and light rays of every robot in batched ray tests per
sensing tick (PyBullet's ``rayTestBatch``, split only at its 16,383-ray limit). Only
rays that can hit something are cast (``culling``), and rays that cannot reach a robot
are cast against the static bodies only (``World.static_ray_fractions``): the readings
are the same bit for bit. A robot with nothing within ray reach costs nothing beyond its
noise: its readings come precomputed with the noise block (``noise``). Up to
``SMALL_NEAR`` robots with something near (in fleets of up to ``SMALL_FLEET_SENSE``) are
handled on Python floats (``small``), more with numpy (``fleet``); both compute the same
model operation for operation (docs/world.md).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from khsim.body import IR_COUNT
from khsim.scenario import Scenario
from khsim.sensors.ambient import AmbientSensors
from khsim.sensors.contact import StartInside
from khsim.sensors.culling import Nearby, NearbyFilter, StaticField
from khsim.sensors.fleet import ArrayFleetIR, RayCaster, RayTest
from khsim.sensors.ir import FAN, IRSensors
from khsim.sensors.small import SMALL_FLEET_SENSE, SMALL_NEAR, SmallFleetIR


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

    ``cull=False`` casts every ray of every robot (for tests that check the culling
    changes nothing).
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
        self.ir = IRSensors(n, z_mm, ir_rng, gain_rng)
        self.ambient = AmbientSensors(n, scenario.lights, z_mm, ambient_rng)
        self.cull = bool(cull)
        self.field = StaticField(scenario)
        self._nearby = NearbyFilter(self.field)
        inside = StartInside(scenario)
        self._array = ArrayFleetIR(self.ir, self.field, inside, z_mm, self.cull)
        self._small = None
        if self.cull and n <= SMALL_FLEET_SENSE and not self.ambient.rays_per_robot:
            self._small = SmallFleetIR(self.ir, self._nearby, inside, z_mm)
        self.last_cast = 0  # IR rays cast at the last sensing tick (the rest were culled)

    def sense(self, poses: NDArray, rays: RayCaster | RayTest) -> tuple[NDArray, NDArray]:
        """Proximity ``(n, 8)`` and ambient ``(n, 8)`` readings for robot poses ``(n, 3)``,
        casting with ``rays`` (a ``World``, or one ray-test function for every ray).

        The arrays may be read-only views; copy them before changing them.
        """
        caster = as_caster(rays)
        ir_noise, prox = self.ir.noise.next()
        amb_noise, amb = self.ambient.noise.next()
        if self._small is not None:
            rows = poses.tolist()
            near = self._small.near(rows)
            if not near:
                self.last_cast = 0
                return prox, amb
            if len(near) <= SMALL_NEAR:
                prox, self.last_cast = self._small.sense(rows, near, caster, ir_noise, prox)
                return prox, amb
            nearby = self._small.nearby(near, rows)
        elif self.cull:
            nearby = self._nearby.near(poses)
        else:
            nearby = self._everything()
        lit, light_start, light_end, geometry = self._light_rays(poses)
        if not len(nearby.robots) and not len(lit):
            self.last_cast = 0
            return prox, amb
        flat, to_robot, ends = self._array.rays(poses, nearby)
        f, light, self.last_cast = self._array.cast(
            caster, poses, nearby, flat, to_robot, ends, (light_start, light_end)
        )
        prox = self._array.readings(nearby, flat, f, ir_noise, prox)
        if self.ambient.rays_per_robot:
            lights = np.ones(self.n * self.ambient.rays_per_robot)
            lights[lit] = light
            amb = self.ambient.readings(poses, lights, geometry, amb_noise)
        return prox, amb

    def _everything(self) -> Nearby:
        every = np.ones(self.n, dtype=bool)
        pairs = np.nonzero(~np.eye(self.n, dtype=bool))
        return Nearby(np.arange(self.n), every, *pairs, every, every, *pairs, True)

    def _light_rays(self, poses: NDArray) -> tuple[NDArray, NDArray, NDArray, tuple | None]:
        """The light rays to cast (flat indices, starts, ends) and the sensor-to-light
        geometry; a sensor facing away from a light casts no ray to it."""
        if not self.ambient.rays_per_robot:
            none = np.zeros((0, 3))
            return np.zeros(0, dtype=np.intp), none, none, None
        start, end = self.ambient.rays(poses)
        geometry = self.ambient.geometry(poses)
        if not self.cull:
            return np.arange(len(start)), start, end, geometry
        lit = np.flatnonzero(geometry[1].reshape(-1) > 0.0)
        return lit, start[lit], end[lit], geometry


__all__ = ["SensorSuite", "IRSensors", "AmbientSensors", "IR_COUNT", "FAN", "as_caster"]
