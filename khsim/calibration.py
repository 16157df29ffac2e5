"""The IR proximity response, fitted to real Khepera II measurements.

Data: ``khsim/data/khepera2_ir_calibration.jsonl`` (real Khepera II measurements, see
``docs/world.md``): for each of 3 days and each of the 8
sensors, the reading with a flat white wall 0, 10, ..., 90 mm straight in front of it.

Model of one ray that hits something ``x`` mm from the sensor (``R`` = ray reach)::

    h(x) = a * ((x + c) ** -p - (R + c) ** -p)      for x < R, else 0

A sensor casts a small fan of rays; its noise-free reading is
``gain * (floor + sum_i w_i h(x_i) / sum_i w_i)``, saturating at 1020. The fit finds
``floor, a, c, p`` per sensor so that this fan reading for a perpendicular wall matches
the mean of the 3 days. ``noise_std`` (reading noise) and ``gain_spread`` (relative
day-to-day drift, used as a per-robot, per-sensor gain) are estimated from the same data.

Stored fit: the fit takes about a second, so its result for the default ray fan ships as
``khsim/data/ir_fit.json``. ``fit_ir_response`` uses it when its key (a sha256 over the
data file's bytes, the fan, ``FIT_MODEL_VERSION`` and the numpy/scipy versions) matches,
and fits live otherwise; floats are stored as shortest round-trip reprs, so the stored
result is bit-identical to a live fit. After changing the data, the default fan, or the
fitting code (then bump ``FIT_MODEL_VERSION``), regenerate it with::

    python -m khsim.calibration --write-fit
"""

from __future__ import annotations

import argparse
import hashlib
import json
from dataclasses import dataclass, fields
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np
import scipy
from numpy.typing import ArrayLike, NDArray

from khsim.body import IR_COUNT

SATURATION = 1020.0  # the data's maximum: 10-bit readings in steps of 4
STEP = 4  # readings come in steps of 4
DATA_FILE = "khepera2_ir_calibration.jsonl"
DATA_STEP_MM = 10.0
FIT_FILE = "ir_fit.json"
# Bump when the model or the fitting code changes the fitted result (it is in the key).
FIT_MODEL_VERSION = 1
FIT_FORMAT = 1  # layout of FIT_FILE


def load_calibration_data(path: str | Path | None = None) -> NDArray[np.float64]:
    """Readings as a ``(days, 8, distances)`` array; distance index j means j * 10 mm.

    Days whose lists are shorter than the longest are padded with NaN.
    """
    raw = shipped_data_bytes() if path is None else Path(path).read_bytes()
    return parse_calibration_data(raw)


def shipped_data_bytes() -> bytes:
    """The bytes of the shipped calibration data file (what the fit key hashes)."""
    return resources.files("khsim").joinpath("data", DATA_FILE).read_bytes()


def parse_calibration_data(raw: bytes) -> NDArray[np.float64]:
    """``load_calibration_data`` for the bytes of a JSON-lines data file."""
    days = [json.loads(line) for line in raw.decode().splitlines() if line.strip()]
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
    """The model fitted to the shipped data for the given ray fan (cached per process).

    The stored fit (``FIT_FILE``) when its key matches, else a live fit (about a second).
    """
    return calibrate(fan_angles_deg, fan_weights, reach_mm, shipped_data_bytes())[0]


def calibrate(
    fan_angles_deg: tuple[float, ...],
    fan_weights: tuple[float, ...],
    reach_mm: float,
    data: bytes,
    fit_path: str | Path | None = None,
) -> tuple[IRCalibration, bool]:
    """The fit for a fan and data file bytes, and whether it came from the stored fit.

    ``fit_path`` is the stored fit file (default: the shipped one); a missing, unreadable
    or stale one means a live fit.
    """
    key = fit_key(fan_angles_deg, fan_weights, reach_mm, data)
    stored = read_stored_fit(key, fan_angles_deg, fan_weights, fit_path)
    if stored is not None:
        return stored, True
    return fit_live(fan_angles_deg, fan_weights, reach_mm, data), False


def fit_key(
    fan_angles_deg: tuple[float, ...], fan_weights: tuple[float, ...], reach_mm: float, data: bytes
) -> str:
    """sha256 over everything the fitted result depends on (see ``fit_key_inputs``)."""
    inputs = fit_key_inputs(fan_angles_deg, fan_weights, reach_mm, data)
    return hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()


