"""Compiled (numba) kernels of a sensing tick: which rays to cast, and the readings.

Each tick's per-robot and per-ray work runs here in two calls instead of ~100 numpy
operations (whose call overhead, not their arithmetic, cost the time). The model's
arithmetic is written out as the plain model does it (``tests/world_reference.py``):
``x + (c * px - s * py)`` for a point, ``RAY_START + f * L (+ c)`` for a response's base,
``max(a * pw - tail, 0)``, ``floor + ((h0 w0 + h1 w1) + h2 w2)``, the same quantisation.
Compiled without ``fastmath``, every ``+ - * /`` rounds as numpy's does (no reassociation,
no fused multiply-adds), so the readings are the same bits (tested). The transcendental
functions stay in numpy (``cos``, ``sin`` of the headings, ``power`` of the response): the
kernels never call them.

Compiled on first use and cached beside this file (``cache=True``), like the planner's.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

KIND_STATIC = 0  # cannot reach a robot: cast against the static bodies only
KIND_ROBOT = 1  # may reach a robot: cast against every body
KIND_CONTACT = 2  # starts inside something: a hit at its start, not cast


@njit(cache=True, inline="always")
def _cell(x: float, y: float, inv: float, off: float, nx: int, ny: int) -> int:
    ix = min(max(int(x * inv + off), 0), nx - 1)
    iy = min(max(int(y * inv + off), 0), ny - 1)
    return ix * ny + iy


@njit(cache=True)
def neighbours(
    x: NDArray, y: NDArray, reach: float, touch: float
) -> tuple[NDArray, NDArray, NDArray]:
    """Ordered pairs ``(i, j)`` of robots closer than ``reach`` (by a bucket grid of that
    size), sorted by ``i``, and whether each pair is closer than ``touch``."""
    n = len(x)
    if n < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.bool_)
    x0, y0 = x.min(), y.min()
    bx = np.empty(n, np.int64)
    by = np.empty(n, np.int64)
    for i in range(n):
        bx[i] = int((x[i] - x0) / reach)
        by[i] = int((y[i] - y0) / reach)
    nbx, nby = bx.max() + 1, by.max() + 1
    key = bx * nby + by
    order = np.argsort(key)
    start = np.full(nbx * nby + 1, n, np.int64)
    for k in range(n - 1, -1, -1):
        start[key[order[k]]] = k
    for b in range(nbx * nby - 1, -1, -1):
        if start[b] > start[b + 1]:
            start[b] = start[b + 1]
    pi = np.empty(16 * n, np.int64)
    pj = np.empty(16 * n, np.int64)
    pt = np.empty(16 * n, np.bool_)
    count = 0
    reach2, touch2 = reach * reach, touch * touch
    for i in range(n):
        for gx in range(max(bx[i] - 1, 0), min(bx[i] + 2, nbx)):
            for gy in range(max(by[i] - 1, 0), min(by[i] + 2, nby)):
                b = gx * nby + gy
                for k in range(start[b], start[b + 1]):
                    j = order[k]
                    if j == i:
                        continue
                    dx, dy = x[j] - x[i], y[j] - y[i]
                    d2 = dx * dx + dy * dy
                    if d2 < reach2:
                        if count == len(pi):
                            pi = np.concatenate((pi, np.empty(len(pi), np.int64)))
                            pj = np.concatenate((pj, np.empty(len(pj), np.int64)))
                            pt = np.concatenate((pt, np.empty(len(pt), np.bool_)))
                        pi[count], pj[count], pt[count] = i, j, d2 < touch2
                        count += 1
    o = np.argsort(pi[:count], kind="mergesort")
    return pi[:count][o], pj[:count][o], pt[:count][o]


@njit(cache=True, inline="always")
def _near_static(points, x, y, c, s, grid, inv, off, nx, ny) -> bool:
    """Whether one of a ray's sample points (robot frame) may lie near static geometry."""
    for p in range(len(points)):
        px, py = points[p, 0], points[p, 1]
        if grid[_cell(x + (c * px - s * py), y + (s * px + c * py), inv, off, nx, ny)]:
            return True
    return False


