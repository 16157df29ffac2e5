"""How long the executive's moves take: J profiles, synchronised moves, the bumper's speed.

A ``C`` move runs the BIOS's trapezoidal ``J`` profile (max speed in pulses / 10 ms,
acceleration in J units); the executive predicts its duration to know when to ask ``K``,
scales the profiles of one step's drives so that all take as long as the longest, and
caps the drive speed so that the IR bumper can stop a robot within its reach.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from firmware_emu.decisions import ACC_UNIT_PULSES_PER_TICK2
from khsim.base.body import CONTROL_DT, MM_PER_PULSE, SENSE_DT, SPEED_UNIT_MM_S
from khsim.base.pacing import wire_time

# The bumper's envelope. Reach: the front sensors pass their threshold 20-25 mm from a
# white wall (khsim's calibrated IR model, the real robot's data); 15 mm leaves a margin.
BUMPER_REACH_MM = 15.0
# How fast D,0,0 stops the wheels: the emulator's speed-mode ramp, 1 speed unit per tick
# (firmware_emu.decisions.SPEED_MODE_ACC_PER_TICK); measure it on a real robot.
STOP_DECEL_MM_S2 = 800.0
N_EXCHANGE_CHARS = 3 + 8 * 4 + 7 + 2  # "N\r" + "n," 8 readings of up to 4 digits + "\r\n"


def bumper_speed(n_robots: int, baud: int, cap: int = 20) -> int:
    """Fastest J drive speed (pulses / 10 ms) from which the IR bumper stops in its reach.

    Between two ``N`` polls of a robot the executive polls every other driving robot, so
    a robot is looked at every ``n_robots x`` (one ``N`` exchange's wire time), and what
    it sees may be one 20 ms sensing period old: the reaction time ``T`` is their sum.
    Then ``D,0,0`` ramps the wheels down at ``STOP_DECEL_MM_S2``. The speed ``v`` solves
    ``v T + v^2 / (2 a) = BUMPER_REACH_MM``.
    """
    t = SENSE_DT + (0.0 if baud <= 0 else wire_time(n_robots * N_EXCHANGE_CHARS, 0, baud))
    a = STOP_DECEL_MM_S2
    v = a * (-t + math.sqrt(t * t + 2.0 * BUMPER_REACH_MM / a))
    return int(max(1, min(cap, math.floor(v / SPEED_UNIT_MM_S))))


class Pace(NamedTuple):
    """One robot's drive of a step: its J profile and how long after its turn in the
    line's order its ``C`` waits (seconds)."""

    speed: int  # J max speed, pulses / 10 ms
    acc: int  # J acceleration, J units
    delay: float = 0.0


def synchronised_moves(
    distances: Sequence[float],
    speed: int,
    acceleration: int,
    offsets: Sequence[float] | None = None,
) -> list[Pace]:
    """J profile and start delay per move, so that every robot keeps pace with the longest.

    The planner checks its moves for contact as if all robots moved in straight lines
    over the same interval (the paper's step model): every robot at the same fraction of
    its move at every instant. The longest move gets ``(speed, acceleration)``; each other
    robot gets the J profile (integer speeds up to ``speed``, accelerations 1..255) and
    the start delay whose fraction of its move strays least from the longest move's over
    the whole move, in mm of its own move. ``offsets`` (seconds, per move) are when each
    ``C`` goes out after the first (the line carries one command at a time): a robot
    started after the leader gets a profile that catches up, one started before it waits.

    A short move at a low speed cannot be slowed to the longest move's pace: its ramp is
    at least one J unit (3.1 mm/s^2), so it waits and then runs in the middle of the step.
    Rounding each robot's share of the speed to the nearest unit, as this did before, put
    a robot at a 70 % share of speed 2 at speed 1: 55 % slower than the longest move and
    20 mm behind its plan half-way, where crowds (15 robots and more drive at speeds 1
    and 2 at 9600 baud) pass each other at a planned clearance of a few mm.
    """
    d = np.abs(np.asarray(distances, dtype=float))
    if len(d) == 0 or d.max() == 0:
        return [Pace(speed, acceleration)] * len(d)
    lead = int(np.argmax(d))
    shift = np.zeros(len(d)) if offsets is None else np.asarray(offsets, float) / CONTROL_DT
    shift = shift - shift[lead]  # ticks after the leader's start
    lead_span = float(_trapezoid_span(d[lead], float(speed), acceleration * _UNIT))
    out = []
    for i, di in enumerate(d):
        if di == 0 or i == lead:
            out.append(Pace(speed, acceleration))
            continue
        t = np.linspace(0.0, 1.5 * lead_span + abs(shift[i]), _SAMPLES)
        target = _trapezoid_position(t, d[lead], float(speed), acceleration * _UNIT) / d[lead]
        pace, strays = _best_pace(t, target, di, d[lead], shift[i], speed, [0.0])
        if pace.speed == 1 and strays * di * MM_PER_PULSE > _GOOD_ENOUGH_MM:
            own = float(_trapezoid_span(di, float(speed), 255 * _UNIT))
            waits = np.linspace(0.0, max(0.0, lead_span - own - shift[i]), _WAITS)
            pace, strays = _best_pace(t, target, di, d[lead], shift[i], speed, list(waits))
        out.append(pace)
    return out


def synchronised_profiles(
    distances: Sequence[float],
    speed: int,
    acceleration: int,
    offsets: Sequence[float] | None = None,
) -> list[tuple[int, int]]:
    """The J profiles of :func:`synchronised_moves` (its delays left out)."""
    return [(p.speed, p.acc) for p in synchronised_moves(distances, speed, acceleration, offsets)]


_SAMPLES = 128  # instants over the step at which a robot's pace is compared with the leader's
_WAITS = 13  # start delays tried, from none to the most that still ends with the leader
_GOOD_ENOUGH_MM = 0.5  # a move this close to the leader's pace without waiting: no wait


def _best_pace(
    t: NDArray[np.float64],
    target: NDArray[np.float64],
    d: float,
    lead_d: float,
    shift: float,
    speed: int,
    waits: Sequence[float],
) -> tuple[Pace, float]:
    """The profile and wait (ticks) of ``waits`` whose fraction of ``d`` strays least from
    ``target`` at ``t``; and that largest stray, as a fraction of the move."""
    v, a = _profile_grid(d / lead_d, speed)
    wait = np.repeat(np.asarray(waits, dtype=float), len(v)).reshape(-1, 1)
    v, a = np.tile(v, (len(waits), 1)), np.tile(a, (len(waits), 1))
    stray = np.abs(_trapezoid_position(t - shift - wait, d, v, a) / d - target).max(axis=1)
    k = int(np.argmin(stray))
    pace = Pace(int(v[k, 0]), int(round(a[k, 0] / _UNIT)), float(wait[k, 0]) * CONTROL_DT)
    return pace, float(stray[k])


_UNIT = ACC_UNIT_PULSES_PER_TICK2  # one J acceleration unit in pulses / tick^2


def _profile_grid(share: float, speed: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The J profiles worth trying for a move at ``share`` of ``speed``: the speeds either
    side of it and 72 accelerations from 1 to 255, spaced evenly in log; as speeds and
    accelerations (pulses / tick^2), each ``(k, 1)``."""
    exact = share * max(speed, 1)
    speeds = np.arange(max(1, math.floor(exact)), min(max(speed, 1), math.ceil(exact) + 1) + 1)
    v, a = np.meshgrid(speeds, _ACCELERATIONS, indexing="ij")
    return v.reshape(-1, 1).astype(float), (a.reshape(-1, 1) * _UNIT).astype(float)


_ACCELERATIONS = np.unique(np.round(np.geomspace(1, 255, 72)))


def _trapezoid_span(d: float, v: NDArray[np.float64] | float, a: NDArray[np.float64] | float):  # noqa: ANN202
    """Ticks a trapezoidal move of ``d`` pulses takes (``profile_seconds``, in ticks)."""
    v = np.asarray(v, dtype=float)
    return np.where(d >= v * v / a, d / v + v / a, 2.0 * np.sqrt(d / a))


def _trapezoid_position(
    t: NDArray[np.float64], d: float, v: NDArray[np.float64] | float, a: NDArray[np.float64] | float
) -> NDArray[np.float64]:
    """Pulses travelled ``t`` ticks into a trapezoidal move (0 before it starts)."""
    v = np.asarray(v, dtype=float)
    peak = np.where(d >= v * v / a, v, np.sqrt(d * a))
    ramp = peak / a
    span = _trapezoid_span(d, v, a)
    t = np.clip(t, 0.0, span)
    up = 0.5 * a * t * t
    cruise = peak * t - 0.5 * peak * ramp
    down = d - 0.5 * a * (span - t) ** 2
    return np.where(t < ramp, up, np.where(t > span - ramp, down, cruise))


def travelled_pulses(seconds: float, distance_pulses: float, pace: Pace) -> float:
    """Pulses a move of ``distance_pulses`` at ``pace`` has covered ``seconds`` after its
    ``C`` went out (the trapezoid ``profile_seconds`` times; 0 before, all after)."""
    d = abs(distance_pulses)
    if d == 0:
        return 0.0
    t = np.asarray([seconds / CONTROL_DT])
    return float(_trapezoid_position(t, d, float(max(pace.speed, 1)), pace.acc * _UNIT)[0])


def profile_seconds(distance_pulses: float, max_speed: int, acceleration: int) -> float:
    """Duration of a trapezoidal J move of ``distance_pulses`` (s)."""
    d = abs(distance_pulses)
    if d == 0:
        return 0.0
    acc = acceleration * ACC_UNIT_PULSES_PER_TICK2  # pulses / tick^2
    v = max(max_speed, 1)
    ticks = d / v + v / acc if d >= v * v / acc else 2.0 * math.sqrt(d / acc)
    return ticks * CONTROL_DT
