"""The executive's motion model: synchronised J profiles and the bumper's speed cap (the
profile prediction against the emulated motor is in test_hil_executive.py)."""

from __future__ import annotations

import numpy as np
import pytest

from khsim.base.body import MM_PER_PULSE
from planner.hil.motion import (
    Pace,
    bumper_speed,
    profile_seconds,
    synchronised_moves,
    synchronised_profiles,
    travelled_pulses,
)


def worst_stray_mm(distances: list[int], paces: list[Pace], offsets: list[float]) -> float:
    """Largest distance (mm) of any robot from the leader's fraction of its move."""
    lead = int(np.argmax(distances))
    span = profile_seconds(distances[lead], paces[lead].speed, paces[lead].acc)
    worst = 0.0
    for t in np.linspace(0.0, 2.0 * span, 400):
        f = travelled_pulses(t - offsets[lead], distances[lead], paces[lead]) / distances[lead]
        for d, p, o in zip(distances, paces, offsets, strict=True):
            mine = travelled_pulses(t - o - p.delay, d, p)
            worst = max(worst, abs(mine - f * d) * MM_PER_PULSE)
    return worst


def test_synchronised_profiles_take_as_long_as_the_longest_move() -> None:
    distances = [875, 600, 300, 40, 0]
    profiles = synchronised_profiles(distances, 11, 128)
    span = profile_seconds(875, 11, 128)
    assert profiles[0] == (11, 128)
    for d, (v, acc) in zip(distances[1:4], profiles[1:4], strict=True):
        assert 1 <= v <= 11 and 1 <= acc <= 255
        assert profile_seconds(d, v, acc) == pytest.approx(span, rel=0.05)


def test_bumper_speed_falls_with_a_slower_or_busier_line() -> None:
    assert bumper_speed(1, 0) >= bumper_speed(1, 115200) >= bumper_speed(1, 9600)
    assert bumper_speed(2, 9600) > bumper_speed(6, 9600) >= 1
    assert bumper_speed(1, 0, cap=12) == 12


def test_a_share_of_a_slow_speed_keeps_the_leaders_pace() -> None:
    # 15 robots at 9600 baud drive at speed 2: a robot at 69 % of the longest move was
    # rounded to speed 1 (55 % slower, 20 mm behind its plan half-way)
    distances, offsets = [875, 605, 300], [0.0, 0.0, 0.0]
    paces = synchronised_moves(distances, 2, 128)
    assert paces[0] == Pace(2, 128)
    assert worst_stray_mm(distances, paces, offsets) < 6.5
    rounded = [Pace(2, 128), Pace(1, 3), Pace(1, 2)]  # the rule before
    assert worst_stray_mm(distances, rounded, offsets) > 15.0


def test_a_short_move_at_speed_one_waits_and_runs_mid_step() -> None:
    # its slowest ramp (one J unit) ends a 12 mm move in half the longest move's time
    distances, offsets = [875, 150], [0.0, 0.0]
    paces = synchronised_moves(distances, 1, 128)
    assert paces[1].delay > 0.5
    eager = [paces[0], paces[1]._replace(delay=0.0)]
    assert worst_stray_mm(distances, paces, offsets) < worst_stray_mm(distances, eager, offsets)


def test_a_robot_started_after_the_leader_catches_up() -> None:
    # the line carries one C at a time: the last robot of six starts 0.1 s late
    distances, offsets = [875, 875, 600], [0.0, 0.05, 0.1]
    paces = synchronised_moves(distances, 5, 128, offsets)
    blind = synchronised_moves(distances, 5, 128)
    assert worst_stray_mm(distances, paces, offsets) < worst_stray_mm(distances, blind, offsets)
