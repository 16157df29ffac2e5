"""What the executive knows of the table, for its IR bumper.

The bumper stops a robot when a front IR reading says something is close. Along a wall
or through a corridor the map itself explains such readings, so a sensor whose view
(three rays: its axis and ±15°) meets a *known* wall or obstacle edge within
``MASK_RANGE_MM`` of the rim is not watched at that moment: the bumper is for what the
planner does not know about (an unmapped object, a teammate off its predicted track).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from khsim.body import BODY_RADIUS_MM, IR_DIRECTION_DEG, IR_POLAR_DEG
from planner.geometry import cross2, polygon_edges

MASK_RANGE_MM = 70.0  # beyond this a white wall reads under ~110, below every threshold
FAN_DEG = (-15.0, 0.0, 15.0)


class KnownMap:
    """The walls and obstacle edges of a scenario as segments ``(E, 2, 2)``, mm."""

    def __init__(self, edges: NDArray[np.float64]) -> None:
        self.edges = np.asarray(edges, dtype=float).reshape(-1, 2, 2)

    @classmethod
    def from_scenario(cls, scenario: Any) -> KnownMap:
        w, h = float(scenario.width), float(scenario.height)
        corners = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])
        walls = np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)
        obstacles = polygon_edges([o.polygon for o in scenario.obstacles])
        return cls(np.concatenate([walls, obstacles.reshape(-1, 2, 2)]))

    def explained(
        self, pose: tuple[float, float, float], teammates: NDArray[np.float64] | None = None
    ) -> NDArray[np.bool_]:
        """Per IR sensor: does a known edge, or a teammate's disc (centres ``(k, 2)``, mm,
        from their odometry), lie within its view's mask range?"""
        x, y, heading = pose
        polar = heading + np.radians(IR_POLAR_DEG)
        origins = np.stack(
            [x + BODY_RADIUS_MM * np.cos(polar), y + BODY_RADIUS_MM * np.sin(polar)], -1
        )
        angles = heading + np.radians(IR_DIRECTION_DEG)[:, None] + np.radians(FAN_DEG)[None, :]
        dirs = np.stack([np.cos(angles), np.sin(angles)], -1) * MASK_RANGE_MM  # (8, 3, 2)
        a, b = self.edges[:, 0], self.edges[:, 1]  # (E, 2)
        p = origins[:, None, None, :]  # (8, 1, 1, 2)
        r = dirs[:, :, None, :]  # (8, 3, 1, 2)
        s = (b - a)[None, None]  # (1, 1, E, 2)
        denom = cross2(r, s)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = cross2(a[None, None] - p, s) / denom
            u = cross2(a[None, None] - p, r) / denom
        hit = (np.abs(denom) > 1e-12) & (t >= 0.0) & (t <= 1.0) & (u >= 0.0) & (u <= 1.0)
        seen = hit.any(axis=(1, 2))
        if teammates is not None and len(teammates):
            seen |= _rays_meet_discs(origins, dirs, np.asarray(teammates, dtype=float))
        return seen


def _rays_meet_discs(
    origins: NDArray[np.float64], dirs: NDArray[np.float64], centres: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """Per sensor: does one of its rays (origin + t·dir, 0 ≤ t ≤ 1) meet a robot disc?"""
    p = origins[:, None, None, :] - centres[None, None, :, :]  # (8, 1, k, 2)
    d = dirs[:, :, None, :]  # (8, 3, 1, 2)
    a = (d * d).sum(-1)
    b = 2.0 * (p * d).sum(-1)
    c = (p * p).sum(-1) - BODY_RADIUS_MM**2
    disc = b * b - 4.0 * a * c
    root = np.sqrt(np.maximum(disc, 0.0))
    t0, t1 = (-b - root) / (2.0 * a), (-b + root) / (2.0 * a)
    meets = (disc >= 0.0) & (t1 >= 0.0) & (t0 <= 1.0)
    return meets.any(axis=(1, 2))


def bumper_sees(
    readings: list[int], thresholds: tuple[int, ...], explained: NDArray[np.bool_] | None
) -> bool:
    """True if a watched sensor, not explained by the map, reads at or above its threshold."""
    for k, (t, r) in enumerate(zip(thresholds, readings, strict=True)):
        if t > 0 and r >= t and not (explained is not None and explained[k]):
            return True
    return False
