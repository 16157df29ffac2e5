"""The IR proximity response, fitted to real Khepera II measurements.

Data: ``khsim/data/khepera2_ir_calibration.jsonl`` (a verbatim copy of
``shared/data/khepera2_ir_calibration.jsonl``): for each of 3 days and each of the 8
sensors, the reading with a flat white wall 0, 10, ..., 90 mm straight in front of it.

Model of one ray that hits something ``x`` mm from the sensor (``R`` = ray reach)::

    h(x) = a * ((x + c) ** -p - (R + c) ** -p)      for x < R, else 0

A sensor casts a small fan of rays; its noise-free reading is
``gain * (floor + sum_i w_i h(x_i) / sum_i w_i)``, saturating at 1020. The fit finds
``floor, a, c, p`` per sensor so that this fan reading for a perpendicular wall matches
the mean of the 3 days. ``noise_std`` (reading noise) and ``gain_spread`` (relative
day-to-day drift, used as a per-robot, per-sensor gain) are estimated from the same data.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from khsim.body import IR_COUNT

SATURATION = 1020.0  # the data's maximum: 10-bit readings in steps of 4
STEP = 4  # readings come in steps of 4
DATA_FILE = "khepera2_ir_calibration.jsonl"
DATA_STEP_MM = 10.0


def load_calibration_data(path: str | Path | None = None) -> NDArray[np.float64]:
    """Readings as a ``(days, 8, distances)`` array; distance index j means j * 10 mm.

    Days whose lists are shorter than the longest are padded with NaN.
    """
    if path is None:
        text = resources.files("khsim").joinpath("data", DATA_FILE).read_text()
    else:
        text = Path(path).read_text()
    days = [json.loads(line) for line in text.splitlines() if line.strip()]
    days.sort(key=lambda d: d["day"])
    n = max(len(d[f"sensor{k}"]) for d in days for k in range(IR_COUNT))
    out = np.full((len(days), IR_COUNT, n), np.nan)
    for i, day in enumerate(days):
        for k in range(IR_COUNT):
            values = day[f"sensor{k}"]
            out[i, k, : len(values)] = values
    return out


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
    gain_spread: float  # relative std of a sensor's curve from day to day
    fit_rms: NDArray[np.float64]  # RMS(model - mean of days), reading units, per sensor
    day_std: NDArray[np.float64]  # RMS over distances of the std across days, per sensor

    def wall_reading(self, distance_mm: ArrayLike) -> NDArray[np.float64]:
        """Noise-free, unquantised reading of each sensor for a perpendicular wall.

        Returns ``(8, len(distance_mm))``.
        """
        d = np.atleast_1d(np.asarray(distance_mm, dtype=float))
        return np.stack(
            [
                _fan_wall(
                    d,
                    self.floor[k],
                    self.amplitude[k],
                    self.offset_mm[k],
                    self.power[k],
                    self.reach_mm,
                    self.fan_angles_deg,
                    self.fan_weights,
                )
                for k in range(IR_COUNT)
            ]
        )


def _fan_wall(
    d: NDArray,
    floor: float,
    a: float,
    c: float,
    p: float,
    reach: float,
    angles_deg: tuple[float, ...],
    weights: tuple[float, ...],
) -> NDArray:
    """Fan reading for a perpendicular wall at distances ``d`` (saturated, not quantised)."""
    cos = np.cos(np.radians(np.asarray(angles_deg)))
    w = np.asarray(weights, dtype=float)
    x = d[:, None] / cos[None, :]
    h = ray_response(x, a, c, p, reach)
    return np.minimum(floor + (h * w).sum(axis=1) / w.sum(), SATURATION)


def _fit_sensor(
    d: NDArray, y: NDArray, reach: float, angles: tuple[float, ...], weights: tuple[float, ...]
) -> NDArray:
    from scipy.optimize import least_squares

    def residual(q: NDArray) -> NDArray:
        return _fan_wall(d, q[0], q[1], q[2], q[3], reach, angles, weights) - y

    floor0 = float(np.nanmin(y[-4:]))
    x0 = np.array([floor0, 3000.0, 5.0, 1.2])
    lo = np.array([0.0, 1.0, 0.2, 0.2])
    hi = np.array([400.0, 1e7, 60.0, 5.0])
    return least_squares(residual, x0, bounds=(lo, hi), x_scale="jac", max_nfev=5000).x


def _noise_std(data: NDArray) -> float:
    """Reading noise from the bumps of each day's curve where it is nearly flat (>= 40 mm).

    For a locally linear curve, ``x_j - (x_{j-1} + x_{j+1}) / 2`` has variance 1.5 sigma^2.
    """
    tail = data[:, :, 3:]
    e = tail[:, :, 1:-1] - 0.5 * (tail[:, :, :-2] + tail[:, :, 2:])
    return float(np.sqrt(np.nanmean(e**2) / 1.5))


def _gain_spread(data: NDArray) -> float:
    """Pooled relative std across days of the unsaturated readings."""
    unsat = np.where(data >= SATURATION, np.nan, data)[:, :, 1:]
    rel = np.nanstd(unsat, axis=0, ddof=1) / np.nanmean(unsat, axis=0)
    return float(np.sqrt(np.nanmean(rel**2)))


@lru_cache(maxsize=8)
def fit_ir_response(
    fan_angles_deg: tuple[float, ...], fan_weights: tuple[float, ...], reach_mm: float
) -> IRCalibration:
    """Fit the model to the shipped data for the given ray fan (cached; a few ms)."""
    data = load_calibration_data()
    mean = np.nanmean(data, axis=0)  # (8, distances)
    d = np.arange(mean.shape[1]) * DATA_STEP_MM
    params = np.array(
        [_fit_sensor(d, mean[k], reach_mm, fan_angles_deg, fan_weights) for k in range(IR_COUNT)]
    )
    model = np.array(
        [_fan_wall(d, *params[k], reach_mm, fan_angles_deg, fan_weights) for k in range(IR_COUNT)]
    )
    fit_rms = np.sqrt(np.nanmean((model - mean) ** 2, axis=1))
    day_std = np.sqrt(np.nanmean(np.nanstd(data, axis=0, ddof=1) ** 2, axis=1))
    return IRCalibration(
        floor=params[:, 0],
        amplitude=params[:, 1],
        offset_mm=params[:, 2],
        power=params[:, 3],
        reach_mm=float(reach_mm),
        fan_angles_deg=tuple(fan_angles_deg),
        fan_weights=tuple(fan_weights),
        noise_std=_noise_std(data),
        gain_spread=_gain_spread(data),
        fit_rms=fit_rms,
        day_std=day_std,
    )


def fit_table(cal: IRCalibration) -> str:
    """A markdown table of the fit error against the day-to-day spread, per sensor."""
    rows = [
        "| sensor | fit RMS (reading units) | day-to-day std (RMS over distances) | floor |",
        "|---|---|---|---|",
    ]
    for k in range(IR_COUNT):
        rows.append(f"| {k} | {cal.fit_rms[k]:.1f} | {cal.day_std[k]:.1f} | {cal.floor[k]:.0f} |")
    rows.append(
        f"\nnoise std {cal.noise_std:.1f}, per-robot gain spread {100 * cal.gain_spread:.1f} %"
    )
    return "\n".join(rows)