@njit(cache=True, inline="always")
def _segment_distance2(ax, ay, bx, by, cx, cy, dx, dy) -> float:
    """Squared distance between segments a-b and c-d (0 if they cross)."""
    ux, uy, vx, vy = bx - ax, by - ay, dx - cx, dy - cy
    den = ux * vy - uy * vx
    if den != 0.0:
        wx, wy = cx - ax, cy - ay
        t = (wx * vy - wy * vx) / den
        r = (wx * uy - wy * ux) / den
        if 0.0 <= t <= 1.0 and 0.0 <= r <= 1.0:
            return 0.0
    best = np.inf
    for px, py, qx, qy, lx, ly in (
        (ax, ay, cx, cy, vx, vy),
        (bx, by, cx, cy, vx, vy),
        (cx, cy, ax, ay, ux, uy),
        (dx, dy, ax, ay, ux, uy),
    ):
        ll = lx * lx + ly * ly
        t = 0.0 if ll == 0.0 else min(max(((px - qx) * lx + (py - qy) * ly) / ll, 0.0), 1.0)
        ex, ey = px - qx - t * lx, py - qy - t * ly
        best = min(best, ex * ex + ey * ey)
    return best


@njit(cache=True)
def _segment_near_static(sx, sy, ex, ey, table, edges, boxes, margin) -> bool:
    """Whether segment s-e comes within ``margin`` of a wall or an obstacle's boundary, or
    lies in an obstacle (exact up to rounding, far below the margin)."""
    if min(sx, ex) < margin or min(sy, ey) < margin:
        return True
    if max(sx, ex) > table[0] - margin or max(sy, ey) > table[1] - margin:
        return True
    lo_x, hi_x = min(sx, ex) - margin, max(sx, ex) + margin
    lo_y, hi_y = min(sy, ey) - margin, max(sy, ey) + margin
    m2 = margin * margin
    for o in range(len(boxes)):
        if boxes[o, 0] > hi_x or boxes[o, 2] < lo_x or boxes[o, 1] > hi_y or boxes[o, 3] < lo_y:
            continue
        if boxes[o, 4] == boxes[o, 5]:  # too many edges to test: near, conservatively
            return True
        crossings = 0
        for k in range(int(boxes[o, 4]), int(boxes[o, 5])):
            ax, ay, bx, by = edges[k, 0], edges[k, 1], edges[k, 2], edges[k, 3]
            if _segment_distance2(sx, sy, ex, ey, ax, ay, bx, by) < m2:
                return True
            if (ay > sy) != (by > sy) and sx < ax + (sy - ay) * (bx - ax) / (by - ay):
                crossings += 1
        if crossings % 2 == 1:  # the whole segment lies inside this obstacle
            return True
    return False


@njit(cache=True)
def _start_in_obstacle(px, py, edges, boxes, hull_margin) -> int:
    """0: the point is farther than ``hull_margin`` from every obstacle; 1: in one or
    closer; 2: undecided here (within 1e-6 mm of the margin, or an obstacle listed without
    edges), to be asked of shapely, whose answer the plain model uses."""
    near = hull_margin + 1e-6
    undecided = False
    for o in range(len(boxes)):
        if (
            px < boxes[o, 0] - near
            or px > boxes[o, 2] + near
            or py < boxes[o, 1] - near
            or py > boxes[o, 3] + near
        ):
            continue
        lo, hi = int(boxes[o, 4]), int(boxes[o, 5])
        if lo == hi:
            undecided = True
            continue
        crossings = 0
        best = np.inf
        for k in range(lo, hi):
            ax, ay, bx, by = edges[k, 0], edges[k, 1], edges[k, 2], edges[k, 3]
            if (ay > py) != (by > py) and px < ax + (py - ay) * (bx - ax) / (by - ay):
                crossings += 1
            ux, uy = bx - ax, by - ay
            ll = ux * ux + uy * uy
            t = 0.0 if ll == 0.0 else min(max(((px - ax) * ux + (py - ay) * uy) / ll, 0.0), 1.0)
            dx, dy = px - ax - t * ux, py - ay - t * uy
            best = min(best, dx * dx + dy * dy)
        d = np.sqrt(best)
        if crossings % 2 == 1 or d < hull_margin - 1e-6:
            return 1
        if d <= near:
            undecided = True
    return 2 if undecided else 0


