"""The bumper's map mask: known walls, obstacles and teammates explain IR readings."""

from __future__ import annotations

import numpy as np

from khsim.scenario import load_scenario
from planner.hil.known_map import KnownMap, bumper_sees

THRESHOLDS = (0, 300, 150, 150, 300, 0, 0, 0)


def table() -> KnownMap:
    return KnownMap.from_scenario(
        load_scenario(
            {"arena": {"width": 1000, "height": 600}, "robot": [{"start": [500, 300, 0]}]}
        )
    )


def test_a_known_wall_ahead_masks_the_front_sensors_only() -> None:
    seen = table().explained((1000 - 35 - 30, 300.0, 0.0))  # rim 30 mm from the east wall
    assert seen[2] and seen[3]  # front pair
    assert not seen[0] and not seen[5] and not seen[6] and not seen[7]


def test_open_table_explains_nothing() -> None:
    assert not table().explained((500.0, 300.0, 0.0)).any()


def test_a_teammate_ahead_is_explained_but_not_one_far_away() -> None:
    m = table()
    near = m.explained((500.0, 300.0, 0.0), np.array([[600.0, 300.0]]))  # 30 mm gap
    far = m.explained((500.0, 300.0, 0.0), np.array([[800.0, 300.0]]))
    assert near[2] and near[3]
    assert not far.any()


def test_bumper_fires_only_for_unexplained_watched_sensors() -> None:
    readings = [0, 0, 500, 0, 0, 0, 0, 0]
    mask = np.zeros(8, dtype=bool)
    assert bumper_sees(readings, THRESHOLDS, None)
    assert bumper_sees(readings, THRESHOLDS, mask)
    mask[2] = True
    assert not bumper_sees(readings, THRESHOLDS, mask)
    assert not bumper_sees([900, 0, 0, 0, 0, 0, 0, 0], THRESHOLDS, None)  # sensor 0 unwatched
