"""Compiled (numba) kernels of the planner's hot loop: one call per swarm run.

The numpy code in :mod:`planner.fitness`, :mod:`planner.visibility` and
:mod:`planner.optimizers` states the equations and stays the reference; these kernels
compute the same quantities in one pass per candidate, without the ~60 temporary arrays
an iteration costs in numpy (``khsim bench planner`` shows both). The tests compare each
kernel with its reference on real planner states (agreement to ~1e-12, not bit for bit:
BLAS and the order of a few sums differ).

A planning step is one call of :func:`hybrid_minimise` (every fitness evaluation, random
draw and swarm move of the T iterations) after one of :func:`local_geodesic` (the step's
exact cost-to-go data). Rewriting a kernel for speed keeps its arithmetic, operation for
operation, so a step's moves stay the same bit for bit: work is skipped only where it
provably changes no value (far teammates, geodesic points that cannot win, crossing
tests of points that cannot win). ``error_model="numpy"``: a division by zero would
give inf or nan instead of raising (none happens: every divisor is guarded), which lets
the compiler vectorise the loops.

Compiled on first use and cached beside this file (``cache=True``), so only the first
process after an install pays the compile (a few seconds).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

from planner.pcg64 import pcg64_next as _pcg64_next  # noqa: F401 - the tests step it
from planner.pcg64 import raw_into, to_double, to_float32
from planner.pcg64 import uniform as _uniform  # noqa: F401
from planner.pcg64 import uniform_f32 as _uniform_f32  # noqa: F401

INF = math.inf


@njit(cache=True, inline="always", error_model="numpy")
def _seg_dist(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    """Distance from p to segment a-b."""
    abx, aby = bx - ax, by - ay
    apx, apy = px - ax, py - ay
    len2 = abx * abx + aby * aby
    if len2 <= 0.0:
        len2 = 1.0
    t = (apx * abx + apy * aby) / len2
    t = min(max(t, 0.0), 1.0)
    dx, dy = apx - t * abx, apy - t * aby
    return math.sqrt(dx * dx + dy * dy)


@njit(cache=True, inline="always", error_model="numpy")
def _geodesic(
    nx: float,
    ny: float,
    cx: float,
    cy: float,
    pts: NDArray,
    dist: NDArray,
    n_pts: int,
    perm: NDArray,
    score_lo: NDArray,
    ptr: NDArray,
    pair_e: NDArray,
    side: NDArray,
    eps: float,
) -> tuple[float, int]:
    """D at n and the index of its first waypoint (-1 if none is visible), using the
    kept points and the (point, edge) crossing pairs of one robot (point u's pairs are
    ``ptr[u]:ptr[u + 1]``).

    D = min over the points u not cut off from n of |n − u| + D(u), the first index
    among equal totals. The points are visited by their score at the centre c
    (``perm``); |n − u| + D(u) ≥ ``score_lo`` − |n − c|, so the visit stops once that
    bound passes the best total, and only a point that would improve on the best has its
    pairs tested: the answer of testing every pair of every point, at a fraction of the
    work."""
    ddx, ddy = nx - cx, ny - cy
    rn = math.sqrt(ddx * ddx + ddy * ddy)
    best, arg = INF, -1
    for s in range(n_pts):
        if score_lo[s] - rn > best:
            break
        u = perm[s]
        ux, uy = pts[u, 0], pts[u, 1]
        dx, dy = nx - ux, ny - uy
        t = math.sqrt(dx * dx + dy * dy) + dist[u]
        better = t < best or (t == best and u < arg)
        if better and not _cut(nx, ny, ux, uy, pair_e, side, ptr[u], ptr[u + 1], eps):
            best, arg = t, u
    return best, arg


@njit(cache=True, inline="always", error_model="numpy")
def _cut(
    nx: float,
    ny: float,
    ux: float,
    uy: float,
    pair_e: NDArray,
    side: NDArray,
    start: int,
    stop: int,
    eps: float,
) -> bool:
    """Does one of the edges ``pair_e[start:stop]`` properly cross the segment n→u?
    (:func:`_crosses` with the edge's side of u folded into ``side``.)"""
    for k in range(start, stop):
        q0x, q0y = pair_e[k, 0, 0], pair_e[k, 0, 1]
        q1x, q1y = pair_e[k, 1, 0], pair_e[k, 1, 1]
        dqx, dqy = q1x - q0x, q1y - q0y
        rx, ry = nx - q0x, ny - q0y
        d1 = (dqx * ry - dqy * rx) * side[k]
        if not d1 > eps:
            continue
        dpx, dpy = ux - nx, uy - ny
        d3 = dpx * (-ry) - dpy * (-rx)
        d4 = dpx * (q1y - ny) - dpy * (q1x - nx)
        if (d3 > eps and d4 < -eps) or (d3 < -eps and d4 > eps):
            return True
    return False


@njit(cache=True, error_model="numpy")
def geodesic_query(
    x: NDArray,
    pts: NDArray,
    dist: NDArray,
    n_pts: NDArray,
    ctr: NDArray,
    perm: NDArray,
    score_lo: NDArray,
    ptr: NDArray,
    pair_e: NDArray,
    side: NDArray,
    eps: float,
) -> tuple[NDArray, NDArray]:
    """:meth:`planner.visibility.LocalCostToGo.query_waypoint` for ``x`` (B, N, 2):
    D (B, N) and the waypoint index (B, N), -1 where none is visible."""
    b, n = x.shape[0], x.shape[1]
    d = np.empty((b, n))
    arg = np.empty((b, n), dtype=np.int64)
    for i in range(b):
        for j in range(n):
            d[i, j], arg[i, j] = _geodesic(
                x[i, j, 0],
                x[i, j, 1],
                ctr[i, 0],
                ctr[i, 1],
                pts[i],
                dist[i],
                n_pts[i],
                perm[i],
                score_lo[i],
                ptr[i],
                pair_e[i],
                side[i],
                eps,
            )
    return d, arg


@njit(cache=True, error_model="numpy")
def capsule_pairs(
    cx: float, cy: float, reach: float, pts: NDArray, edges: NDArray
) -> tuple[NDArray, NDArray]:
    """(point, edge) pairs where the edge passes within ``reach`` of the segment c→u
    (u = each point): a superset of the edges that can cut a segment from a point of the
    disc B(c, reach) to u, so the crossing tests against them are exact. Edges with an
    end at u are left out (a segment ending at u cannot properly cross them)."""
    m, e = pts.shape[0], edges.shape[0]
    iu = np.empty(m * e, dtype=np.int64)
    ie = np.empty(m * e, dtype=np.int64)
    lim = reach * (1.0 + 1e-9)
    # An edge whose box is farther than ``far`` from the box of c→u along an axis is
    # farther than ``lim`` from the segment: its four distances need not be computed
    # (they all exceed ``lim``, rounding included), only the crossing test.
    far = lim + 1e-6 * (1.0 + abs(lim))
    d_centre = np.empty(e)  # c to each edge: the same for every point
    box = np.empty((e, 4))
    for j in range(e):
        ax, ay = edges[j, 0, 0], edges[j, 0, 1]
        bx, by = edges[j, 1, 0], edges[j, 1, 1]
        d_centre[j] = _seg_dist(cx, cy, ax, ay, bx, by)
        box[j, 0], box[j, 1] = min(ax, bx), max(ax, bx)
        box[j, 2], box[j, 3] = min(ay, by), max(ay, by)
    k = 0
    for u in range(m):
        ux, uy = pts[u, 0], pts[u, 1]
        sx0, sx1, sy0, sy1 = min(cx, ux), max(cx, ux), min(cy, uy), max(cy, uy)
        for j in range(e):
            ax, ay = edges[j, 0, 0], edges[j, 0, 1]
            bx, by = edges[j, 1, 0], edges[j, 1, 1]
            if (ax == ux and ay == uy) or (bx == ux and by == uy):
                continue
            gap = max(max(box[j, 0] - sx1, sx0 - box[j, 1]), max(box[j, 2] - sy1, sy0 - box[j, 3]))
            if gap > far:
                if _crosses(cx, cy, ux, uy, ax, ay, bx, by, 0.0):
                    iu[k], ie[k] = u, j
                    k += 1
                continue
            d = min(
                min(d_centre[j], _seg_dist(ux, uy, ax, ay, bx, by)),
                min(_seg_dist(ax, ay, cx, cy, ux, uy), _seg_dist(bx, by, cx, cy, ux, uy)),
            )
            if d > lim and not _crosses(cx, cy, ux, uy, ax, ay, bx, by, 0.0):
                continue
            iu[k], ie[k] = u, j
            k += 1
    return iu[:k], ie[:k]


@njit(cache=True, error_model="numpy")
def capsule_pairs_reference(
    cx: float, cy: float, reach: float, pts: NDArray, edges: NDArray
) -> tuple[NDArray, NDArray]:
    """:func:`capsule_pairs` with all four distances of every (point, edge) pair (the
    tests compare)."""
    m, e = pts.shape[0], edges.shape[0]
    iu = np.empty(m * e, dtype=np.int64)
    ie = np.empty(m * e, dtype=np.int64)
    lim = reach * (1.0 + 1e-9)
    k = 0
    for u in range(m):
        ux, uy = pts[u, 0], pts[u, 1]
        for j in range(e):
            ax, ay = edges[j, 0, 0], edges[j, 0, 1]
            bx, by = edges[j, 1, 0], edges[j, 1, 1]
            if (ax == ux and ay == uy) or (bx == ux and by == uy):
                continue
            d = min(
                min(_seg_dist(cx, cy, ax, ay, bx, by), _seg_dist(ux, uy, ax, ay, bx, by)),
                min(_seg_dist(ax, ay, cx, cy, ux, uy), _seg_dist(bx, by, cx, cy, ux, uy)),
            )
            if d > lim and not _crosses(cx, cy, ux, uy, ax, ay, bx, by, 0.0):
                continue
            iu[k], ie[k] = u, j
            k += 1
    return iu[:k], ie[:k]


@njit(cache=True, error_model="numpy")
def step_fitness(
    x: NDArray,
    centres: NDArray,
    step: NDArray,
    goals: NDArray,
    aims: NDArray,
    use_geo: NDArray,
    heading: NDArray,
    prev_moves: NDArray,
    edges: NDArray,
    n_edges: NDArray,
    team: NDArray,
    team_idx: NDArray,
    n_team: NDArray,
    geo_pts: NDArray,
    geo_dist: NDArray,
    geo_n_pts: NDArray,
    geo_ctr: NDArray,
    geo_perm: NDArray,
    geo_score: NDArray,
    geo_ptr: NDArray,
    geo_pair_e: NDArray,
    geo_side: NDArray,
    geo_eps: float,
    consts: NDArray,
) -> tuple[NDArray, NDArray]:
    """:meth:`planner.fitness.StepFitness.evaluate` for candidates ``x`` (B, N, 2).

    ``team_idx[i, :n_team[i]]`` are the rows of ``team`` that robot i's candidates can
    come near (see :func:`planner.fitness.near_teammates`; the others add nothing);
    ``consts`` = (radius, width, height, eta0, k_static, gamma, sigma, k_team, penalty,
    contact_margin, w1, w2, w3, w4). Returns fitness and violation depth, both (B, N)."""
    b, n = x.shape[0], x.shape[1]
    fit = np.empty((b, n))
    viol = np.empty((b, n))
    fitness_into(
        x, fit, viol, centres, step, goals, aims, use_geo, heading, prev_moves, edges,
        n_edges, team, team_idx, n_team, geo_pts, geo_dist, geo_n_pts, geo_ctr, geo_perm,
        geo_score, geo_ptr, geo_pair_e, geo_side, geo_eps, consts,
    )  # fmt: skip
    return fit, viol


@njit(cache=True, error_model="numpy")
def fitness_into(
    x: NDArray,
    fit: NDArray,
    viol: NDArray,
    centres: NDArray,
    step: NDArray,
    goals: NDArray,
    aims: NDArray,
    use_geo: NDArray,
    heading: NDArray,
    prev_moves: NDArray,
    edges: NDArray,
    n_edges: NDArray,
    team: NDArray,
    team_idx: NDArray,
    n_team: NDArray,
    geo_pts: NDArray,
    geo_dist: NDArray,
    geo_n_pts: NDArray,
    geo_ctr: NDArray,
    geo_perm: NDArray,
    geo_score: NDArray,
    geo_ptr: NDArray,
    geo_pair_e: NDArray,
    geo_side: NDArray,
    geo_eps: float,
    consts: NDArray,
) -> None:
    """:func:`step_fitness` into ``fit`` and ``viol`` (B, N)."""
    d_centre = np.empty(edges.shape[1])  # the centre to each edge: the same for every j
    for i in range(x.shape[0]):
        _fitness_row(
            i, x, fit, viol, d_centre, centres, step, goals, aims, use_geo, heading,
            prev_moves, edges, n_edges, team, team_idx, n_team, geo_pts, geo_dist, geo_n_pts,
            geo_ctr, geo_perm, geo_score, geo_ptr, geo_pair_e, geo_side, geo_eps, consts,
        )  # fmt: skip


@njit(cache=True, error_model="numpy")
def _fitness_row(
    i: int,
    x: NDArray,
    fit: NDArray,
    viol: NDArray,
    d_centre: NDArray,
    centres: NDArray,
    step: NDArray,
    goals: NDArray,
    aims: NDArray,
    use_geo: NDArray,
    heading: NDArray,
    prev_moves: NDArray,
    edges: NDArray,
    n_edges: NDArray,
    team: NDArray,
    team_idx: NDArray,
    n_team: NDArray,
    geo_pts: NDArray,
    geo_dist: NDArray,
    geo_n_pts: NDArray,
    geo_ctr: NDArray,
    geo_perm: NDArray,
    geo_score: NDArray,
    geo_ptr: NDArray,
    geo_pair_e: NDArray,
    geo_side: NDArray,
    geo_eps: float,
    consts: NDArray,
) -> None:
    """:func:`fitness_into` for swarm i; ``d_centre`` is scratch (one per edge)."""
    r, width, height = consts[0], consts[1], consts[2]
    eta0, k_static, gamma, sigma, k_team = consts[3], consts[4], consts[5], consts[6], consts[7]
    penalty, margin = consts[8], consts[9]
    w1, w2, w3, w4 = consts[10], consts[11], consts[12], consts[13]
    contact = r * (1.0 + margin)
    n = x.shape[1]
    cx, cy, v = centres[i, 0], centres[i, 1], step[i]
    acx, acy = cx - aims[i, 0], cy - aims[i, 1]
    ac_len = math.sqrt(acx * acx + acy * acy)
    for k in range(n_edges[i]):
        ax, ay = edges[i, k, 0, 0], edges[i, k, 0, 1]
        d_centre[k] = _seg_dist(cx, cy, ax, ay, edges[i, k, 1, 0], edges[i, k, 1, 1])
    for j in range(n):
        # The move: at most one step towards the candidate.
        dx, dy = x[i, j, 0] - cx, x[i, j, 1] - cy
        length = math.sqrt(dx * dx + dy * dy)
        scale = min(1.0, v / (length if length > 0 else 1.0))
        nx, ny = cx + dx * scale, cy + dy * scale
        # F1.
        if use_geo[i]:
            geo, _ = _geodesic(
                nx,
                ny,
                geo_ctr[i, 0],
                geo_ctr[i, 1],
                geo_pts[i],
                geo_dist[i],
                geo_n_pts[i],
                geo_perm[i],
                geo_score[i],
                geo_ptr[i],
                geo_pair_e[i],
                geo_side[i],
                geo_eps,
            )
            dist = min(geo, 1e9)
        else:
            gx, gy = nx - goals[i, 0], ny - goals[i, 1]
            dist = math.sqrt(gx * gx + gy * gy)
        f1 = 1.0 + dist / v
        # Walls and obstacle edges: clearance of n, contact of the swept segment c→n.
        wall = min(min(nx, width - nx), min(ny, height - ny))
        clear = wall
        violation = max(contact - wall, 0.0)
        if n_edges[i] > 0:
            seg_min = INF
            for k in range(n_edges[i]):
                ax, ay = edges[i, k, 0, 0], edges[i, k, 0, 1]
                bx, by = edges[i, k, 1, 0], edges[i, k, 1, 1]
                dn = _seg_dist(nx, ny, ax, ay, bx, by)
                clear = min(clear, dn)
                if _crosses(cx, cy, nx, ny, ax, ay, bx, by, 0.0):
                    seg = 0.0
                else:
                    seg = min(
                        min(dn, d_centre[k]),
                        min(
                            _seg_dist(ax, ay, cx, cy, nx, ny),
                            _seg_dist(bx, by, cx, cy, nx, ny),
                        ),
                    )
                seg_min = min(seg_min, seg)
            violation = max(violation, contact - seg_min)
        gap = max((clear - r) / v, 1e-6)
        f2 = k_static * (1.0 / gap - 1.0 / eta0) ** gamma if gap < eta0 else 0.0
        # F3: teammates' swept discs.
        f3 = 0.0
        for m in range(n_team[i]):
            k = team_idx[i, m]
            d0x, d0y = cx - team[i, k, 0, 0], cy - team[i, k, 0, 1]
            dvx = (nx - cx) - (team[i, k, 1, 0] - team[i, k, 0, 0])
            dvy = (ny - cy) - (team[i, k, 1, 1] - team[i, k, 0, 1])
            vv = dvx * dvx + dvy * dvy
            t = -(d0x * dvx + d0y * dvy) / (vv if vv > 0 else 1.0)
            t = min(max(t, 0.0), 1.0)
            sx, sy = d0x + t * dvx, d0y + t * dvy
            sd = math.sqrt(sx * sx + sy * sy)
            s = (sd - 2.0 * r) / v
            if s < sigma:
                f3 += k_team * (1.0 / max(s, 1e-6) - 1.0 / sigma) ** 2
            violation = max(violation, 2.0 * contact - sd)
        # F4: angle at the aim point, faded within a step of it; or the heading change.
        if heading[i]:
            px, py = prev_moves[i, 0], prev_moves[i, 1]
            mx, my = nx - cx, ny - cy
            denom = math.sqrt(px * px + py * py) * math.sqrt(mx * mx + my * my)
            f4 = math.atan2(abs(px * my - py * mx), px * mx + py * my) if denom > 0 else 0.0
        else:
            anx, any_ = nx - aims[i, 0], ny - aims[i, 1]
            an_len = math.sqrt(anx * anx + any_ * any_)
            denom = ac_len * an_len
            f4 = 0.0
            if denom > 0:
                cosang = (anx * acx + any_ * acy) / denom
                f4 = math.acos(min(max(cosang, -1.0), 1.0))
            f4 = f4 * min(1.0, an_len / v)
        total = w1 * f1 + w2 * f2 + w3 * f3 + w4 * f4
        if violation > 0:
            total = total + penalty * (1.0 + violation / v)
        fit[i, j] = total
        viol[i, j] = max(violation, 0.0)


@njit(cache=True, error_model="numpy")
def update_bests(
    x: NDArray,
    fit: NDArray,
    pbest_x: NDArray,
    pbest_f: NDArray,
    gbest_x: NDArray,
    gbest_f: NDArray,
) -> None:
    """Personal and global bests after an evaluation, in place (NaN counts as +inf)."""
    for i in range(x.shape[0]):
        _update_row(i, x, fit, pbest_x, pbest_f, gbest_x, gbest_f)


@njit(cache=True, error_model="numpy")
def _update_row(
    i: int,
    x: NDArray,
    fit: NDArray,
    pbest_x: NDArray,
    pbest_f: NDArray,
    gbest_x: NDArray,
    gbest_f: NDArray,
) -> None:
    """:func:`update_bests` for swarm i."""
    _, n, d = x.shape
    arg, best = 0, INF
    for j in range(n):
        f = fit[i, j]
        if f != f:
            f = INF
            fit[i, j] = f
        if f < pbest_f[i, j]:
            pbest_f[i, j] = f
            for k in range(d):
                pbest_x[i, j, k] = x[i, j, k]
        if pbest_f[i, j] < best:
            best, arg = pbest_f[i, j], j
    if best < gbest_f[i]:
        gbest_f[i] = best
        for k in range(d):
            gbest_x[i, k] = pbest_x[i, arg, k]


@njit(cache=True, error_model="numpy")
def hybrid_move(
    x: NDArray,
    v: NDArray,
    fit: NDArray,
    pbest_x: NDArray,
    gbest_x: NDArray,
    r: NDArray,
    rand: NDArray,
    frame: NDArray,
    lo: NDArray,
    hi: NDArray,
    vmax: NDArray,
    coef: NDArray,
    k: int,
) -> None:
    """One hybrid IPSO–IGSA move (Eq. 24–27 with Eq. 5–9 and 13–23), in place on x, v.

    ``r`` (4, B, N, D) holds φ1, φ2, φ3, β; ``rand`` (B, N, ≥K) the GSA weights; ``frame``
    (B, D) the GSA frame scale; ``coef`` = (w_min, w_max, c1, c2, c3, c4, G, ε). Then v is clamped
    to ±vmax, x moves, and a coordinate leaving [lo, hi] is clipped with its v zeroed.
    Non-finite fitness weighs like the worst finite agent (all equal if none is finite)."""
    b, n, d = x.shape
    kk = max(1, min(k, n))
    f, mass, dist = np.empty(n), np.empty(n), np.empty(n)
    xf, new_v = np.empty((n, d)), np.empty((n, d))
    rand_t = np.empty((kk, n), dtype=rand.dtype)
    acc = np.empty((n, d))
    for i in range(b):
        if coef[5] != 0.0:
            for j in range(n):
                for a in range(kk):
                    rand_t[a, j] = rand[i, j, a]
        _move_row(
            i, x, v, fit, pbest_x, gbest_x, r[:, i], rand_t, frame, lo, hi, vmax, coef, k,
            f, mass, xf, dist, new_v, acc,
        )  # fmt: skip


@njit(cache=True, error_model="numpy")
def _move_row(
    i: int,
    x: NDArray,
    v: NDArray,
    fit: NDArray,
    pbest_x: NDArray,
    gbest_x: NDArray,
    r: NDArray,
    rand_t: NDArray,
    frame: NDArray,
    lo: NDArray,
    hi: NDArray,
    vmax: NDArray,
    coef: NDArray,
    k: int,
    f: NDArray,
    mass: NDArray,
    xf: NDArray,
    dist: NDArray,
    new_v: NDArray,
    acc: NDArray,
) -> None:
    """:func:`hybrid_move` for swarm i, given its draws: ``r`` (4, N, D) and the GSA
    weights ``rand_t`` (≥K, N) (row a weighs the a-th heaviest agent). ``f``, ``mass``,
    ``dist`` (N,), ``xf``, ``new_v`` and ``acc`` (N, D) are scratch (``new_v``: every
    particle's velocity before any of them moves)."""
    _, n, d = x.shape
    k = max(1, min(k, n))
    order = _heaviest(fit[i], f, mass, k)
    new_v[:] = 0.0
    if coef[4] != 0.0:
        _pso_part(i, x, v, pbest_x, gbest_x, r, coef, dist, new_v)
    if coef[5] != 0.0:
        _gsa_part(i, x, v, r, rand_t, frame, coef, order, mass, xf, new_v, acc)
    for j in range(n):
        for q in range(d):
            vq = min(max(new_v[j, q], -vmax[i, q]), vmax[i, q])
            xq = x[i, j, q] + vq
            if xq < lo[i, q] or xq > hi[i, q]:
                xq = min(max(xq, lo[i, q]), hi[i, q])
                vq = 0.0
            x[i, j, q] = xq
            v[i, j, q] = vq


@njit(cache=True, error_model="numpy")
def _heaviest(fit: NDArray, f: NDArray, mass: NDArray, k: int) -> NDArray:
    """Masses (Eq. 14–16) of one swarm: the ``k`` heaviest agents, heaviest first (ties
    in index order), their masses M into ``mass``; ``f`` gets the fitness with
    non-finite values replaced by the worst finite one (0 if none is finite)."""
    n = fit.shape[0]
    worst_f = -INF
    for j in range(n):
        if math.isfinite(fit[j]) and fit[j] > worst_f:
            worst_f = fit[j]
    for j in range(n):
        fj = fit[j]
        f[j] = fj if math.isfinite(fj) else (worst_f if worst_f > -INF else 0.0)
    order = np.argsort(f, kind="mergesort")[:k]
    best, worst = f[order[0]], f.max()
    span = best - worst
    total_m = 0.0
    for j in range(n):
        total_m += 1.0 if span == 0 else (f[j] - worst) / span
    if not total_m > 0:
        total_m = 1.0
    for a in range(k):
        mass[a] = (1.0 if span == 0 else (f[order[a]] - worst) / span) / total_m
    return order


@njit(cache=True, error_model="numpy")
def _pso_part(
    i: int,
    x: NDArray,
    v: NDArray,
    pbest_x: NDArray,
    gbest_x: NDArray,
    r: NDArray,
    coef: NDArray,
    dist: NDArray,
    new_v: NDArray,
) -> None:
    """Adds C3 φ3 V_PSO (adaptive inertia, Eq. 5–7) of swarm i to ``new_v`` (``r``:
    its draws, (4, N, D))."""
    _, n, d = x.shape
    w_min, w_max, c1, c2, c3 = coef[0], coef[1], coef[2], coef[3], coef[4]
    dmax = 0.0
    for j in range(n):
        s = 0.0
        for q in range(d):
            s += (gbest_x[i, q] - x[i, j, q]) ** 2
        dist[j] = math.sqrt(s)
        dmax = max(dmax, dist[j])
    for j in range(n):
        w = w_min + (w_max - w_min) * dist[j] / (dmax if dmax > 0 else 1.0)
        for q in range(d):
            vp = (
                w * v[i, j, q]
                + c1 * r[0, j, q] * (pbest_x[i, j, q] - x[i, j, q])
                + c2 * r[1, j, q] * (gbest_x[i, q] - x[i, j, q])
            )
            new_v[j, q] += c3 * r[2, j, q] * vp


@njit(cache=True, error_model="numpy")
def _gsa_part(
    i: int,
    x: NDArray,
    v: NDArray,
    r: NDArray,
    rand_t: NDArray,
    frame: NDArray,
    coef: NDArray,
    order: NDArray,
    mass: NDArray,
    xf: NDArray,
    new_v: NDArray,
    acc: NDArray,
) -> None:
    """Adds C4 (1 − φ3) V_GSA of swarm i to ``new_v``: the pull of the K heaviest agents
    (Eq. 13–23) in the GSA frame (``xf`` and ``acc`` are scratch for the positions
    there and the pulls)."""
    _, n, d = x.shape
    c4, g, eps = coef[5], coef[6], coef[7]
    for j in range(n):
        for q in range(d):
            xf[j, q] = x[i, j, q] * frame[i, q]
    if d == 2:
        _gsa_pull_2d(xf, rand_t, order, mass, g, eps, acc)
    else:
        _gsa_pull(xf, rand_t, order, mass, g, eps, acc)
    for j in range(n):
        for q in range(d):
            a_q = acc[j, q] / frame[i, q]
            new_v[j, q] += c4 * (1.0 - r[2, j, q]) * (r[3, j, q] * v[i, j, q] + a_q)


@njit(cache=True, error_model="numpy")
def _gsa_pull(
    xf: NDArray,
    rand_t: NDArray,
    order: NDArray,
    mass: NDArray,
    g: float,
    eps: float,
    acc: NDArray,
) -> None:
    """a_j = Σ_a rand_aj G M_a (x_a − x_j) / (R_ja + ε) over the K heaviest agents a,
    in the GSA frame, for every agent j of one swarm, into ``acc`` (N, D)."""
    n, d = xf.shape
    acc[:] = 0.0
    for j in range(n):
        for a in range(order.shape[0]):
            o = order[a]
            s = 0.0
            for q in range(d):
                s += (xf[o, q] - xf[j, q]) ** 2
            dist = math.sqrt(s)
            if dist < 1e-6:
                continue
            wgt = rand_t[a, j] * (g * mass[a]) / (dist + eps)
            for q in range(d):
                acc[j, q] += wgt * (xf[o, q] - xf[j, q])


@njit(cache=True, error_model="numpy")
def _gsa_pull_2d(
    xf: NDArray,
    rand_t: NDArray,
    order: NDArray,
    mass: NDArray,
    g: float,
    eps: float,
    acc: NDArray,
) -> None:
    """:func:`_gsa_pull` in two dimensions: the same arithmetic, each agent's sum in the
    same order (a = 0 … K − 1), the agents side by side (the compiler vectorises the
    loop over them). A skipped term is an added +0.0, which leaves every sum as it is
    (a sum from +0.0 is never −0.0)."""
    n, k = xf.shape[0], order.shape[0]
    jx, jy = xf[:, 0].copy(), xf[:, 1].copy()
    ax, ay = np.zeros(n), np.zeros(n)
    for a in range(k):
        ox, oy = xf[order[a], 0], xf[order[a], 1]
        gm = g * mass[a]
        row = rand_t[a]
        for j in range(n):
            ex, ey = ox - jx[j], oy - jy[j]
            dist = math.sqrt(ex * ex + ey * ey)
            wgt = row[j] * gm / (dist + eps)
            keep = not dist < 1e-6
            ax[j] += wgt * ex if keep else 0.0
            ay[j] += wgt * ey if keep else 0.0
    for j in range(n):
        acc[j, 0], acc[j, 1] = ax[j], ay[j]


@njit(cache=True, error_model="numpy")
def hybrid_minimise(
    pcg: NDArray,
    carry: NDArray,
    x: NDArray,
    lo: NDArray,
    hi: NDArray,
    vmax: NDArray,
    frame: NDArray,
    ks: NDArray,
    coefs: NDArray,
    centres: NDArray,
    step: NDArray,
    goals: NDArray,
    aims: NDArray,
    use_geo: NDArray,
    heading: NDArray,
    prev_moves: NDArray,
    edges: NDArray,
    n_edges: NDArray,
    team: NDArray,
    team_idx: NDArray,
    n_team: NDArray,
    geo_pts: NDArray,
    geo_dist: NDArray,
    geo_n_pts: NDArray,
    geo_ctr: NDArray,
    geo_perm: NDArray,
    geo_score: NDArray,
    geo_ptr: NDArray,
    geo_pair_e: NDArray,
    geo_side: NDArray,
    geo_eps: float,
    consts: NDArray,
) -> tuple[NDArray, NDArray, NDArray]:
    """A whole hybrid-family run on the step fitness in one call: T = len(ks) + 1
    evaluations of :func:`fitness_into`, each but the last followed by the draws
    (φ (4, B, N, D), then the GSA weights (B, N, K_t) as float32 when C4 ≠ 0: the draws,
    in the order, of :func:`planner.optimizers.minimise_batch`) and :func:`hybrid_move`
    with ``coefs[t]`` and ``ks[t]``. ``x`` (B, N, D) are the start positions.

    The draws are those numpy's PCG64 generator makes (:mod:`planner.pcg64`): its
    128-bit state and increment ``pcg`` = (state low, state high, inc low, inc high) as
    uint64 and its buffered half-word ``carry`` = (has_uint32, uinteger), both updated
    in place for the caller to hand back. They do not depend on the fitness, so all of
    them are made first (:func:`_draws`); then each of the B swarms, which share nothing
    else, runs its T iterations (:func:`_swarm`), reading its own draws where the
    sequential run would have drawn them. :func:`hybrid_minimise_threads` runs the
    swarms side by side on numba's threads: the same moves bit for bit.
    Returns the global best positions (B, D), values (B,) and history (T, B)."""
    raw, off_r, off_f, has, words = _draws(pcg, carry, ks, coefs, x.shape)
    state = _swarm_state(x, ks.shape[0] + 1)
    for i in range(x.shape[0]):
        _swarm(
            i, raw, off_r, off_f, has, words, state, x, lo, hi, vmax, frame, ks, coefs,
            centres, step, goals, aims, use_geo, heading, prev_moves, edges, n_edges, team, team_idx, n_team, geo_pts, geo_dist, geo_n_pts, geo_ctr, geo_perm, geo_score, geo_ptr, geo_pair_e, geo_side, geo_eps, consts,
        )  # fmt: skip
    return state[2], state[4], state[5]


@njit(cache=True, parallel=True, error_model="numpy")
def hybrid_minimise_threads(
    pcg: NDArray,
    carry: NDArray,
    x: NDArray,
    lo: NDArray,
    hi: NDArray,
    vmax: NDArray,
    frame: NDArray,
    ks: NDArray,
    coefs: NDArray,
    centres: NDArray,
    step: NDArray,
    goals: NDArray,
    aims: NDArray,
    use_geo: NDArray,
    heading: NDArray,
    prev_moves: NDArray,
    edges: NDArray,
    n_edges: NDArray,
    team: NDArray,
    team_idx: NDArray,
    n_team: NDArray,
    geo_pts: NDArray,
    geo_dist: NDArray,
    geo_n_pts: NDArray,
    geo_ctr: NDArray,
    geo_perm: NDArray,
    geo_score: NDArray,
    geo_ptr: NDArray,
    geo_pair_e: NDArray,
    geo_side: NDArray,
    geo_eps: float,
    consts: NDArray,
) -> tuple[NDArray, NDArray, NDArray]:
    """:func:`hybrid_minimise` with the swarms shared among numba's threads (``prange``;
    as many as ``numba.get_num_threads()``): the same results."""
    raw, off_r, off_f, has, words = _draws(pcg, carry, ks, coefs, x.shape)
    state = _swarm_state(x, ks.shape[0] + 1)
    for i in prange(x.shape[0]):
        _swarm(
            i, raw, off_r, off_f, has, words, state, x, lo, hi, vmax, frame, ks, coefs,
            centres, step, goals, aims, use_geo, heading, prev_moves, edges, n_edges, team, team_idx, n_team, geo_pts, geo_dist, geo_n_pts, geo_ctr, geo_perm, geo_score, geo_ptr, geo_pair_e, geo_side, geo_eps, consts,
        )  # fmt: skip
    return state[2], state[4], state[5]


@njit(cache=True, error_model="numpy")
def _draws(pcg: NDArray, carry: NDArray, ks: NDArray, coefs: NDArray, shape: tuple) -> tuple:
    """Every raw output a hybrid run on positions of ``shape`` (B, N, D) draws
    (:func:`_draw_layout`, :func:`planner.pcg64.raw_into`), with the layout and the
    buffered half-word at each GSA draw; ``pcg`` and ``carry`` are left as after the
    run. Returns ``raw``, ``off_r``, ``off_f``, ``has``, ``words``."""
    b, n, d = shape
    iters = ks.shape[0] + 1
    off_r, off_f, has, src, total = _draw_layout(carry, ks, coefs, 4 * b * n * d, b * n)
    raw = np.empty(total, dtype=np.uint64)
    raw_into(pcg, raw)
    words = np.empty(iters, dtype=np.uint64)
    for t in range(iters):
        words[t] = np.uint64(carry[1]) if src[t] < 0 else raw[src[t]] >> np.uint64(32)
    carry[0], carry[1] = has[iters - 1], np.int64(words[iters - 1])
    return raw, off_r, off_f, has, words


@njit(cache=True, error_model="numpy")
def _swarm_state(x: NDArray, iters: int) -> tuple:
    """The swarms' arrays at the start of a run from positions ``x`` (B, N, D): v,
    pbest_x, gbest_x, pbest_f, gbest_f, history (T, B), fit, viol."""
    b, n, _ = x.shape
    v = np.zeros_like(x)
    pbest_x, pbest_f = x.copy(), np.full((b, n), INF)
    gbest_x, gbest_f = x[:, 0].copy(), np.full(b, INF)
    history = np.empty((iters, b))
    return v, pbest_x, gbest_x, pbest_f, gbest_f, history, np.empty((b, n)), np.empty((b, n))


@njit(cache=True, error_model="numpy")
def _swarm(
    i: int,
    raw: NDArray,
    off_r: NDArray,
    off_f: NDArray,
    has: NDArray,
    words: NDArray,
    state: tuple,
    x: NDArray,
    lo: NDArray,
    hi: NDArray,
    vmax: NDArray,
    frame: NDArray,
    ks: NDArray,
    coefs: NDArray,
    centres: NDArray,
    step: NDArray,
    goals: NDArray,
    aims: NDArray,
    use_geo: NDArray,
    heading: NDArray,
    prev_moves: NDArray,
    edges: NDArray,
    n_edges: NDArray,
    team: NDArray,
    team_idx: NDArray,
    n_team: NDArray,
    geo_pts: NDArray,
    geo_dist: NDArray,
    geo_n_pts: NDArray,
    geo_ctr: NDArray,
    geo_perm: NDArray,
    geo_score: NDArray,
    geo_ptr: NDArray,
    geo_pair_e: NDArray,
    geo_side: NDArray,
    geo_eps: float,
    consts: NDArray,
) -> None:
    """Swarm i's whole run (see :func:`hybrid_minimise`): its rows of ``x`` and of the
    arrays in ``state`` (:func:`_swarm_state`), and nothing else, are written."""
    v, pbest_x, gbest_x, pbest_f, gbest_f, history, fit, viol = state
    n, d = x.shape[1], x.shape[2]
    b = x.shape[0]
    iters = ks.shape[0] + 1
    kmax = 1
    for t in range(iters - 1):
        kmax = max(kmax, ks[t])
    d_centre = np.empty(edges.shape[1])
    f, mass, dist = np.empty(n), np.empty(n), np.empty(n)
    xf, new_v, acc = np.empty((n, d)), np.empty((n, d)), np.empty((n, d))
    r = np.empty((4, n, d))
    rand_t = np.empty((kmax, n), dtype=np.float32)
    for t in range(iters):
        _fitness_row(
            i, x, fit, viol, d_centre, centres, step, goals, aims, use_geo, heading,
            prev_moves, edges, n_edges, team, team_idx, n_team, geo_pts, geo_dist,
            geo_n_pts, geo_ctr, geo_perm, geo_score, geo_ptr, geo_pair_e, geo_side,
            geo_eps, consts,
        )  # fmt: skip
        _update_row(i, x, fit, pbest_x, pbest_f, gbest_x, gbest_f)
        history[t, i] = gbest_f[i]
        if t == iters - 1:
            break
        _row_draws(i, b, raw, off_r[t], r)
        if coefs[t, 5] != 0.0:
            _row_draws_f32(i, raw, off_f[t], has[t], words[t], ks[t], rand_t)
        _move_row(
            i, x, v, fit, pbest_x, gbest_x, r, rand_t, frame, lo, hi, vmax,
            coefs[t], ks[t], f, mass, xf, dist, new_v, acc,
        )  # fmt: skip


@njit(cache=True, error_model="numpy")
def _draw_layout(carry: NDArray, ks: NDArray, coefs: NDArray, doubles: int, agents: int) -> tuple:
    """Where the draws of each move t sit in the generator's raw outputs: the
    ``doubles`` φ draws from ``off_r[t]``, then, when C4 ≠ 0, the ``agents`` · K_t
    float32 draws from ``off_f[t]``, the first taking the buffered half-word when
    ``has[t]`` (the high word of output ``src[t]``, or of the caller's ``carry`` when
    -1); ``has`` and ``src`` at index T − 1 are the buffer after the run. Returns
    ``off_r``, ``off_f``, ``has``, ``src`` and the count of raw outputs."""
    m = ks.shape[0]
    off_r = np.zeros(m + 1, dtype=np.int64)
    off_f = np.zeros(m + 1, dtype=np.int64)
    has = np.zeros(m + 1, dtype=np.int64)
    src = np.full(m + 1, -1, dtype=np.int64)
    pos, h, last = 0, np.int64(carry[0]), -1
    for t in range(m):
        off_r[t] = pos
        pos += doubles
        off_f[t], has[t], src[t] = pos, h, last
        if coefs[t, 5] != 0.0 and agents * ks[t] > 0:
            rest = agents * ks[t] - h  # float32 draws made from fresh outputs
            used = (rest + 1) // 2
            if used > 0:
                last = pos + used - 1
            pos += used
            h = rest % 2
    has[m], src[m] = h, last
    return off_r, off_f, has, src, pos


@njit(cache=True, error_model="numpy")
def _row_draws(i: int, b: int, raw: NDArray, off: int, r: NDArray) -> None:
    """Swarm i's φ1, φ2, φ3, β into ``r`` (4, N, D), from the raw outputs of one move's
    (4, B, N, D) φ block, which starts at ``off``."""
    _, n, d = r.shape
    for q in range(4):
        base = off + (q * b + i) * n * d
        for j in range(n):
            for c in range(d):
                r[q, j, c] = to_double(raw[base + j * d + c])


@njit(cache=True, error_model="numpy")
def _row_draws_f32(
    i: int, raw: NDArray, off: int, has: int, word: np.uint64, k: int, rand_t: NDArray
) -> None:
    """Swarm i's GSA weights, ``rand_t[a, j]``, a < k, of one move's (B, N, k) float32
    block, which starts at raw output ``off`` (its draw 0 takes the buffered ``word``
    when ``has``)."""
    n = rand_t.shape[1]
    lo_mask = np.uint64(0xFFFFFFFF)
    q = i * n * k - has  # the half-word of draw (i, 0, 0) past the buffered one
    for j in range(n):
        for a in range(k):
            if q < 0:
                w = word
            else:
                u = raw[off + (q >> 1)]
                w = u >> np.uint64(32) if q & 1 else u & lo_mask
            rand_t[a, j] = to_float32(w)
            q += 1


@njit(cache=True, inline="always", error_model="numpy")
def _crosses(
    p0x: float,
    p0y: float,
    p1x: float,
    p1y: float,
    q0x: float,
    q0y: float,
    q1x: float,
    q1y: float,
    eps: float,
) -> bool:
    """:func:`planner.geometry.segments_cross` for one pair (the same arithmetic)."""
    dpx, dpy = p1x - p0x, p1y - p0y
    dqx, dqy = q1x - q0x, q1y - q0y
    d1 = dqx * (p0y - q0y) - dqy * (p0x - q0x)
    d2 = dqx * (p1y - q0y) - dqy * (p1x - q0x)
    if not ((d1 > eps and d2 < -eps) or (d1 < -eps and d2 > eps)):
        return False
    d3 = dpx * (q0y - p0y) - dpy * (q0x - p0x)
    d4 = dpx * (q1y - p0y) - dpy * (q1x - p0x)
    return (d3 > eps and d4 < -eps) or (d3 < -eps and d4 > eps)


@njit(cache=True, error_model="numpy")
def blocked_grid(p: NDArray, q: NDArray, edges: NDArray, eps: float) -> NDArray:
    """``(P, Q)``: does the segment p_i → q_j properly cross any edge ``(E, 2, 2)``?"""
    out = np.zeros((p.shape[0], q.shape[0]), dtype=np.bool_)
    for i in range(p.shape[0]):
        for j in range(q.shape[0]):
            out[i, j] = _blocked(p[i, 0], p[i, 1], q[j, 0], q[j, 1], edges, eps)
    return out


@njit(cache=True, error_model="numpy")
def blocked_pairs(a: NDArray, b: NDArray, edges: NDArray, eps: float) -> NDArray:
    """``(K,)``: does the segment a_k → b_k properly cross any edge ``(E, 2, 2)``?"""
    out = np.zeros(a.shape[0], dtype=np.bool_)
    for k in range(a.shape[0]):
        out[k] = _blocked(a[k, 0], a[k, 1], b[k, 0], b[k, 1], edges, eps)
    return out


@njit(cache=True, error_model="numpy")
def first_visible(
    p: NDArray, q: NDArray, total: NDArray, order: NDArray, edges: NDArray, eps: float
) -> NDArray:
    """``(P,)``: for each ``p_i``, the first ``q_j`` in the order ``order[i]`` (the
    totals ``total[i]`` ascending) whose total is finite and whose segment p_i → q_j
    crosses no edge (:func:`blocked_grid`'s test); -1 if none. With a stable ascending
    order this is the argmin of the totals of the unblocked points, the first index
    among ties, testing only the points up to it."""
    out = np.full(p.shape[0], -1, dtype=np.int64)
    for i in range(p.shape[0]):
        for s in range(order.shape[1]):
            j = order[i, s]
            if not total[i, j] < INF:
                break
            if not _blocked(p[i, 0], p[i, 1], q[j, 0], q[j, 1], edges, eps):
                out[i] = j
                break
    return out


@njit(cache=True, inline="always", error_model="numpy")
def _blocked(ax: float, ay: float, bx: float, by: float, edges: NDArray, eps: float) -> bool:
    for e in range(edges.shape[0]):
        if _crosses(
            ax, ay, bx, by, edges[e, 0, 0], edges[e, 0, 1], edges[e, 1, 0], edges[e, 1, 1], eps
        ):
            return True
    return False


@njit(cache=True, error_model="numpy")
def local_geodesic(
    points: NDArray,
    dist: NDArray,
    centres: NDArray,
    d_centres: NDArray,
    reach: NDArray,
    edges: NDArray,
    eps: float,
) -> tuple:
    """:meth:`planner.visibility.LocalCostToGo.build` for B robots whose cost-to-go
    tables share one graph: ``points`` (B, M, 2) and ``dist`` (B, M) are each robot's
    table, ``edges`` (E, 2, 2) the graph's boundary. Returns the padded kept points,
    their D, counts, pairs (point index and edge), pair counts, the derived arrays
    ``ptr``, ``side``, ``perm``, ``score_lo`` (the same arithmetic as the numpy build and
    :class:`~planner.visibility.LocalCostToGo`'s ``__post_init__``), and last the index
    in its table of each kept point (B, U; -1 padding)."""
    b, m = dist.shape
    kept, pairs_u, pairs_e = [], [], []
    umax, pmax = 1, 1
    for k in range(b):
        cx, cy, v, dc = centres[k, 0], centres[k, 1], reach[k], d_centres[k]
        bound = dc + 2.0 * v + 1e-9 * (1.0 + abs(dc))
        if not math.isfinite(bound):
            bound = INF
        keep = np.empty(m, dtype=np.int64)
        n_keep = 0
        for u in range(m):
            dx, dy = points[k, u, 0] - cx, points[k, u, 1] - cy
            if math.isfinite(dist[k, u]) and math.sqrt(dx * dx + dy * dy) + dist[k, u] <= bound:
                keep[n_keep] = u
                n_keep += 1
        keep = keep[:n_keep]
        if n_keep and edges.shape[0]:
            iu, ie = capsule_pairs(cx, cy, v, np.ascontiguousarray(points[k][keep]), edges)
        else:
            iu, ie = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        kept.append(keep)
        pairs_u.append(iu)
        pairs_e.append(ie)
        umax, pmax = max(umax, n_keep), max(pmax, iu.shape[0])
    pts = np.full((b, umax, 2), FAR_PAD)
    dd = np.full((b, umax), INF)
    n_pts = np.zeros(b, dtype=np.int64)
    pu = np.zeros((b, pmax), dtype=np.int64)
    pe = np.full((b, pmax, 2, 2), FAR_PAD)
    n_pairs = np.zeros(b, dtype=np.int64)
    for k in range(b):
        keep, iu, ie = kept[k], pairs_u[k], pairs_e[k]
        n_pts[k], n_pairs[k] = keep.shape[0], iu.shape[0]
        for s in range(keep.shape[0]):
            pts[k, s, 0], pts[k, s, 1] = points[k, keep[s], 0], points[k, keep[s], 1]
            dd[k, s] = dist[k, keep[s]]
        for s in range(iu.shape[0]):
            pu[k, s] = iu[s]
            pe[k, s] = edges[ie[s]]
    ptr, side, perm, score_lo = local_geodesic_order(pts, dd, pu, pe, n_pairs, centres, eps)
    kept_idx = np.full((b, umax), -1, dtype=np.int64)
    for k in range(b):
        for s in range(kept[k].shape[0]):
            kept_idx[k, s] = kept[k][s]
    return pts, dd, n_pts, pu, pe, n_pairs, ptr, side, perm, score_lo, kept_idx


FAR_PAD = 1e12  # planner.geometry.FAR: the padding coordinate


@njit(cache=True, error_model="numpy")
def local_geodesic_order(
    pts: NDArray,
    dist: NDArray,
    pair_u: NDArray,
    pair_e: NDArray,
    n_pairs: NDArray,
    centres: NDArray,
    eps: float,
) -> tuple:
    """The derived arrays of :class:`~planner.visibility.LocalCostToGo` (see its
    ``__post_init__``) when the pairs are already grouped by point: ``ptr`` (B, U + 1),
    ``side`` (B, P), ``perm`` (B, U) and ``score_lo`` (B, U)."""
    b, u_count = dist.shape
    p_count = pair_u.shape[1]
    ptr = np.zeros((b, u_count + 1), dtype=np.int64)
    side = np.empty((b, p_count))
    perm = np.empty((b, u_count), dtype=np.int64)
    score_lo = np.empty((b, u_count))
    score = np.empty(u_count)
    for k in range(b):
        s = 0
        for u in range(u_count + 1):
            while s < n_pairs[k] and pair_u[k, s] < u:
                s += 1
            ptr[k, u] = s
        for p in range(p_count):
            e = pair_e[k, p]
            ux, uy = pts[k, pair_u[k, p], 0], pts[k, pair_u[k, p], 1]
            d2 = (e[1, 0] - e[0, 0]) * (uy - e[0, 1]) - (e[1, 1] - e[0, 1]) * (ux - e[0, 0])
            side[k, p] = 1.0 if d2 < -eps else (-1.0 if d2 > eps else 0.0)
        for u in range(u_count):
            dx, dy = pts[k, u, 0] - centres[k, 0], pts[k, u, 1] - centres[k, 1]
            score[u] = math.sqrt(dx**2 + dy**2) + dist[k, u]
        perm[k] = np.argsort(score, kind="mergesort")
        for u in range(u_count):
            sc = score[perm[k, u]]
            score_lo[k, u] = sc - 1e-9 * (1.0 + abs(sc)) if math.isfinite(sc) else INF
    return ptr, side, perm, score_lo
