"""Differential drive and wheel encoders, vectorised over the fleet: wheel commands in,
each tick's body motion (``DrivePlan``) and encoder counts out."""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from khsim.base.body import (
    CONTROL_DT,
    MAX_SPEED_UNITS,
    MM_PER_PULSE,
    SPEED_UNIT_MM_S,
    WHEEL_BASE_MM,
)

MAX_WHEEL_MM_S = MAX_SPEED_UNITS * SPEED_UNIT_MM_S  # 1016 mm/s
SMALL_PLAN = 16  # drive plans of fleets up to this size are computed on Python floats


def body_velocity(
    left_mm_s: NDArray, right_mm_s: NDArray, heading: NDArray, dt: float = CONTROL_DT
) -> tuple[NDArray, NDArray, NDArray]:
    """World-frame (vx, vy, omega) of differential-drive bodies for one tick.

    The translation uses the mid-tick heading, so an arc is followed to second order.
    """
    v = 0.5 * (left_mm_s + right_mm_s)
    omega = (right_mm_s - left_mm_s) / WHEEL_BASE_MM
    mid = heading + 0.5 * omega * dt
    return v * np.cos(mid), v * np.sin(mid), omega


class Drive:
    """Wheel commands, applied wheel speeds and encoder counters of ``n`` robots.

    ``slip_std`` (relative, default 0 = off) is the seeded wheel-slip model: each tick each
    wheel's ground speed is its wheel speed times ``1 + N(0, slip_std)``. The encoders count
    the wheels' own rotation, so slip shows up as odometry error, as on the real robot.

    Without slip, everything a tick needs from the commands (the encoder step, the body
    speed and turn rate of :func:`body_velocity`) is computed once per change of command,
    with the same arithmetic, and reused.
    """

    def __init__(self, n: int, rng: np.random.Generator, slip_std: float = 0.0) -> None:
        self.command = np.zeros((n, 2))  # mm/s, clamped
        self.applied = np.zeros((n, 2))  # wheel surface speeds used in the last tick
        self.pulses = np.zeros((n, 2))  # float accumulators; encoders floor them
        self.slip_std = float(slip_std)
        self._rng = rng
        self._changed = True
        self._dt = CONTROL_DT
        self._pulse_step = np.zeros((n, 2))
        self._plan = DrivePlan(np.zeros((n, 2)), CONTROL_DT)

    def set(self, index: int, left_mm_s: float, right_mm_s: float) -> None:
        """Command one robot's wheel speeds (clamped to the motors' +-1016 mm/s). The same
        command again changes nothing (what a tick needs from it is kept)."""
        left = min(max(left_mm_s, -MAX_WHEEL_MM_S), MAX_WHEEL_MM_S)  # np.clip's result
        right = min(max(right_mm_s, -MAX_WHEEL_MM_S), MAX_WHEEL_MM_S)
        row = self.command[index]
        if row[0] != left or row[1] != right or left != left or right != right:  # (NaN)
            row[0], row[1] = left, right
            self._changed = True

    def set_all(self, speeds_mm_s: NDArray) -> None:
        """Command every robot at once from an ``(n, 2)`` array."""
        np.minimum(speeds_mm_s, MAX_WHEEL_MM_S, out=self.command)  # np.clip's result
        np.maximum(self.command, -MAX_WHEEL_MM_S, out=self.command)
        self._changed = True

    def tick(self, dt: float = CONTROL_DT) -> DrivePlan:
        """Apply the commands for one tick (encoders count it); returns the bodies' motion."""
        if self._changed or dt != self._dt:
            self._changed, self._dt = False, dt
            self.applied[:] = self.command
            self._pulse_step = self.applied * (dt / MM_PER_PULSE)
            if self.slip_std <= 0.0:
                self._plan = DrivePlan(self.applied, dt)
        self.pulses += self._pulse_step
        if self.slip_std > 0.0:
            noise = self._rng.standard_normal(self.applied.shape)
            return DrivePlan(self.applied * (1.0 + self.slip_std * noise), dt)
        return self._plan

    def tick_repeat(self, ticks: int) -> DrivePlan:
        """``ticks`` calls of :meth:`tick` with the commands held (no slip): the encoders
        count every tick, the returned plan holds for all of them."""
        plan = self.tick(CONTROL_DT)
        _add_repeat(self.pulses, self._pulse_step, ticks - 1)
        return plan


@njit(cache=True)
def _add_repeat(total: NDArray, step: NDArray, times: int) -> None:
    """``total += step``, ``times`` times over, in place (each sum rounded as numpy's)."""
    for _ in range(times):
        for i in range(total.shape[0]):
            for j in range(total.shape[1]):
                total[i, j] = total[i, j] + step[i, j]


class DrivePlan:
    """One tick's body motion from ground wheel speeds ``(n, 2)``: the speed ``v``, the turn
    rate ``omega`` and ``half_turn = 0.5 * omega * dt`` (what :func:`body_velocity` adds to the
    heading for the mid-tick direction), as arrays and as lists."""

    __slots__ = ("_v", "_omega", "_half_turn", "v_list", "omega_list", "half_turn_list", "spin")

    def __init__(self, ground_mm_s: NDArray, dt: float) -> None:
        if len(ground_mm_s) <= SMALL_PLAN:  # Python floats: the same operations, cheaper
            rows = ground_mm_s.tolist()
            self.v_list = [0.5 * (left + right) for left, right in rows]
            self.omega_list = [(right - left) / WHEEL_BASE_MM for left, right in rows]
            self.half_turn_list = [0.5 * w * dt for w in self.omega_list]
            self._v = self._omega = self._half_turn = None  # as arrays when asked for
            self.spin = [(0.0, 0.0, w) for w in self.omega_list]
            return
        left, right = ground_mm_s[:, 0], ground_mm_s[:, 1]
        self._v = 0.5 * (left + right)
        self._omega = (right - left) / WHEEL_BASE_MM
        self._half_turn = 0.5 * self._omega * dt
        self.v_list: list[float] = self._v.tolist()
        self.omega_list: list[float] = self._omega.tolist()
        self.half_turn_list: list[float] = self._half_turn.tolist()
        self.spin = [(0.0, 0.0, w) for w in self.omega_list]  # angular velocity vectors

    @property
    def v(self) -> NDArray[np.float64]:
        if self._v is None:
            self._v = np.array(self.v_list)
        return self._v

    @property
    def omega(self) -> NDArray[np.float64]:
        if self._omega is None:
            self._omega = np.array(self.omega_list)
        return self._omega

    @property
    def half_turn(self) -> NDArray[np.float64]:
        if self._half_turn is None:
            self._half_turn = np.array(self.half_turn_list)
        return self._half_turn
