"""The space-time search's map work, compiled: which moves keep a disc off the obstacles,
the moves pushed away from the nearest edge, the occupancy tests, and a search node's
whole set of moves with their D and waypoints (:func:`moves`).

Each kernel does the arithmetic of its numpy reference in :class:`planner.spacetime.MapView`
or :class:`planner.spacetime.Occupancy` (``feasible_numpy``, ``pushed_numpy``,
``moves_numpy``, ``free_numpy``, ``can_wait_numpy``) in the same order, without fast-math,
so both give the same bits (tested). The search asks them thousands of times a plan, each
time for a few dozen moves against a few dozen edges: numpy's per-call cost was most of a
plan.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from planner.kernels import (
    _crosses,  # segments_cross for one pair
    geodesic_query,
    local_geodesic,
)
from planner.kernels import _seg_dist as _point_segment  # point_segment_distance, one pair


@numba.njit(cache=True)
def _segment_segment(p0x, p0y, p1x, p1y, q0x, q0y, q1x, q1y):  # noqa: ANN001, ANN202
    """``planner.geometry.segment_segment_distance`` for one pair of segments."""
    if _crosses(p0x, p0y, p1x, p1y, q0x, q0y, q1x, q1y, 0.0):
        return 0.0
    return min(
        min(
            _point_segment(p0x, p0y, q0x, q0y, q1x, q1y),
            _point_segment(p1x, p1y, q0x, q0y, q1x, q1y),
        ),
        min(
            _point_segment(q0x, q0y, p0x, p0y, p1x, p1y),
            _point_segment(q1x, q1y, p0x, p0y, p1x, p1y),
        ),
    )


@numba.njit(cache=True)
def _near(edges, px, py, reach):  # noqa: ANN001, ANN202 - a numba kernel
    """Indices of the edges within ``reach`` of the point, and the nearest one's distance."""
    keep = np.empty(edges.shape[0], dtype=np.int64)
    n = 0
    nearest = math.inf
    for e in range(edges.shape[0]):
        d = _point_segment(px, py, edges[e, 0, 0], edges[e, 0, 1], edges[e, 1, 0], edges[e, 1, 1])
        if d <= reach:
            keep[n] = e
            n += 1
            nearest = min(nearest, d)
    return keep[:n], nearest


@numba.njit(cache=True)
def feasible(p, q, edges, reach, c, width, height):  # noqa: ANN001, ANN201 - a numba kernel
    """Do the straight moves ``p → q`` ``(C, 2)`` keep a disc of radius ``c`` on the
    table and off the edges (from a ``p`` nearer than ``c``: no nearer than ``p`` is)?
    ``reach``: how far from ``p`` an edge can matter."""
    n = q.shape[0]
    ok = np.empty(n, dtype=np.bool_)
    for k in range(n):
        ok[k] = q[k, 0] >= c and q[k, 0] <= width - c and q[k, 1] >= c and q[k, 1] <= height - c
    near, inside = _near(edges, p[0], p[1], reach)
    if len(near) == 0:
        return ok
    for k in range(n):
        d = math.inf
        for e in near:
            d = min(
                d,
                _segment_segment(
                    p[0], p[1], q[k, 0], q[k, 1],
                    edges[e, 0, 0], edges[e, 0, 1], edges[e, 1, 0], edges[e, 1, 1],
                ),
            )  # fmt: skip
        ok[k] = ok[k] and (d > c if inside > c else d >= inside)
    return ok


@numba.njit(cache=True)
def pushed(p, q, edges, reach, pushes, step):  # noqa: ANN001, ANN201 - a numba kernel
    """Each ``q`` ``(A, 2)`` and copies pushed by ``pushes`` (lengths) away from the edge
    nearest to the middle of ``p → q``, pulled back to at most ``step`` from ``p``
    (``(A · len(pushes), 2)``); ``q`` itself when no edge is within ``reach`` of ``p``."""
    near, _ = _near(edges, p[0], p[1], reach)
    if len(near) == 0:
        return q.copy()
    a_n, k_n = q.shape[0], len(pushes)
    out = np.empty((a_n * k_n, 2))
    for i in range(a_n):
        mx, my = 0.5 * (p[0] + q[i, 0]), 0.5 * (p[1] + q[i, 1])
        best, fx, fy = math.inf, 0.0, 0.0
        for e in near:
            ax, ay = edges[e, 0, 0], edges[e, 0, 1]
            abx, aby = edges[e, 1, 0] - ax, edges[e, 1, 1] - ay
            s = ((mx - ax) * abx + (my - ay) * aby) / max(abx * abx + aby * aby, 1e-12)
            s = min(max(s, 0.0), 1.0)
            footx, footy = ax + s * abx, ay + s * aby
            dx, dy = mx - footx, my - footy
            dist = math.sqrt(dx * dx + dy * dy)
            if dist < best:
                best, fx, fy = dist, footx, footy
        awx, awy = mx - fx, my - fy
        length = max(math.sqrt(awx * awx + awy * awy), 1e-9)
        awx, awy = awx / length, awy / length
        for j in range(k_n):
            ox, oy = q[i, 0] + pushes[j] * awx, q[i, 1] + pushes[j] * awy
            vx, vy = ox - p[0], oy - p[1]
            d = math.sqrt(vx * vx + vy * vy)
            f = min(1.0, step / max(d, 1e-12))
            out[i * k_n + j, 0] = p[0] + vx * f
            out[i * k_n + j, 1] = p[1] + vy * f
    return out