def fit_key_inputs(
    fan_angles_deg: tuple[float, ...], fan_weights: tuple[float, ...], reach_mm: float, data: bytes
) -> dict:
    """The fit's inputs, as hashed into its key: a change to any makes a stored fit stale."""
    return {
        "model_version": FIT_MODEL_VERSION,
        "fan_angles_deg": [float(a) for a in fan_angles_deg],
        "fan_weights": [float(w) for w in fan_weights],
        "reach_mm": float(reach_mm),
        "data_sha256": hashlib.sha256(data).hexdigest(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
    }


def fit_live(
    fan_angles_deg: tuple[float, ...], fan_weights: tuple[float, ...], reach_mm: float, data: bytes
) -> IRCalibration:
    """Fit the model to the data file bytes ``data`` for the given ray fan."""
    readings = parse_calibration_data(data)
    mean = np.nanmean(readings, axis=0)  # (8, distances)
    d = np.arange(mean.shape[1]) * DATA_STEP_MM
    params = np.array(
        [_fit_sensor(d, mean[k], reach_mm, fan_angles_deg, fan_weights) for k in range(IR_COUNT)]
    )
    model = np.array(
        [_fan_wall(d, *params[k], reach_mm, fan_angles_deg, fan_weights) for k in range(IR_COUNT)]
    )
    fit_rms = np.sqrt(np.nanmean((model - mean) ** 2, axis=1))
    day_std = np.sqrt(np.nanmean(np.nanstd(readings, axis=0, ddof=1) ** 2, axis=1))
    return IRCalibration(
        floor=params[:, 0],
        amplitude=params[:, 1],
        offset_mm=params[:, 2],
        power=params[:, 3],
        reach_mm=float(reach_mm),
        fan_angles_deg=tuple(fan_angles_deg),
        fan_weights=tuple(fan_weights),
        noise_std=_noise_std(readings),
        gain_spread=_gain_spread(readings),
        fit_rms=fit_rms,
        day_std=day_std,
    )


_ARRAY_FIELDS = ("floor", "amplitude", "offset_mm", "power", "fit_rms", "day_std")
_SCALAR_FIELDS = ("reach_mm", "noise_std", "gain_spread")


def shipped_fit_path() -> Path:
    """Where the stored fit lives in the package (``khsim/data/ir_fit.json``)."""
    return Path(__file__).resolve().parent / "data" / FIT_FILE


def read_stored_fit(
    key: str,
    fan_angles_deg: tuple[float, ...],
    fan_weights: tuple[float, ...],
    path: str | Path | None = None,
) -> IRCalibration | None:
    """The stored fit if the file at ``path`` holds one for ``key``, else None."""
    try:
        stored = json.loads(Path(path or shipped_fit_path()).read_text())
        if stored.get("format") != FIT_FORMAT or stored.get("key") != key:
            return None
        fit = stored["fit"]
        arrays = {f: np.array(fit[f], dtype=np.float64) for f in _ARRAY_FIELDS}
        scalars = {f: float(fit[f]) for f in _SCALAR_FIELDS}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None  # no usable stored fit: fit live
    if any(a.shape != (IR_COUNT,) for a in arrays.values()):
        return None
    return IRCalibration(
        fan_angles_deg=tuple(fan_angles_deg), fan_weights=tuple(fan_weights), **arrays, **scalars
    )


def fit_to_json(cal: IRCalibration, data: bytes) -> str:
    """The stored-fit file's text for a (live) fit of the data file bytes ``data``."""
    args = (cal.fan_angles_deg, cal.fan_weights, cal.reach_mm, data)
    fit = {f.name: getattr(cal, f.name) for f in fields(cal)}
    fit = {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in fit.items()}
    doc = {
        "about": "IR response fit, see khsim/calibration.py; "
        "regenerate with: python -m khsim.calibration --write-fit",
        "format": FIT_FORMAT,
        "key": fit_key(*args),
        "key_inputs": fit_key_inputs(*args),
        "fit": fit,
    }
    return json.dumps(doc, indent=1) + "\n"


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


def main(argv: list[str] | None = None) -> int:
    """``python -m khsim.calibration [--write-fit [PATH]]``: the fit table; rewrite the fit."""
    from khsim.sensors.ir import FAN_ANGLES_DEG, FAN_WEIGHTS, REACH_MM

    parser = argparse.ArgumentParser(prog="python -m khsim.calibration", description=main.__doc__)
    parser.add_argument(
        "--write-fit",
        nargs="?",
        const=shipped_fit_path(),
        type=Path,
        metavar="PATH",
        help=f"fit live and write the stored fit (default: {shipped_fit_path()})",
    )
    args = parser.parse_args(argv)
    data = shipped_data_bytes()
    fan = (FAN_ANGLES_DEG, FAN_WEIGHTS, REACH_MM)
    if args.write_fit is not None:
        cal = fit_live(*fan, data)
        args.write_fit.write_text(fit_to_json(cal, data))
        print(f"wrote {args.write_fit} (key {fit_key(*fan, data)[:12]})")
    else:
        cal, stored = calibrate(*fan, data)
        print(f"stored fit {'current' if stored else 'stale or missing: fitted live'}")
    print(fit_table(cal))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
