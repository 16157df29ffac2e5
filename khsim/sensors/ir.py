"""IR proximity sensors: a fan of rays per sensor, the calibrated response, noise.

Geometry: sensor k sits on the body rim at polar angle ``IR_POLAR_DEG[k]`` and looks
along ``IR_DIRECTION_DEG[k]`` (``khsim.body``), at the body's mid-height. It casts
``len(FAN_ANGLES_DEG)`` rays spread around its direction; each ray starts
``RAY_START_MM`` outside the rim (so it never hits its own robot) and reaches
``REACH_MM`` from the sensor. All arrays are built for the whole fleet at once.

Response: ``khsim.calibration`` (fitted to the real Khepera II data), times a per-robot,
per-sensor gain drawn once from that sensor's day-to-day spread in the data, plus
Gaussian noise, quantised to steps of 4 and clipped to 0..1020 (the gain acts before the
clip, so a sensor saturates at contact on every robot where the data always did). The ray
geometry (fan, reach, start) is defined in ``khsim.calibration``, which the fit is for.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from khsim.body import BODY_RADIUS_MM, IR_COUNT, IR_DIRECTION_DEG, IR_POLAR_DEG
from khsim.calibration import (
    FAN_ANGLES_DEG,
    FAN_WEIGHTS,
    RAY_START_MM,
    REACH_MM,
    SATURATION,
    STEP,
    IRCalibration,
    fit_ir_response,
    ray_response,
)


def calibration() -> IRCalibration:
    """The fitted response for this module's ray fan (cached)."""
    return fit_ir_response(FAN_ANGLES_DEG, FAN_WEIGHTS, REACH_MM)


def _sensor_frame() -> tuple[NDArray, NDArray]:
    """Sensor points ``(8, 2)`` and ray unit directions ``(8, F, 2)`` in the robot frame."""
    polar = np.radians(IR_POLAR_DEG)
    points = BODY_RADIUS_MM * np.column_stack((np.cos(polar), np.sin(polar)))
    angles = np.radians(np.asarray(IR_DIRECTION_DEG))[:, None] + np.radians(FAN_ANGLES_DEG)[None]
    dirs = np.stack((np.cos(angles), np.sin(angles)), axis=-1)
    return points, dirs


class IRSensors:
    """IR proximity of ``n`` robots: ray geometry in, readings out, all numpy."""

    def __init__(
        self, n: int, z_mm: float, noise_rng: np.random.Generator, gain_rng: np.random.Generator
    ) -> None:
        self.n = n
        self.cal = calibration()
        self._rng = noise_rng
        points, dirs = _sensor_frame()
        f = dirs.shape[1]
        # Per ray (8 * F of them): origin and direction in the robot frame.
        self._origin = np.repeat(points, f, axis=0) + RAY_START_MM * dirs.reshape(-1, 2)
        self._dir = dirs.reshape(-1, 2)
        self._length = REACH_MM - RAY_START_MM
        # The same as complex numbers x + iy, for the whole-fleet transform in ``rays``.
        self._start_c = self._origin @ (1.0, 1j)
        self._end_c = self._start_c + self._length * (self._dir @ (1.0, 1j))
        self._z = z_mm
        self._weights = np.asarray(FAN_WEIGHTS) / np.sum(FAN_WEIGHTS)
        cal = self.cal
        self._a = cal.amplitude
        self._c = cal.offset_mm
        self._neg_p = -cal.power
        self._tail = self._a * (REACH_MM + self._c) ** self._neg_p
        self._ray_sensor = np.repeat(np.arange(IR_COUNT), f)  # ray index in a robot -> sensor
        # Per-robot, per-sensor gain: how far this robot's sensor drifts from the data
        # (that sensor's day-to-day spread in the data, clipped at 2 sigma).
        z = np.clip(gain_rng.standard_normal((n, IR_COUNT)), -2.0, 2.0)
        self.gain = 1.0 + cal.gain_spread * z

    @property
    def ray_length(self) -> float:
        """Length of every IR ray (mm), from its start to its end."""
        return self._length

    @property
    def rays_per_robot(self) -> int:
        return len(self._dir)

    def rays(self, poses: NDArray) -> tuple[NDArray, NDArray]:
        """Ray origins and ends ``(n * 8 * F, 3)`` in mm for robot poses ``(n, 3)``.

        Complex arithmetic: a robot-frame point ``p`` is at ``centre + e^(i heading) p``.
        """
        centre = (poses[:, 0] + 1j * poses[:, 1])[:, None]
        turn = np.exp(1j * poses[:, 2])[:, None]
        return self._points3(centre + turn * self._start_c), self._points3(
            centre + turn * self._end_c
        )

    def _points3(self, xy: NDArray[np.complex128]) -> NDArray[np.float64]:
        """``(m, 3)`` points at the sensors' height from complex x + iy."""
        out = np.empty((xy.size, 3))
        out[:, :2] = xy.reshape(-1, 1).view(np.float64)
        out[:, 2] = self._z
        return out

    def readings(self, fractions: NDArray) -> NDArray[np.int64]:
        """Readings ``(n, 8)`` from the rays' hit fractions (1.0 = nothing hit)."""
        h = np.zeros(fractions.size)
        hit = np.flatnonzero(fractions < 1.0)  # the response is 0 for rays that hit nothing
        if hit.size:
            sensor = self._ray_sensor[hit % self.rays_per_robot]
            x = RAY_START_MM + fractions[hit] * self._length
            h[hit] = np.maximum(
                self._a[sensor] * (x + self._c[sensor]) ** self._neg_p[sensor] - self._tail[sensor],
                0.0,
            )
        value = self.cal.floor + h.reshape(self.n, IR_COUNT, -1) @ self._weights
        return self.quantise(
            value * self.gain + self.cal.noise_std * self._rng.standard_normal(value.shape)
        )

    @staticmethod
    def quantise(value: NDArray) -> NDArray[np.int64]:
        """Steps of 4, clipped to 0..1020, as the real sensors report."""
        q = np.floor(np.clip(value, 0.0, SATURATION) / STEP) * STEP
        return q.astype(np.int64)


__all__ = [
    "IRSensors",
    "calibration",
    "ray_response",
    "FAN_ANGLES_DEG",
    "FAN_WEIGHTS",
    "REACH_MM",
    "RAY_START_MM",
]
