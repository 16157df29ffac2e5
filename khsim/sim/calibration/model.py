"""The IR response model: one ray's response, a sensor's fan of rays, the fleet's expected
reading over the gain distribution and the noise, and the fitted parameters (``IRCalibration``).
The model and the fit are described in :mod:`khsim.sim.calibration`."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from khsim.base.body import IR_COUNT

SATURATION = 1020.0  # the data's maximum: 10-bit readings in steps of 4
STEP = 4  # readings come in steps of 4

# The IR sensors' optics as the fit models them; ``khsim.sim.sensors.ir`` casts exactly these
# rays (it imports them from here, so the two cannot drift apart).
FAN_ANGLES_DEG = (-15.0, 0.0, 15.0)  # ray directions relative to the sensor's axis


FAN_WEIGHTS = (0.5, 1.0, 0.5)  # the central ray counts most (the emitter's lobe)


REACH_MM = 100.0  # the response reaches its floor here (the data ends at 90 mm)


RAY_START_MM = 0.5  # rays start this far along their direction from the sensor point


GAIN_CLIP_SIGMA = 2.0  # per-robot gains: N(1, gain_spread) clipped at this many sigmas


GAIN_NODES = 32  # Gauss-Legendre nodes over the unclipped part of the gain distribution


NOISE_WINDOW = 8.0  # sigmas of reading noise summed exactly in expected_reading


def ray_response(
    x_mm: ArrayLike, amplitude: ArrayLike, offset_mm: ArrayLike, power: ArrayLike, reach_mm: float
) -> NDArray[np.float64]:
    """``h(x)`` above, broadcast over all arguments; ``x = inf`` (a miss) gives 0."""
    x = np.asarray(x_mm, dtype=float)
    c = np.asarray(offset_mm, dtype=float)
    p = np.asarray(power, dtype=float)
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        h = np.asarray(amplitude) * ((x + c) ** -p - (reach_mm + c) ** -p)
    return np.where(x < reach_mm, np.maximum(h, 0.0), 0.0)


@dataclass(frozen=True)
class IRCalibration:
    """Fitted IR response parameters, per sensor (arrays of 8), and the fit's quality."""

    floor: NDArray[np.float64]
    amplitude: NDArray[np.float64]
    offset_mm: NDArray[np.float64]
    power: NDArray[np.float64]
    reach_mm: float
    fan_angles_deg: tuple[float, ...]
    fan_weights: tuple[float, ...]
    noise_std: float  # reading units, before quantisation
    gain_spread: NDArray[np.float64]  # per sensor: relative std of its gain from day to day
    fit_rms: NDArray[np.float64]  # RMS(fleet reading - mean of days), reading units, per sensor
    day_std: NDArray[np.float64]  # RMS over distances of the std across days, per sensor

    def model(self, distance_mm: ArrayLike) -> NDArray[np.float64]:
        """Noise-free, unclipped reading ``m`` of each sensor with gain 1 for a perpendicular
        wall (what a robot's gain multiplies). Returns ``(8, len(distance_mm))``."""
        d = np.atleast_1d(np.asarray(distance_mm, dtype=float))
        return np.stack([self._sensor_model(k, d) for k in range(IR_COUNT)])

    def wall_reading(self, distance_mm: ArrayLike) -> NDArray[np.float64]:
        """``model`` clipped at 1020: a gain-1 sensor's noise-free, unquantised reading."""
        return np.minimum(self.model(distance_mm), SATURATION)

    def fleet_reading(self, distance_mm: ArrayLike) -> NDArray[np.float64]:
        """Expected reading of the simulated fleet for a perpendicular wall: the mean over
        the gain distribution and the noise of the quantised, clipped reading ``(8, n)``."""
        m = self.model(distance_mm)
        return np.stack(
            [expected_reading(m[k], self.gain_spread[k], self.noise_std) for k in range(IR_COUNT)]
        )

    def _sensor_model(self, k: int, d: NDArray) -> NDArray:
        q = (self.floor[k], self.amplitude[k], self.offset_mm[k], self.power[k])
        return fan_wall(d, *q, self.reach_mm, self.fan_angles_deg, self.fan_weights)


def fan_distances(d: NDArray, angles_deg: tuple[float, ...]) -> NDArray:
    """Hit distance of each fan ray for a perpendicular wall at ``d`` mm, ``(len(d), F)``,
    as the simulation reports it: a ray whose start lies at or beyond the wall hits at its
    start (``RAY_START_MM``)."""
    cos = np.cos(np.radians(np.asarray(angles_deg)))
    return np.maximum(d[:, None] / cos[None, :], RAY_START_MM)


def fan_wall(
    d: NDArray,
    floor: float,
    a: float,
    c: float,
    p: float,
    reach: float,
    angles_deg: tuple[float, ...],
    weights: tuple[float, ...],
) -> NDArray:
    """Noise-free, unclipped fan reading ``m`` for a perpendicular wall at distances ``d``."""
    w = np.asarray(weights, dtype=float)
    h = ray_response(fan_distances(d, angles_deg), a, c, p, reach)
    return floor + (h * w).sum(axis=1) / w.sum()


@lru_cache(maxsize=64)
def gain_quadrature(spread: float) -> tuple[NDArray, NDArray]:
    """Nodes and weights for a mean over the simulation's gain ``1 + spread * clip(z, -2, 2)``,
    ``z ~ N(0, 1)``: Gauss-Legendre over ``(-2, 2)`` plus the two clipped ends (cached;
    the arrays are read-only)."""
    z, wz = np.polynomial.legendre.leggauss(GAIN_NODES)
    z, wz = GAIN_CLIP_SIGMA * z, GAIN_CLIP_SIGMA * wz
    wz = wz * np.exp(-0.5 * z**2) / np.sqrt(2.0 * np.pi)
    from scipy.special import ndtr  # half a second to import: only when fitting

    tail = float(ndtr(-GAIN_CLIP_SIGMA))
    g = 1.0 + spread * np.concatenate((z, [-GAIN_CLIP_SIGMA, GAIN_CLIP_SIGMA]))
    w = np.concatenate((wz, [tail, tail]))
    w /= w.sum()
    g.flags.writeable = w.flags.writeable = False
    return g, w


def expected_reading(model: ArrayLike, spread: float, noise_std: float) -> NDArray[np.float64]:
    """Mean reading of robots whose sensor reads ``gain * model + noise``, quantised down to
    steps of 4 and clipped to 0..1020, over the gain distribution and Gaussian noise.

    For one robot, ``floor(clip(v) / 4) * 4 = 4 * #{j = 1..255 : v >= 4 j}``, so its mean is
    ``4 * sum_j Phi((gain * model - 4 j) / noise_std)``: exact and smooth in the model. Only
    the levels within ``NOISE_WINDOW`` sigmas of ``gain * model`` are summed; the rest count
    as 0 or 1 (an error below 1e-12 reading units).
    """
    from scipy.special import ndtr

    g, w = gain_quadrature(spread)
    mu = np.asarray(model, dtype=float)[..., None] * g
    top = round(SATURATION / STEP)
    below = np.clip(np.floor((mu - NOISE_WINDOW * noise_std) / STEP), 0, top)  # all Phi = 1
    span = int(np.ceil(2 * NOISE_WINDOW * noise_std / STEP)) + 2
    j = below[..., None] + np.arange(1, span + 1)
    phi = ndtr((mu[..., None] - STEP * j) / noise_std)
    q = STEP * (below + np.where(j <= top, phi, 0.0).sum(axis=-1))
    return q @ w
