"""The learning tasks: what a robot observes, what it is rewarded for, when it is done.

Every function works on all robots of an arena at once (arrays with one row per robot).

Observation (float32), in the firmware's own units:

=========  =====================================================================
0..7       proximity readings ``N`` (0..1023, 10-bit, steps of 4), sensors 0..7
8..15      ambient readings ``O`` (0..1023; about 500 in the dark, lower = brighter)
16, 17     left, right wheel speed (mm/s) over the last control period
18         goal bearing (rad, -pi..pi, counter-clockwise from the heading), odometry
19         goal distance (mm), odometry
=========  =====================================================================

``avoid`` observes 0..17, ``goal`` 0..19, ``forage`` 0..17 and then the gripper turret's
arm position (180..249), finger state (0..255) and optical barrier (0 or 255), as
``T,1,H,1``, ``T,1,H,0`` and ``T,1,G`` answer (:mod:`khsim.rl.forage`). Actions: two
wheel speeds as fractions of ``max_speed_mm_s`` in [-1, 1], rounded to the firmware's
speed unit (8 mm/s), as a ``D`` command would carry them; ``forage`` adds the arm (down
when >= 0, else up) and the fingers (closed when >= 0, else open).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from khsim.base.body import IR_COUNT, SPEED_UNIT_MM_S
from khsim.rl import forage
from khsim.sim.drive import MAX_WHEEL_MM_S

READING_MAX = 1023.0
TASKS = ("avoid", "goal", "forage")
GOAL_RADIUS_MM = 50.0  # the goal is reached when the true centre is this close
GOAL_BONUS = 10.0
COLLISION_PENALTY = 10.0
PROGRESS_MM = 100.0  # the goal task's reward: +1 per this much closer to the goal
MAX_DISTANCE_MM = 100_000.0  # the observation space's bound on the goal distance


def obs_size(task: str) -> int:
    extra = {"goal": 2, "forage": forage.STATE_SIZE}.get(task, 0)
    return 2 * IR_COUNT + 2 + extra


def action_size(task: str) -> int:
    """Two wheel speeds, and for ``forage`` the arm and finger commands."""
    return 4 if task == "forage" else 2


def obs_bounds(task: str) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Low and high of a task's observation space."""
    low = [0.0] * (2 * IR_COUNT) + [-MAX_WHEEL_MM_S] * 2
    high = [READING_MAX] * (2 * IR_COUNT) + [MAX_WHEEL_MM_S] * 2
    if task == "goal":
        low += [-math.pi, 0.0]
        high += [math.pi, MAX_DISTANCE_MM]
    if task == "forage":
        g_low, g_high = forage.state_bounds()
        low, high = low + g_low, high + g_high
    return np.array(low, np.float32), np.array(high, np.float32)


def wheel_commands(actions: NDArray, max_speed_mm_s: float) -> NDArray[np.float64]:
    """Actions in [-1, 1] to wheel speeds (mm/s), in whole speed units (8 mm/s)."""
    a = np.ascontiguousarray(actions, dtype=float).reshape(-1, 2)
    return _wheel_commands(a, float(max_speed_mm_s), float(SPEED_UNIT_MM_S))


@njit(cache=True)
def _wheel_commands(actions: NDArray, max_speed: float, unit: float) -> NDArray:
    """``wheel_commands`` element by element, compiled (numpy's operations, in order)."""
    out = np.empty(actions.shape)
    for k in range(actions.shape[0]):
        for j in range(2):
            a = min(max(actions[k, j], -1.0), 1.0) * max_speed
            out[k, j] = np.rint(a / unit) * unit
    return out


def fm_fitness(wheels_mm_s: NDArray, proximity: NDArray, max_speed_mm_s: float) -> NDArray:
    """Floreano and Mondada's obstacle-avoidance fitness per robot, in [0, 1]:
    ``V (1 - sqrt(dv)) (1 - i)`` with ``V`` the forward speed (mean of the wheels, 0 when
    backing) over ``max_speed``, ``dv`` the wheels' difference over twice ``max_speed``
    (0 = straight), ``i`` the largest proximity reading over 1023 (0 = nothing near)."""
    wheels = np.ascontiguousarray(wheels_mm_s, dtype=float)
    return _fm_fitness(wheels, np.ascontiguousarray(proximity), float(max_speed_mm_s))


@njit(cache=True)
def _fm_fitness(wheels: NDArray, proximity: NDArray, max_speed: float) -> NDArray:
    """``fm_fitness`` row by row, compiled (one call instead of a dozen numpy ones)."""
    out = np.empty(len(wheels))
    for k in range(len(wheels)):
        left, right = wheels[k, 0], wheels[k, 1]
        v = min(max((left + right) / (2.0 * max_speed), 0.0), 1.0)
        dv = min(abs(left - right) / (2.0 * max_speed), 1.0)
        i = min(max(proximity[k].max() / READING_MAX, 0.0), 1.0)
        out[k] = v * (1.0 - np.sqrt(dv)) * (1.0 - i)
    return out