@njit(cache=True)
def plan_rays(
    poses: NDArray,
    c: NDArray,
    s: NDArray,
    local: NDArray,
    samples: NDArray,
    edges: NDArray,
    boxes: NDArray,
    margin: float,
    hull_margin: float,
    grids: NDArray,
    grid_geometry: NDArray,
    table: NDArray,
    pi: NDArray,
    pj: NDArray,
    pt: NDArray,
    targets: NDArray,
    body_radius: float,
    length: float,
    z: float,
    every: bool,
) -> tuple[NDArray, NDArray, NDArray, NDArray, int, int, NDArray]:
    """The rays of this tick that may hit something.

    ``poses`` ``(n, 3)``, ``c, s`` the cosines and sines of the headings; ``local``
    ``(rays, 6)``: each ray's start, end and unit direction in the robot frame;
    ``samples`` ``(rays, SAMPLES, 2)``: points spread along each ray, robot frame;
    ``edges`` ``(E, 4)``: the obstacles' boundary segments, ``boxes`` ``(O, 6)``: each
    obstacle's bounding box and its range of edges; ``margin``: the culling margin (a ray
    passing the sample test is cast only if it comes this close to a wall or an edge);
    ``hull_margin``: a start this close to an obstacle, or in it, is inside its body;
    ``grids``
    ``(4, cells)``: whether a robot centred in a cell may reach static geometry with its
    rays, may touch it, may touch an obstacle, and whether a sample point in the cell may
    lie within its share of the ray of static geometry (see ``culling``); ``grid_geometry``: ``inv,
    off, nx, ny`` of the cell grid; ``table``: width, height; ``pi, pj, pt``: neighbour
    pairs (sorted by ``pi``) and which may touch; ``targets`` ``(n + m, 3)``: x, y and the
    squared hit radius of what ``pj`` indexes (the robots, then the movable bodies' discs; a
    ray passing closer than that is cast against every body); ``every``: cast every ray of
    every robot.

    Returns, grouped (rays cast against the static bodies, then against every body, then
    rays that start inside a wall, an obstacle or a robot): robot and ray index, starts and
    ends ``(k, 3)`` (mm, the model's arithmetic), the two group sizes, and the indices of
    the rays whose start still needs shapely's obstacle test (within 1e-6 mm of the margin,
    or at an obstacle too big for the edge test).
    """
    n, nr = len(poses), len(local)
    inv, off = grid_geometry[0], grid_geometry[1]
    nx, ny = int(grid_geometry[2]), int(grid_geometry[3])
    width, height = table[0], table[1]
    first = np.full(n + 1, len(pi), np.int64)  # CSR over the sorted pairs
    for k in range(len(pi) - 1, -1, -1):
        first[pi[k]] = k
    for i in range(n - 1, -1, -1):
        if first[i] > first[i + 1]:
            first[i] = first[i + 1]
    cap = max(n * nr, 1)
    robot = np.empty(cap, np.int64)
    ray = np.empty(cap, np.int64)
    pts = np.empty((cap, 4))
    kind = np.empty(cap, np.int64)
    check = np.empty(cap, np.bool_)
    count = 0
    r2 = body_radius * body_radius
    for i in range(n):
        x, y = poses[i, 0], poses[i, 1]
        cell = _cell(x, y, inv, off, nx, ny)
        static = every or grids[0, cell]
        touch_static = every or grids[1, cell]
        obstacle = every or grids[2, cell]
        lo, hi = first[i], first[i + 1]
        if not static and lo == hi:
            continue
        touch_robot = False
        for k in range(lo, hi):
            touch_robot = touch_robot or pt[k]
        ci, si = c[i], s[i]
        for q in range(nr):
            ox, oy = local[q, 0], local[q, 1]
            sx = x + (ci * ox - si * oy)
            sy = y + (si * ox + ci * oy)
            to_robot = every
            if not to_robot and lo < hi:
                dx = ci * local[q, 4] - si * local[q, 5]
                dy = si * local[q, 4] + ci * local[q, 5]
                for k in range(lo, hi):
                    px, py = targets[pj[k], 0] - sx, targets[pj[k], 1] - sy
                    t = min(max(px * dx + py * dy, 0.0), length)
                    qx, qy = px - t * dx, py - t * dy
                    if qx * qx + qy * qy < targets[pj[k], 2]:
                        to_robot = True
                        break
            if not to_robot and not (
                every
                or (
                    static
                    and _near_static(samples[q], x, y, ci, si, grids[3], inv, off, nx, ny)
                    and _segment_near_static(
                        sx,
                        sy,
                        x + (ci * local[q, 2] - si * local[q, 3]),
                        y + (si * local[q, 2] + ci * local[q, 3]),
                        table,
                        edges,
                        boxes,
                        margin,
                    )
                )
            ):
                continue
            k_kind = KIND_ROBOT if to_robot else KIND_STATIC
            if touch_static and (sx < 0.0 or sy < 0.0 or sx > width or sy > height):
                k_kind = KIND_CONTACT
            if touch_robot and k_kind != KIND_CONTACT:
                for k in range(lo, hi):
                    if pt[k]:
                        dx, dy = sx - targets[pj[k], 0], sy - targets[pj[k], 1]
                        if dx * dx + dy * dy < r2:
                            k_kind = KIND_CONTACT
                            break
            ex, ey = local[q, 2], local[q, 3]
            ask = False
            if obstacle and k_kind != KIND_CONTACT:
                inside = _start_in_obstacle(sx, sy, edges, boxes, hull_margin)
                if inside == 1:
                    k_kind = KIND_CONTACT
                ask = inside == 2
            robot[count], ray[count], kind[count] = i, q, k_kind
            pts[count, 0], pts[count, 1] = sx, sy
            pts[count, 2] = x + (ci * ex - si * ey)
            pts[count, 3] = y + (si * ex + ci * ey)
            check[count] = ask
            count += 1
    out_robot = np.empty(count, np.int64)
    out_ray = np.empty(count, np.int64)
    start = np.empty((count, 3))
    end = np.empty((count, 3))
    out_check = np.empty(count, np.int64)
    n_check, at = 0, 0
    sizes = np.zeros(3, np.int64)
    for g in range(3):
        for k in range(count):
            if kind[k] == g:
                out_robot[at], out_ray[at] = robot[k], ray[k]
                start[at, 0], start[at, 1], start[at, 2] = pts[k, 0], pts[k, 1], z
                end[at, 0], end[at, 1], end[at, 2] = pts[k, 2], pts[k, 3], z
                if check[k]:
                    out_check[n_check] = at
                    n_check += 1
                sizes[g] += 1
                at += 1
    return out_robot, out_ray, start, end, sizes[0], sizes[1], out_check[:n_check]