@numba.njit(cache=True)
def free(p, q, a0, a1, standing, contact, contact_standing, reach):  # noqa: ANN001, ANN201
    """Are the moves ``p → q`` ``(C, 2)`` over one step clear of the robots moving from
    ``a0`` to ``a1`` ``(H, 2)`` meanwhile and of the ``standing`` discs ``(K, 2)``: every
    swept gap above that robot's ``contact`` ``(H,)`` (``contact_standing`` ``(K,)``)?
    Robots and discs beyond ``reach`` of ``p`` are skipped."""
    n = q.shape[0]
    ok = np.ones(n, dtype=np.bool_)
    for h in range(a0.shape[0]):
        ex, ey = a0[h, 0] - p[0], a0[h, 1] - p[1]
        if not math.sqrt(ex * ex + ey * ey) <= reach:
            continue
        for k in range(n):
            d0x, d0y = p[0] - a0[h, 0], p[1] - a0[h, 1]
            dvx = (q[k, 0] - p[0]) - (a1[h, 0] - a0[h, 0])
            dvy = (q[k, 1] - p[1]) - (a1[h, 1] - a0[h, 1])
            vv = dvx * dvx + dvy * dvy
            t = -(d0x * dvx + d0y * dvy) / (vv if vv > 0 else 1.0)
            t = min(max(t, 0.0), 1.0)
            gx, gy = d0x + t * dvx, d0y + t * dvy
            if not math.sqrt(gx * gx + gy * gy) > contact[h]:
                ok[k] = False
    for h in range(standing.shape[0]):
        ex, ey = standing[h, 0] - p[0], standing[h, 1] - p[1]
        if not math.sqrt(ex * ex + ey * ey) <= reach:
            continue
        for k in range(n):
            d = _point_segment(standing[h, 0], standing[h, 1], p[0], p[1], q[k, 0], q[k, 1])
            if not d > contact_standing[h]:
                ok[k] = False
    return ok


@numba.njit(cache=True)
def can_wait(p, traj, t, most, contact):  # noqa: ANN001, ANN201 - a numba kernel
    """How many steps from ``t`` on (at most ``most``) a disc standing at ``p`` stays
    clear (gaps above each robot's ``contact`` ``(H,)``) of the trajectories ``traj``
    ``(T + 1, H, 2)``, parked on their last row after ``T``."""
    last = traj.shape[0] - 1
    for k in range(most):
        r0, r1 = min(t + k, last), min(t + k + 1, last)
        for h in range(traj.shape[1]):
            d = _point_segment(
                p[0], p[1], traj[r0, h, 0], traj[r0, h, 1], traj[r1, h, 0], traj[r1, h, 1]
            )
            if d <= contact[h]:
                return k
    return most


@numba.njit(cache=True)
def _advance(points, pred, first, px, py, length):  # noqa: ANN001, ANN202 - a numba kernel
    """``planner.spacetime.advance``: the point ``length`` along the shortest path from
    p (first waypoint ``first``); ``pred`` empty: the table has none."""
    goal_idx = points.shape[0] - 1
    qx, qy, rem, k = px, py, length, first
    while True:
        ux, uy = points[k, 0], points[k, 1]
        seg = math.sqrt((ux - qx) ** 2 + (uy - qy) ** 2)
        if seg >= rem:
            f = rem / seg
            return qx + (ux - qx) * f, qy + (uy - qy) * f
        rem -= seg
        qx, qy = ux, uy
        if k == goal_idx or pred.shape[0] == 0 or pred[k] < 0:
            return qx, qy
        k = pred[k]


@numba.njit(cache=True)
def _least_pushed(p, q, edges, pushes, geo):  # noqa: ANN001, ANN202 - a numba kernel
    """``MapView.least_pushed``: each ``q`` pushed by the least of ``pushes`` (lengths)
    that makes p → q feasible; those no push makes feasible left out. ``geo``: (radius,
    step, contact margin, width, height)."""
    r, v, margin, width, height = geo[0], geo[1], geo[2], geo[3], geo[4]
    cand = pushed(p, q, edges, v + 2.0 * r, pushes, v)
    if cand.shape[0] == q.shape[0]:
        return q
    c = r * (1.0 + margin)
    ok = feasible(p, cand, edges, v + c + 1.0, c, width, height)
    k = pushes.shape[0]
    out = np.empty((q.shape[0], 2))
    n = 0
    for i in range(q.shape[0]):
        for j in range(k):
            if ok[i * k + j]:
                out[n, 0], out[n, 1] = cand[i * k + j, 0], cand[i * k + j, 1]
                n += 1
                break
    return out[:n]


