"""Planar polygon helpers shared by scenarios, the world, sensors and the planner.

Polygons are sequences of ``(x, y)`` vertices (lists, tuples or ``(n, 2)`` arrays), as an
unclosed ring (the last vertex is not a copy of the first). Functions that take many points
are vectorised with numpy: they work on ``(n, 2)`` arrays without Python loops over points.
Nothing here assumes convexity.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

Point = tuple[float, float]
Triangle = tuple[Point, Point, Point]

_REL_EPS = 1e-12  # relative tolerance for orientation tests (scaled by squared extent)


def as_ring(polygon: ArrayLike) -> NDArray[np.float64]:
    """Return ``polygon`` as a float ``(n, 2)`` array with a closing duplicate vertex removed."""
    pts = np.asarray(polygon, dtype=float).reshape(-1, 2)
    if len(pts) > 1 and np.array_equal(pts[0], pts[-1]):
        pts = pts[:-1]
    return pts


def signed_area(polygon: ArrayLike) -> float:
    """Shoelace area: positive for counter-clockwise rings, negative for clockwise."""
    p = as_ring(polygon)
    if len(p) < 3:
        return 0.0
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def ccw(polygon: ArrayLike) -> NDArray[np.float64]:
    """Return the ring counter-clockwise (reversed if it was clockwise)."""
    p = as_ring(polygon)
    return p[::-1].copy() if signed_area(p) < 0 else p


def _eps(*arrays: NDArray[np.float64]) -> float:
    extent = max(float(np.max(np.abs(a))) if a.size else 0.0 for a in arrays)
    return _REL_EPS * max(extent, 1.0) ** 2


def _orient(o: NDArray, a: NDArray, b: NDArray) -> NDArray:
    """Cross product (a - o) x (b - o), broadcast over leading axes."""
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (
        b[..., 0] - o[..., 0]
    )


def _on_segment(p: NDArray, a: NDArray, b: NDArray) -> NDArray:
    """For p known collinear with a-b: is p within the segment's bounding box?"""
    return (
        (np.minimum(a[..., 0], b[..., 0]) <= p[..., 0])
        & (p[..., 0] <= np.maximum(a[..., 0], b[..., 0]))
        & (np.minimum(a[..., 1], b[..., 1]) <= p[..., 1])
        & (p[..., 1] <= np.maximum(a[..., 1], b[..., 1]))
    )


def segments_intersect(
    p1: ArrayLike, p2: ArrayLike, q1: ArrayLike, q2: ArrayLike, eps: float | None = None
) -> NDArray[np.bool_]:
    """Do segments p1-p2 and q1-q2 intersect or touch? Broadcasts over leading axes."""
    p1, p2, q1, q2 = (np.asarray(v, dtype=float) for v in (p1, p2, q1, q2))
    if eps is None:
        eps = _eps(p1, p2, q1, q2)
    d1 = _orient(q1, q2, p1)
    d2 = _orient(q1, q2, p2)
    d3 = _orient(p1, p2, q1)
    d4 = _orient(p1, p2, q2)
    proper = (((d1 > eps) & (d2 < -eps)) | ((d1 < -eps) & (d2 > eps))) & (
        ((d3 > eps) & (d4 < -eps)) | ((d3 < -eps) & (d4 > eps))
    )
    touch = (
        ((np.abs(d1) <= eps) & _on_segment(p1, q1, q2))
        | ((np.abs(d2) <= eps) & _on_segment(p2, q1, q2))
        | ((np.abs(d3) <= eps) & _on_segment(q1, p1, p2))
        | ((np.abs(d4) <= eps) & _on_segment(q2, p1, p2))
    )
    return proper | touch


def _intersection_point(p1: NDArray, p2: NDArray, q1: NDArray, q2: NDArray) -> Point:
    """A point common to two intersecting segments (the crossing, or a touching end)."""
    r, s = p2 - p1, q2 - q1
    denom = r[0] * s[1] - r[1] * s[0]
    if abs(denom) > _eps(p1, p2, q1, q2):
        t = ((q1[0] - p1[0]) * s[1] - (q1[1] - p1[1]) * s[0]) / denom
        pt = p1 + t * r
        return (float(pt[0]), float(pt[1]))
    # Parallel (collinear overlap): report an endpoint that lies on the other segment.
    for cand, a, b in ((p1, q1, q2), (p2, q1, q2), (q1, p1, p2), (q2, p1, p2)):
        if _on_segment(cand, a, b):
            return (float(cand[0]), float(cand[1]))
    return (float(p1[0]), float(p1[1]))