@njit(cache=True)
def response_bases(
    f: NDArray, robot: NDArray, ray: NDArray, offset: NDArray, start: float, length: float
) -> tuple[NDArray, NDArray]:
    """Indices of the rays that hit (``f < 1``) and their response base ``x + c``,
    ``x = start + f * length`` (``offset`` per robot and robot-local ray)."""
    hit = np.empty(len(f), np.int64)
    base = np.empty(len(f))
    count = 0
    for k in range(len(f)):
        if f[k] < 1.0:
            hit[count] = k
            base[count] = start + f[k] * length + offset[robot[k], ray[k]]
            count += 1
    return hit[:count], base[:count]


@njit(cache=True)
def readings(
    out: NDArray,
    robot: NDArray,
    ray: NDArray,
    power: NDArray,
    amplitude: NDArray,
    tail: NDArray,
    floor: NDArray,
    weights: NDArray,
    gain: NDArray,
    noise: NDArray,
    noise_std: NDArray,
    fan: int,
    saturation: float,
    step: int,
) -> None:
    """Recompute in ``out`` ``(n, 8)`` the readings of the sensors with hitting rays
    (``robot``, ``ray``, numpy's ``power`` of the base, in any order); the response's
    parameters per robot: ``amplitude``, ``tail`` ``(n, 8 F)``, ``floor`` ``(n, 8)``,
    ``noise_std`` ``(n,)``."""
    n_sensors = out.shape[1]
    h = np.zeros((len(out), n_sensors, fan))
    touched = np.zeros((len(out), n_sensors), np.bool_)
    for k in range(len(robot)):
        q = ray[k]
        value = amplitude[robot[k], q] * power[k] - tail[robot[k], q]
        h[robot[k], q // fan, q % fan] = max(value, 0.0)
        touched[robot[k], q // fan] = True
    for i in range(len(out)):
        for j in range(n_sensors):
            if touched[i, j]:
                weighted = h[i, j, 0] * weights[0]
                for r in range(1, fan):
                    weighted = weighted + h[i, j, r] * weights[r]
                v = (floor[i, j] + weighted) * gain[i, j] + noise_std[i] * noise[i, j]
                v = min(max(v, 0.0), saturation)
                out[i, j] = int(np.floor(v / step)) * step


@njit(cache=True)
def ambient_rays(
    poses: NDArray,
    c: NDArray,
    s: NDArray,
    points: NDArray,
    look: NDArray,
    lights: NDArray,
    z: float,
    ray_start: float,
) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray]:
    """The ambient model's rays and geometry (``AmbientSensors.rays_and_geometry``'s
    arithmetic, term by term): ray starts and ends ``(n * 8 * lights, 3)``, each sensor's
    distance and cosine to each light ``(n, 8, lights)``, and the rays of sensors that
    face their light (``cos > 0``, ascending); ``c``, ``s`` the headings' cos and sin
    (numpy's)."""
    n, k, m = len(poses), len(points), len(lights)
    start = np.empty((n * k * m, 3))
    end = np.empty((n * k * m, 3))
    dist = np.empty((n, k, m))
    cos = np.empty((n, k, m))
    lit = np.empty(n * k * m, np.int64)
    count = 0
    for i in range(n):
        x, y, ci, si = poses[i, 0], poses[i, 1], c[i], s[i]
        for j in range(k):
            px, py = points[j, 0], points[j, 1]
            sx = x + ci * px - si * py
            sy = y + si * px + ci * py
            lx = ci * look[j, 0] - si * look[j, 1]
            ly = si * look[j, 0] + ci * look[j, 1]
            for q in range(m):
                dx = lights[q, 0] - sx
                dy = lights[q, 1] - sy
                dz = lights[q, 2] - z
                d = np.sqrt((dx * dx + dy * dy) + dz * dz)
                r = (i * k + j) * m + q
                start[r, 0] = sx + ray_start * dx / d
                start[r, 1] = sy + ray_start * dy / d
                start[r, 2] = z + ray_start * dz / d
                end[r, 0], end[r, 1], end[r, 2] = lights[q, 0], lights[q, 1], lights[q, 2]
                dist[i, j, q] = d
                cos[i, j, q] = (dx * lx + dy * ly) / max(d, 1e-9)
                if cos[i, j, q] > 0.0:
                    lit[count] = r
                    count += 1
    return start, end, dist, cos, lit[:count]


@njit(cache=True)
def ambient_readings(
    fractions: NDArray,
    dist: NDArray,
    cos: NDArray,
    noise: NDArray,
    ref: float,
    bright: float,
    dark: float,
    noise_std: float,
) -> NDArray:
    """``AmbientSensors.readings``' arithmetic (lights summed as numpy's reduction over
    fewer than 8 does: the first plus the sum of the rest)."""
    n, k, m = dist.shape
    out = np.empty((n, k), np.int64)
    for i in range(n):
        for j in range(k):
            first = 0.0
            rest = 0.0
            for q in range(m):
                r = ref / max(dist[i, j, q], 1.0)
                seen = 1.0 if fractions[(i * k + j) * m + q] >= 1.0 else 0.0
                value = seen * max(cos[i, j, q], 0.0) * (r * r)
                if q == 0:
                    first = value
                else:
                    rest = rest + value
            light = first + rest if m > 1 else first
            v = np.rint(bright + (dark - bright) / (1.0 + light) + noise_std * noise[i, j])
            out[i, j] = int(min(max(v, 0.0), 1023.0))
    return out


_CAST, _BLOCKED = 1, 2  # light_ray_verdicts' answers (0: clear)


@njit(cache=True)
def _side_of(px, py, edges, lo, hi, m2) -> int:
    """Where point p lies against the polygon of edges ``lo:hi``: 1 inside and -1
    outside, farther than ``sqrt(m2)`` from its boundary; 0 nearer."""
    crossings = 0
    for k in range(lo, hi):
        ax, ay, bx, by = edges[k, 0], edges[k, 1], edges[k, 2], edges[k, 3]
        if _segment_distance2(px, py, px, py, ax, ay, bx, by) <= m2:
            return 0
        if (ay > py) != (by > py) and px < ax + (py - ay) * (bx - ax) / (by - ay):
            crossings += 1
    return 1 if crossings % 2 == 1 else -1


@njit(cache=True)
def _segment_blocked(start, end, edges, boxes, heights, margin, cuts) -> bool:
    """Whether the ray ``start``-``end`` (3D) surely meets an obstacle: it starts outside
    an obstacle's prism, farther than ``margin`` from its side, and a point of it lies
    inside the prism farther than ``margin`` from every face (inside the footprint by
    more, above the table and below the top by more). Such a ray enters the obstacle
    before that point, so a ray test hits it (its fraction is below 1.0). The points
    tried: the middle of every piece the footprint's edges cut the ray into (``cuts``:
    room for the most edges of one obstacle, plus 2)."""
    sx, sy, sz, ex, ey, ez = start[0], start[1], start[2], end[0], end[1], end[2]
    dx, dy, dz = ex - sx, ey - sy, ez - sz
    m2 = margin * margin
    for o in range(len(boxes)):
        if (
            boxes[o, 0] > max(sx, ex)
            or boxes[o, 2] < min(sx, ex)
            or boxes[o, 1] > max(sy, ey)
            or boxes[o, 3] < min(sy, ey)
        ):
            continue
        lo, hi = int(boxes[o, 4]), int(boxes[o, 5])
        top = heights[o] - margin
        if lo == hi or (sz >= top and ez >= top) or _side_of(sx, sy, edges, lo, hi, m2) != -1:
            continue
        cuts[0], count = 0.0, 1
        for k in range(lo, hi):
            ax, ay = edges[k, 0], edges[k, 1]
            vx, vy = edges[k, 2] - ax, edges[k, 3] - ay
            den = dx * vy - dy * vx
            if den != 0.0:
                t = ((ax - sx) * vy - (ay - sy) * vx) / den
                if 0.0 < t < 1.0:  # insertion sort: a few cuts
                    q = count
                    while cuts[q - 1] > t:
                        cuts[q] = cuts[q - 1]
                        q -= 1
                    cuts[q] = t
                    count += 1
        cuts[count] = 1.0
        for q in range(count):
            t = 0.5 * (cuts[q] + cuts[q + 1])
            z = sz + t * dz
            if margin < z < top and _side_of(sx + t * dx, sy + t * dy, edges, lo, hi, m2) == 1:
                return True
    return False


@njit(cache=True)
def light_ray_verdicts(
    start: NDArray,
    end: NDArray,
    owner: NDArray,
    poses: NDArray,
    table_of: NDArray,
    box_ranges: NDArray,
    table: NDArray,
    edges: NDArray,
    boxes: NDArray,
    heights: NDArray,
    margin: float,
    radius: float,
    outward: float,
) -> tuple[NDArray, NDArray]:
    """Which light rays (starts and ends ``(r, 3)``, of robots ``owner``, in their
    table's frame) must be cast, and which surely meet an obstacle of their table
    (:func:`_segment_blocked`, obstacle heights ``heights``: the sensor sees no light
    along them whatever else they meet); returned as two index arrays into the rays.
    The others surely meet nothing (fraction 1.0): in the plane each leaves its own
    robot's body (its direction at least ``outward`` in cosine away from the body's
    centre, so it never comes back), passes farther than ``margin`` from every wall and
    obstacle boundary of its table (``box_ranges[t]``: table ``t``'s obstacles in
    ``boxes``) and lies in no obstacle, and passes farther than ``radius + margin`` from
    every other robot of its table (poses ``(n, 3)``, ``table_of`` per robot), a test
    conservative in the plane."""
    verdict = np.zeros(len(start), np.int8)
    reach2 = (radius + margin) * (radius + margin)
    cuts = np.empty(len(edges) + 2)
    for r in range(len(start)):
        i = owner[r]
        t = table_of[i]
        lo, hi = box_ranges[t, 0], box_ranges[t, 1]
        sx, sy, ex, ey = start[r, 0], start[r, 1], end[r, 0], end[r, 1]
        if _segment_near_static(sx, sy, ex, ey, table, edges, boxes[lo:hi], margin):
            blocked = _segment_blocked(
                start[r], end[r], edges, boxes[lo:hi], heights[lo:hi], margin, cuts
            )
            verdict[r] = _BLOCKED if blocked else _CAST
            continue
        ux, uy, dx, dy = sx - poses[i, 0], sy - poses[i, 1], ex - sx, ey - sy
        if ux * dx + uy * dy <= outward * np.sqrt((ux * ux + uy * uy) * (dx * dx + dy * dy)):
            verdict[r] = _CAST
            continue
        for j in range(len(poses)):
            if j != i and table_of[j] == t:
                px, py = poses[j, 0], poses[j, 1]
                if _segment_distance2(sx, sy, ex, ey, px, py, px, py) < reach2:
                    verdict[r] = _CAST
                    break
    return np.flatnonzero(verdict == _CAST), np.flatnonzero(verdict == _BLOCKED)


@njit(cache=True)
def light_plan(
    poses: NDArray,
    c: NDArray,
    s: NDArray,
    points: NDArray,
    look: NDArray,
    lights: NDArray,
    z: float,
    ray_start: float,
    table_of: NDArray,
    box_ranges: NDArray,
    table: NDArray,
    edges: NDArray,
    boxes: NDArray,
    heights: NDArray,
    margin: float,
    radius: float,
    outward: float,
) -> tuple:
    """:func:`ambient_rays` and :func:`light_ray_verdicts` in one call: each sensor's
    distance and cosine to each light ``(n, 8, lights)``, how many rays face their light,
    the rays to cast (flat ray indices, starts, ends) and those surely blocked (flat ray
    indices)."""
    start, end, dist, cos, lit = ambient_rays(poses, c, s, points, look, lights, z, ray_start)
    lit_start, lit_end = start[lit], end[lit]
    owner = lit // (len(points) * len(lights))
    cast, blocked = light_ray_verdicts(
        lit_start,
        lit_end,
        owner,
        poses,
        table_of,
        box_ranges,
        table,
        edges,
        boxes,
        heights,
        margin,
        radius,
        outward,
    )
    return dist, cos, len(lit), lit[cast], lit_start[cast], lit_end[cast], lit[blocked]


@njit(cache=True)
def ambient_readings_at(
    cast: NDArray,
    cast_fractions: NDArray,
    blocked: NDArray,
    dist: NDArray,
    cos: NDArray,
    noise: NDArray,
    ref: float,
    bright: float,
    dark: float,
    noise_std: float,
) -> NDArray:
    """:func:`ambient_readings` of the light rays ``cast`` (flat indices; their hit
    fractions ``cast_fractions``) and ``blocked`` (fraction 0); every other ray meets
    nothing (1.0)."""
    fractions = np.ones(dist.size)
    fractions[cast] = cast_fractions
    fractions[blocked] = 0.0
    return ambient_readings(fractions, dist, cos, noise, ref, bright, dark, noise_std)