@numba.njit(cache=True)
def moves(  # noqa: ANN201, PLR0913 - a numba kernel
    pos,
    d,
    wp,
    points,
    dist,
    pred,
    canon,
    goal,
    edges,
    graph_edges,
    graph_eps,
    offsets,
    advances,
    pushes,
    geo,
    goal_tol,
):  # noqa: ANN001
    """``MapView.moves_numpy`` in one call: the moves from ``pos`` the map allows towards
    a cost-to-go table's goal (its ``points``, ``dist``, ``pred``; ``canon``: each
    point's index as the table's coordinate index has it), waiting first: end points,
    their D, first waypoints (-1: none) and lengths. ``offsets`` (S, 2): the side steps;
    ``advances``: shares of a step along the path; ``pushes`` and ``geo`` as
    :func:`_least_pushed`."""
    r, v, margin, width, height = geo[0], geo[1], geo[2], geo[3], geo[4]
    c = r * (1.0 + margin)
    ahead = np.empty((0, 2))
    if d > 1e-9 and wp >= 0:
        raw = np.empty((advances.shape[0], 2))
        for a in range(advances.shape[0]):
            raw[a, 0], raw[a, 1] = _advance(points, pred, wp, pos[0], pos[1], advances[a] * v)
        ahead = _least_pushed(pos, raw, edges, pushes, geo)
    lattice = 0.25 * v
    side = np.empty((offsets.shape[0], 2))
    n_side = 0
    for k in range(offsets.shape[0]):
        sx = np.rint((pos[0] + offsets[k, 0]) / lattice) * lattice
        sy = np.rint((pos[1] + offsets[k, 1]) / lattice) * lattice
        dd = math.sqrt((sx - pos[0]) ** 2 + (sy - pos[1]) ** 2)
        if not (dd > 0.2 * v and dd <= v):
            continue
        if ahead.shape[0]:
            nearest = math.inf
            for a in range(ahead.shape[0]):
                da = math.sqrt((sx - ahead[a, 0]) ** 2 + (sy - ahead[a, 1]) ** 2)
                nearest = min(nearest, da)
            if not nearest > 0.1 * v:
                continue
        side[n_side, 0], side[n_side, 1] = sx, sy
        n_side += 1
    side = side[:n_side]
    if n_side:
        ok = feasible(pos, side, edges, v + c + 1.0, c, width, height)
        side = side[ok]
    n = 1 + ahead.shape[0] + side.shape[0]
    cand = np.empty((n, 2))
    cand[0, 0], cand[0, 1] = pos[0], pos[1]
    cand[1 : 1 + ahead.shape[0]] = ahead
    cand[1 + ahead.shape[0] :] = side
    built = local_geodesic(
        points.reshape(1, points.shape[0], 2),
        dist.reshape(1, dist.shape[0]),
        pos.reshape(1, 2),
        np.array([d]),
        np.array([v + 1.0]),
        graph_edges,
        graph_eps,
    )
    pts, dd_, n_pts, pu, pe, _, ptr, side_, perm, score_lo, kept = built
    dc2, arg2 = geodesic_query(
        cand.reshape(1, n, 2), pts, dd_, n_pts, pos.reshape(1, 2), perm, score_lo, ptr,
        pe, side_, graph_eps,
    )  # fmt: skip
    dc, wc = dc2[0].copy(), np.empty(n, dtype=np.int64)
    for k in range(n):
        wc[k] = canon[kept[0, max(arg2[0, k], 0)]] if n_pts[0] > 0 else -1
    dc[0], wc[0] = d, wp
    goal_idx = points.shape[0] - 1
    keep = np.empty(n, dtype=np.bool_)
    for k in range(n):
        gd = math.sqrt((cand[k, 0] - goal[0]) ** 2 + (cand[k, 1] - goal[1]) ** 2)
        if dc[k] <= 1e-9 or gd <= goal_tol:
            dc[k], wc[k] = 0.0, goal_idx
        keep[k] = math.isfinite(dc[k]) or k == 0
    cand, dc, wc = cand[keep], dc[keep], wc[keep]
    length = np.empty(cand.shape[0])
    for k in range(cand.shape[0]):
        length[k] = math.sqrt((cand[k, 0] - pos[0]) ** 2 + (cand[k, 1] - pos[1]) ** 2)
    return cand, dc, wc, length


def as_points(a: NDArray) -> NDArray[np.float64]:
    """A C-contiguous float64 copy (or view) of ``a``, as the kernels take it."""
    return np.ascontiguousarray(a, dtype=np.float64)