def self_intersection(polygon: ArrayLike) -> Point | None:
    """Where the ring crosses or touches itself, or ``None`` if it is simple.

    Catches proper crossings, a vertex touching another edge, repeated vertices and
    spikes (an edge folding back along the previous one). Vectorised over edge pairs.
    """
    p = as_ring(polygon)
    n = len(p)
    if n < 3:
        return None
    a, b = p, np.roll(p, -1, axis=0)
    eps = _eps(p)
    # Zero-length edges (repeated consecutive vertices).
    zero = np.flatnonzero(np.all(np.abs(b - a) <= 0, axis=1))
    if zero.size:
        v = p[zero[0]]
        return (float(v[0]), float(v[1]))
    # Spikes: consecutive edges collinear and pointing back.
    e = b - a
    e_next = np.roll(e, -1, axis=0)
    cross = e[:, 0] * e_next[:, 1] - e[:, 1] * e_next[:, 0]
    dot = np.einsum("ij,ij->i", e, e_next)
    spike = np.flatnonzero((np.abs(cross) <= eps) & (dot < 0))
    if spike.size:
        v = b[spike[0]]
        return (float(v[0]), float(v[1]))
    # Non-adjacent edge pairs.
    i, j = np.triu_indices(n, k=2)
    keep = ~((i == 0) & (j == n - 1))
    i, j = i[keep], j[keep]
    if i.size == 0:
        return None
    hit = segments_intersect(a[i], b[i], a[j], b[j], eps)
    if not hit.any():
        return None
    k = int(np.flatnonzero(hit)[0])
    return _intersection_point(a[i[k]], b[i[k]], a[j[k]], b[j[k]])


def is_simple(polygon: ArrayLike) -> bool:
    """True if the ring has at least 3 vertices, non-zero area and no self-intersection."""
    p = as_ring(polygon)
    if len(p) < 3 or abs(signed_area(p)) <= _eps(p):
        return False
    return self_intersection(p) is None


