"""The executive's motion model: synchronised J profiles and the bumper's speed cap (the
profile prediction against the emulated motor is in test_hil_executive.py)."""

from __future__ import annotations

import pytest

from planner.hil.motion import bumper_speed, profile_seconds, synchronised_profiles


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
