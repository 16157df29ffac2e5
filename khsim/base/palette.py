"""Robot colours by id, shared by the world's robot bodies, the 2D view, the 3D view and the
Foxglove scene. A base module (it imports nothing of the project): the simulator uses it."""

from __future__ import annotations

import colorsys

# Tableau 10, in RGB 0..1: distinct and readable on a light table.
_BASE = (
    (0.122, 0.467, 0.706),
    (1.000, 0.498, 0.055),
    (0.173, 0.627, 0.173),
    (0.839, 0.153, 0.157),
    (0.580, 0.404, 0.741),
    (0.549, 0.337, 0.294),
    (0.890, 0.467, 0.761),
    (0.498, 0.498, 0.498),
    (0.737, 0.741, 0.133),
    (0.090, 0.745, 0.812),
)
_GOLDEN = 0.618033988749895
_SATURATION, _VALUE = 0.65, 0.85  # of the golden-ratio hues past the first ten


def robot_color_rgb(robot_id: int) -> tuple[float, float, float]:
    """RGB in 0..1 for robot ``robot_id``: Tableau 10 first, then golden-ratio hues."""
    if robot_id < len(_BASE):
        return _BASE[robot_id]
    hue = (robot_id * _GOLDEN) % 1.0
    r, g, b = colorsys.hsv_to_rgb(hue, _SATURATION, _VALUE)
    return (r, g, b)


def palette_json() -> dict[str, object]:
    """The palette's rule as numbers, for the browser page (which draws robots the page's
    editor adds too): the first colours, then hue ``(id * golden) % 1`` at this
    saturation and value."""
    return {
        "base_rgb": [list(c) for c in _BASE],
        "golden": _GOLDEN,
        "saturation": _SATURATION,
        "value": _VALUE,
    }


def robot_color_rgba(robot_id: int) -> tuple[float, float, float, float]:
    """RGBA in 0..1 (opaque) for robot ``robot_id``: PyBullet's ``rgbaColor``."""
    return (*robot_color_rgb(robot_id), 1.0)


def robot_color_bgr(robot_id: int) -> tuple[int, int, int]:
    """OpenCV BGR 0..255 for robot ``robot_id``."""
    r, g, b = robot_color_rgb(robot_id)
    return (int(round(b * 255)), int(round(g * 255)), int(round(r * 255)))
