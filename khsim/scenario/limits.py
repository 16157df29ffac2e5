"""What a scenario may hold, and why. ``docs/scenarios.md`` lists every limit.

The limits keep every check, the world's build and the physics within bounded time,
memory and precision; each error that enforces one quotes it.
"""

from __future__ import annotations

# Obstacles: a polygon is checked, triangulated and split into convex hulls in about
# O(n log n); 10,000 vertices take well under a second. The total bounds the number of
# PyBullet hulls (up to half the vertices) and the sensors' static raster.
MAX_POLYGON_VERTICES = 10_000
MAX_TOTAL_VERTICES = 100_000
