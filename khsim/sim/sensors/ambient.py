"""Ambient light (the same 8 sensors, passive) and the fixed ADC channels.

Each sensor sees each scenario light that no body occludes (one ray from the sensor to the
light, in the same ``rayTestBatch`` as the IR rays). The light reaching it is
``sum_j cos+(angle to light j) * (REF_MM / distance_j)^2`` and the reading falls from
``DARK`` (about 500, as the real robot reads in darkness) toward ``BRIGHT`` (about 50 next to
a lamp) as ``BRIGHT + (DARK - BRIGHT) / (1 + light)``. Noise ``NOISE_STD``, integer readings.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from khsim.base.body import BODY_RADIUS_MM, IR_COUNT, IR_DIRECTION_DEG, IR_POLAR_DEG
from khsim.sim.scenario import Light
from khsim.sim.sensors import kernels
from khsim.sim.sensors.noise import NoiseRows

DARK = 500.0
BRIGHT = 50.0
REF_MM = 150.0  # a lamp this far away, straight ahead, brings the reading half way down
NOISE_STD = 2.0
RAY_START_MM = 0.5
# numpy sums fewer than this many terms one after another (then pairwise): the compiled
# readings, which sum one after another, serve scenarios with fewer lights
_SEQUENTIAL_SUM = 8

# ADC channels 0..5 (10 bits over 0..4.096 V). Nothing is wired to the extension inputs
# of a bare robot; the values are fixed, plausible levels: 0 = battery monitor (about
# 7.6 V through a divider -> 3.8 V), 1 = regulated 5 V / 2, 2-5 floating near mid-scale.
ADC_VALUES = (950, 625, 512, 512, 510, 514)


def adc_value(channel: int) -> int:
    """The fixed reading of ADC ``channel`` (0..5); ``ValueError`` outside that range."""
    if not 0 <= int(channel) < len(ADC_VALUES):
        raise ValueError(f"ADC channel must be 0..{len(ADC_VALUES) - 1}, got {channel}")
    return ADC_VALUES[int(channel)]


class AmbientSensors:
    """Ambient light of ``n`` robots from the scenario's lights, all numpy."""

    def __init__(
        self, n: int, lights: tuple[Light, ...], z_mm: float, rng: np.random.Generator
    ) -> None:
        self.n = n
        self.noise = NoiseRows(rng, (n, IR_COUNT), self.dark)
        self._z = z_mm
        self._lights = np.array([(*lt.position, lt.height) for lt in lights], dtype=float)
        self._lights = self._lights.reshape(-1, 3)
        polar = np.radians(IR_POLAR_DEG)
        look = np.radians(IR_DIRECTION_DEG)
        self._points = BODY_RADIUS_MM * np.column_stack((np.cos(polar), np.sin(polar)))
        self._look = np.column_stack((np.cos(look), np.sin(look)))

    def kernel_geometry(self) -> tuple[NDArray, NDArray, NDArray, float]:
        """The sensors' points and axes (robot frame), the lights ``(m, 3)`` and the
        sensors' height: what :func:`khsim.sim.sensors.kernels.light_plan` takes."""
        return self._points, self._look, self._lights, self._z

    @property
    def compiled_readings(self) -> bool:
        """Whether the readings' compiled form serves these lights (some, and few enough
        that numpy sums them one after another)."""
        return 0 < len(self._lights) < _SEQUENTIAL_SUM

    @property
    def rays_per_robot(self) -> int:
        return IR_COUNT * len(self._lights)

    def _sensor_world(self, poses: NDArray) -> tuple[NDArray, NDArray]:
        """Sensor positions ``(n, 8, 2)`` and look directions ``(n, 8, 2)`` in the world."""
        c = np.cos(poses[:, 2])[:, None]
        s = np.sin(poses[:, 2])[:, None]
        px, py = self._points[:, 0], self._points[:, 1]
        lx, ly = self._look[:, 0], self._look[:, 1]
        pos = np.empty((len(poses), IR_COUNT, 2))
        pos[..., 0] = poses[:, :1] + c * px - s * py
        pos[..., 1] = poses[:, 1:2] + s * px + c * py
        look = np.empty((len(poses), IR_COUNT, 2))
        look[..., 0] = c * lx - s * ly
        look[..., 1] = s * lx + c * ly
        return pos, look

    def rays(self, poses: NDArray) -> tuple[NDArray, NDArray]:
        """Rays ``(n * 8 * lights, 3)`` from each sensor to each light."""
        return self._rays(poses, self._sensor_world(poses)[0])

    def rays_and_geometry(self, poses: NDArray) -> tuple[NDArray, NDArray, tuple]:
        """``rays(poses)`` and ``geometry(poses)`` together: the sensors' world positions,
        the sensor-to-light vectors and their lengths computed once (the vector from a
        ray's start to its light is the geometry's vector: the same arithmetic, so the
        same bits)."""
        if len(self._lights):  # the compiled kernel: the same arithmetic, one call
            start, end, dist, cos, _ = self._compiled_rays(poses)
            return start, end, (dist, cos)
        pos, look = self._sensor_world(poses)
        d, dist = self._to_lights(poses, pos)
        n, m = len(poses), len(self._lights)
        start = np.empty((n, IR_COUNT, m, 3))
        start[..., :2] = pos[:, :, None, :]
        start[..., 2] = self._z
        start = start + RAY_START_MM * d / dist[..., None]
        end = np.ascontiguousarray(np.broadcast_to(self._lights, (n, IR_COUNT, m, 3)))
        cos = np.einsum("nkmj,nkj->nkm", d[..., :2], look) / np.maximum(dist, 1e-9)
        return start.reshape(-1, 3), end.reshape(-1, 3), (dist, cos)

    def warm_up(self) -> None:
        """Compile the kernels now (or load them from numba's cache), not at the first
        sensing tick."""
        if self.compiled_readings:
            start, _, dist, cos, _ = self._compiled_rays(np.zeros((1, 3)))
            no_noise = np.zeros((1, IR_COUNT))
            kernels.ambient_readings(np.ones(len(start)), dist, cos, no_noise, 1.0, 1.0, 1.0, 1.0)

    def lit_rays_and_geometry(self, poses: NDArray) -> tuple[NDArray, NDArray, NDArray, tuple]:
        """The rays of sensors facing their light (flat indices into ``rays``, starts,
        ends) and the geometry: ``rays_and_geometry`` with the rays that need no cast
        (``cos <= 0``) left out."""
        if not len(self._lights):
            start, end, geometry = self.rays_and_geometry(poses)
            return np.zeros(0, np.int64), start, end, geometry
        start, end, dist, cos, lit = self._compiled_rays(poses)
        return lit, start[lit], end[lit], (dist, cos)

    def _compiled_rays(self, poses: NDArray) -> tuple:
        p = np.ascontiguousarray(poses, dtype=float)
        c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
        return kernels.ambient_rays(
            p, c, s, self._points, self._look, self._lights, self._z, RAY_START_MM
        )

    def _to_lights(self, poses: NDArray, pos: NDArray) -> tuple[NDArray, NDArray]:
        """Vectors ``(n, 8, lights, 3)`` from each sensor to each light, and their lengths."""
        n, m = len(poses), len(self._lights)
        d = np.empty((n, IR_COUNT, m, 3))
        d[..., :2] = self._lights[None, None, :, :2] - pos[:, :, None, :]
        d[..., 2] = self._lights[:, 2] - self._z
        return d, np.linalg.norm(d, axis=-1)

    def _rays(self, poses: NDArray, pos: NDArray) -> tuple[NDArray, NDArray]:
        n, m = len(poses), len(self._lights)
        end = np.broadcast_to(self._lights, (n, IR_COUNT, m, 3))
        start = np.empty((n, IR_COUNT, m, 3))
        start[..., :2] = pos[:, :, None, :]
        start[..., 2] = self._z
        d = end - start
        start = start + RAY_START_MM * d / np.linalg.norm(d, axis=-1, keepdims=True)
        return start.reshape(-1, 3), np.ascontiguousarray(end).reshape(-1, 3)

    def geometry(self, poses: NDArray) -> tuple[NDArray, NDArray]:
        """Distance and cosine of the angle off each sensor's axis, ``(n, 8, lights)``.
        A sensor facing away from a light (cos <= 0) gets nothing from it, blocked or not,
        so its ray need not be cast."""
        return self._geometry(poses, *self._sensor_world(poses))

    def _geometry(self, poses: NDArray, pos: NDArray, look: NDArray) -> tuple[NDArray, NDArray]:
        d, dist = self._to_lights(poses, pos)
        cos = np.einsum("nkmj,nkj->nkm", d[..., :2], look) / np.maximum(dist, 1e-9)
        return dist, cos

    def readings(
        self,
        poses: NDArray,
        fractions: NDArray,
        geometry: tuple[NDArray, NDArray] | None = None,
        noise: NDArray | None = None,
    ) -> NDArray[np.int64]:
        """Readings ``(n, 8)``; ``fractions`` are the light rays' hit fractions (any value
        for the rays of sensors facing away); ``geometry`` from :meth:`geometry`, if known;
        ``noise`` this period's ``(n, 8)`` standard normals (default: the next ones)."""
        n, m = len(poses), len(self._lights)
        if noise is None:
            noise = self.noise.next()[0]
        if self.compiled_readings and geometry is not None:
            f = np.ascontiguousarray(fractions, dtype=float).reshape(-1)
            args = (REF_MM, BRIGHT, DARK, NOISE_STD)
            return kernels.ambient_readings(f, *geometry, np.ascontiguousarray(noise), *args)
        light = np.zeros((n, IR_COUNT))
        if m:
            dist, cos = geometry if geometry is not None else self.geometry(poses)
            visible = fractions.reshape(n, IR_COUNT, m) >= 1.0
            light = (visible * np.maximum(cos, 0.0) * (REF_MM / np.maximum(dist, 1.0)) ** 2).sum(-1)
        return self._quantise(BRIGHT + (DARK - BRIGHT) / (1.0 + light) + NOISE_STD * noise)

    @staticmethod
    def dark(noise: NDArray) -> NDArray[np.int64]:
        """Readings of sensors that see no light, for standard normals ``noise``."""
        return AmbientSensors._quantise(BRIGHT + (DARK - BRIGHT) / (1.0 + 0.0) + NOISE_STD * noise)

    @staticmethod
    def _quantise(value: NDArray) -> NDArray[np.int64]:
        return np.minimum(np.maximum(np.rint(value), 0.0), 1023.0).astype(np.int64)