def goal_terms(
    estimate: NDArray, goals: NDArray
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Goal bearing (rad, wrapped) and distance (mm) from odometry poses ``(n, 3)``."""
    dx = goals[:, 0] - estimate[:, 0]
    dy = goals[:, 1] - estimate[:, 1]
    bearing = np.arctan2(dy, dx) - estimate[:, 2]
    bearing = (bearing + math.pi) % (2.0 * math.pi) - math.pi
    return bearing, np.minimum(np.hypot(dx, dy), MAX_DISTANCE_MM)


def observation(
    task: str,
    prox: NDArray,
    amb: NDArray,
    wheels: NDArray,
    estimate: NDArray | None = None,
    goals: NDArray | None = None,
    gripper: NDArray | None = None,
) -> NDArray[np.float32]:
    """The task's observation rows ``(n, obs_size)`` (``gripper``: the forage task's
    ``(n, 3)`` turret readings)."""
    if task == "goal":
        return _goal_observation(
            np.ascontiguousarray(prox),
            np.ascontiguousarray(amb),
            np.ascontiguousarray(wheels, dtype=float),
            estimate,
            goals,
        )
    parts = [prox, amb, wheels]
    if task == "forage":
        parts.append(gripper)
    return np.concatenate(parts, axis=1).astype(np.float32)


@njit(cache=True)
def _goal_observation(
    prox: NDArray, amb: NDArray, wheels: NDArray, estimate: NDArray, goals: NDArray
) -> NDArray:
    """The goal task's observation rows, compiled: the readings, the wheels and
    :func:`goal_terms` (its arithmetic, in its order), as float32."""
    n = len(prox)
    out = np.empty((n, 2 * IR_COUNT + 4), np.float32)
    for k in range(n):
        for j in range(IR_COUNT):
            out[k, j] = prox[k, j]
            out[k, IR_COUNT + j] = amb[k, j]
        out[k, 2 * IR_COUNT] = wheels[k, 0]
        out[k, 2 * IR_COUNT + 1] = wheels[k, 1]
        dx = goals[k, 0] - estimate[k, 0]
        dy = goals[k, 1] - estimate[k, 1]
        bearing = np.arctan2(dy, dx) - estimate[k, 2]
        out[k, 2 * IR_COUNT + 2] = (bearing + math.pi) % (2.0 * math.pi) - math.pi
        out[k, 2 * IR_COUNT + 3] = min(np.hypot(dx, dy), MAX_DISTANCE_MM)
    return out


def reward(
    task: str,
    wheels: NDArray,
    prox: NDArray,
    max_speed_mm_s: float,
    before_mm: NDArray | None = None,
    after_mm: NDArray | None = None,
) -> NDArray[np.float64]:
    """One control period's reward per robot (collisions and arrivals added by the caller)."""
    if task == "avoid":
        return fm_fitness(wheels, prox, max_speed_mm_s)
    return (before_mm - after_mm) / PROGRESS_MM


@njit(cache=True)
def goal_rewards(
    before_mm: NDArray, after_mm: NDArray, hit: NDArray, live: NDArray
) -> tuple[NDArray, NDArray]:
    """The goal task's period, robot by robot: the reward (progress as :func:`reward`'s,
    plus ``GOAL_BONUS`` on arriving within ``GOAL_RADIUS_MM``, less ``COLLISION_PENALTY``
    on a contact ``hit``) and the terminations (a contact or an arrival of a ``live``
    robot). numpy's operations on the arrays, in their order, in one call."""
    n = len(after_mm)
    rew = np.empty(n)
    terminated = np.empty(n, np.bool_)
    for k in range(n):
        arrived = after_mm[k] < GOAL_RADIUS_MM and live[k]
        r = (before_mm[k] - after_mm[k]) / PROGRESS_MM
        r = r + GOAL_BONUS * (1.0 if arrived else 0.0)
        rew[k] = r - COLLISION_PENALTY * (1.0 if hit[k] else 0.0)
        terminated[k] = hit[k] or arrived
    return rew, terminated


@njit(cache=True)
def settle(
    live: NDArray,
    terminated: NDArray,
    rew: NDArray,
    steps: NDArray,
    max_steps: int,
    fitness: NDArray,
    active: NDArray,
) -> tuple[NDArray, NDArray]:
    """The end of a control period, robot by robot, in place: rewards of robots not
    ``live`` set to 0, ``steps`` counted, the episode's ``fitness`` summed, ``active``
    cleared for episodes that ended; returns the rewards and the truncations (at
    ``max_steps``). The operations of ``np.where``, ``+=``, ``&``, ``~`` on the arrays, in
    one call."""
    n = len(live)
    out = np.empty(n)
    truncated = np.empty(n, np.bool_)
    for k in range(n):
        r = rew[k] if live[k] else 0.0
        if live[k]:
            steps[k] += 1
        truncated[k] = live[k] and not terminated[k] and steps[k] >= max_steps
        fitness[k] = fitness[k] + r
        active[k] = active[k] and not (terminated[k] or truncated[k])
        out[k] = r
    return out, truncated