def point_in_polygon(points: ArrayLike, polygon: ArrayLike) -> NDArray[np.bool_] | bool:
    """Even-odd test of many points against one polygon.

    ``points`` is ``(2,)`` (returns a bool) or ``(n, 2)`` (returns a bool array). Points
    exactly on the boundary may go either way; use :func:`distance_to_polygons` when a
    tolerance matters.
    """
    pts = np.asarray(points, dtype=float)
    single = pts.ndim == 1
    pts = pts.reshape(-1, 2)
    ring = as_ring(polygon)
    a, b = ring, np.roll(ring, -1, axis=0)
    px, py = pts[:, 0:1], pts[:, 1:2]  # (n, 1) against (e,) edges
    ay, by = a[:, 1], b[:, 1]
    straddle = (ay > py) != (by > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = a[:, 0] + (py - ay) * (b[:, 0] - a[:, 0]) / (by - ay)
    inside = (np.count_nonzero(straddle & (px < x_cross), axis=1) % 2) == 1
    return bool(inside[0]) if single else inside


def _edges(polygons: Sequence[ArrayLike]) -> tuple[NDArray, NDArray]:
    rings = [as_ring(p) for p in polygons]
    if not rings:
        return np.zeros((0, 2)), np.zeros((0, 2))
    a = np.concatenate(rings)
    b = np.concatenate([np.roll(r, -1, axis=0) for r in rings])
    return a, b


def _point_segment_distance(pts: NDArray, a: NDArray, b: NDArray) -> NDArray:
    """Distances from each point (n, 2) to each segment (e, 2) -> (n, e)."""
    ab = b - a
    len2 = np.einsum("ij,ij->i", ab, ab)
    len2 = np.where(len2 > 0, len2, 1.0)
    ap = pts[:, None, :] - a[None, :, :]
    t = np.clip(np.einsum("nej,ej->ne", ap, ab) / len2, 0.0, 1.0)
    closest = a[None, :, :] + t[..., None] * ab[None, :, :]
    d = pts[:, None, :] - closest
    return np.sqrt(np.einsum("nej,nej->ne", d, d))


def distance_to_polygons(
    points: ArrayLike, polygons: Sequence[ArrayLike], signed: bool = False
) -> NDArray[np.float64]:
    """Distance from each of ``points`` (n, 2) to the nearest polygon (n,).

    A point inside a polygon has distance 0, or minus its depth (distance to that
    polygon's boundary) when ``signed`` is true. No polygons: ``inf`` everywhere.
    Work is chunked so memory stays bounded for many points times many edges.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    out = np.full(len(pts), np.inf)
    a, b = _edges(polygons)
    if len(a) == 0 or len(pts) == 0:
        return out
    chunk = max(1, 2_000_000 // len(a))
    for s in range(0, len(pts), chunk):
        out[s : s + chunk] = _point_segment_distance(pts[s : s + chunk], a, b).min(axis=1)
    inside = np.zeros(len(pts), dtype=bool)
    for poly in polygons:
        inside |= point_in_polygon(pts, poly)
    out[inside] = -out[inside] if signed else 0.0
    return out


def segment_intersects_polygon(
    a: ArrayLike, b: ArrayLike, polygon: ArrayLike
) -> NDArray[np.bool_] | bool:
    """Does segment a-b cross, touch or lie inside ``polygon``?

    ``a`` and ``b`` are ``(2,)`` (returns a bool) or ``(n, 2)`` (returns a bool array).
    """
    a_arr = np.asarray(a, dtype=float)
    single = a_arr.ndim == 1 and np.asarray(b).ndim == 1
    a_arr = a_arr.reshape(-1, 2)
    b_arr = np.asarray(b, dtype=float).reshape(-1, 2)
    ring = as_ring(polygon)
    ea, eb = ring, np.roll(ring, -1, axis=0)
    hit = segments_intersect(a_arr[:, None, :], b_arr[:, None, :], ea[None], eb[None])
    result = hit.any(axis=1) | point_in_polygon(a_arr, ring)
    return bool(result[0]) if single else result


def _drop_collinear(p: NDArray) -> NDArray:
    """Remove vertices lying on the line through their neighbours (shape unchanged)."""
    eps = _eps(p)
    while len(p) > 3:
        cross = _orient(np.roll(p, 1, axis=0), p, np.roll(p, -1, axis=0))
        flat = np.flatnonzero(np.abs(cross) <= eps)
        if flat.size == 0:
            break
        p = np.delete(p, flat[0], axis=0)
    return p


def _triangulate_indices(p: NDArray) -> list[tuple[int, int, int]]:
    """Ear clipping of a CCW simple ring; returns vertex-index triangles (CCW)."""
    eps = _eps(p)
    idx = list(range(len(p)))
    tris: list[tuple[int, int, int]] = []
    while len(idx) > 3:
        m = len(idx)
        ring = p[idx]
        prev, nxt = np.roll(ring, 1, axis=0), np.roll(ring, -1, axis=0)
        convex = _orient(prev, ring, nxt) > eps
        ear = -1
        for k in np.flatnonzero(convex):
            a, b, c = prev[k], ring[k], nxt[k]
            others = np.delete(ring, [(k - 1) % m, k, (k + 1) % m], axis=0)
            # Ignore vertices coinciding with the ear's corners (self-touching rings).
            same = np.zeros(len(others), dtype=bool)
            for corner in (a, b, c):
                same |= np.all(np.abs(others - corner) <= 0, axis=1)
            others = others[~same]
            inside = (
                (_orient(a, b, others) >= -eps)
                & (_orient(b, c, others) >= -eps)
                & (_orient(c, a, others) >= -eps)
            )
            if not inside.any():
                ear = int(k)
                break
        if ear < 0:
            raise ValueError("polygon is not simple; cannot triangulate it")
        tris.append((idx[(ear - 1) % m], idx[ear], idx[(ear + 1) % m]))
        del idx[ear]
    tris.append((idx[0], idx[1], idx[2]))
    return tris


def _pt(p: NDArray, i: int) -> Point:
    return (float(p[i, 0]), float(p[i, 1]))


def triangulate(polygon: ArrayLike) -> list[Triangle]:
    """Split a simple polygon (concave allowed, either orientation) into CCW triangles.

    Ear clipping after dropping collinear vertices; the triangles' areas sum to the
    polygon's. Raises ``ValueError`` for a ring that is not simple.
    """
    p = _drop_collinear(ccw(polygon))
    if len(p) < 3 or abs(signed_area(p)) <= _eps(p):
        raise ValueError("polygon has fewer than 3 vertices or zero area")
    return [(_pt(p, i), _pt(p, j), _pt(p, k)) for i, j, k in _triangulate_indices(p)]


def _is_convex(p: NDArray, eps: float) -> bool:
    cross = _orient(np.roll(p, 1, axis=0), p, np.roll(p, -1, axis=0))
    return bool(np.all(cross >= -eps))


def _merge(a: list[int], b: list[int], u: int, v: int) -> list[int]:
    """Merge piece a (holding edge u->v) and piece b (holding v->u) across that edge."""
    ia = a.index(v)
    a_rot = a[ia:] + a[:ia]  # starts at v, ends at u
    ib = b.index(u)
    b_rot = b[ib:] + b[:ib]  # starts at u, ends at v
    return a_rot + b_rot[1:-1]


def convex_decompose(polygon: ArrayLike) -> list[tuple[Point, ...]]:
    """Split a simple polygon into convex CCW pieces (Hertel–Mehlhorn).

    Starts from the ear-clipping triangulation and removes every diagonal whose removal
    keeps both sides convex; at most 4x the optimal number of pieces, usually far fewer
    than the triangles. A convex polygon comes back as one piece.
    """
    p = _drop_collinear(ccw(polygon))
    if len(p) < 3 or abs(signed_area(p)) <= _eps(p):
        raise ValueError("polygon has fewer than 3 vertices or zero area")
    eps = _eps(p)
    if _is_convex(p, eps):
        return [tuple(_pt(p, i) for i in range(len(p)))]
    pieces: list[list[int] | None] = [list(t) for t in _triangulate_indices(p)]
    merged = True
    while merged:
        merged = False
        owner: dict[tuple[int, int], int] = {}
        for n, piece in enumerate(pieces):
            if piece is None:
                continue
            for k in range(len(piece)):
                owner[(piece[k], piece[(k + 1) % len(piece)])] = n
        for (u, v), na in owner.items():
            nb = owner.get((v, u))
            if nb is None or pieces[na] is None or pieces[nb] is None or na == nb:
                continue
            cand = _merge(pieces[na], pieces[nb], u, v)
            if _is_convex(p[cand], eps):
                pieces[na], pieces[nb] = cand, None
                merged = True
                break
    return [tuple(_pt(p, i) for i in piece) for piece in pieces if piece is not None]


def free_space_components(
    width: float, height: float, polygons: Sequence[ArrayLike], radius: float
) -> list:
    """Connected pieces of the space where a disc of ``radius`` can put its centre.

    The arena ``[0, width] x [0, height]`` shrunk by ``radius`` minus every polygon
    inflated by ``radius``; returns shapely polygons (possibly with holes), largest first.
    """
    import shapely
    from shapely.geometry import Polygon, box

    if width <= 2 * radius or height <= 2 * radius:
        return []
    free = box(radius, radius, width - radius, height - radius)
    if polygons:
        inflated = shapely.union_all(
            [Polygon(as_ring(p)).buffer(radius, quad_segs=16) for p in polygons]
        )
        free = free.difference(inflated)
    parts = [g for g in getattr(free, "geoms", [free]) if g.area > 0]
    return sorted(parts, key=lambda g: -g.area)


def component_index(components: Sequence, points: ArrayLike) -> NDArray[np.int64]:
    """Index into ``components`` of the piece strictly containing each point, else -1."""
    import shapely

    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    out = np.full(len(pts), -1, dtype=np.int64)
    for n, comp in enumerate(components):
        todo = out < 0
        if not todo.any():
            break
        inside = shapely.contains_xy(comp, pts[todo, 0], pts[todo, 1])
        out[np.flatnonzero(todo)[inside]] = n
    return out
