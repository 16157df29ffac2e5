"""Exact shortest collision-free paths for a disc robot among polygons: a visibility graph
on the obstacles inflated by the robot's radius, searched with Dijkstra.

Rounded corners. Growing a polygon by a disc gives circular arcs at its convex corners,
which a visibility graph (straight edges between vertices) cannot represent exactly. We
replace each arc by a polygonal offset with ``quad_segs`` vertices per quarter circle:

* ``outer=True`` (default) puts the vertices on a circle of radius r/cos(π/(4q)), so every
  chord stays at least r from the corner: the offset *contains* the exact configuration-
  space obstacle. Paths around it are collision-free and their length is an upper bound
  on the true optimum L*.
* ``outer=False`` puts the vertices on the circle of radius r (shapely's plain buffer):
  the offset lies *inside* the exact obstacle and the shortest path is a lower bound.

So L_inner ≤ L* ≤ L_outer; both converge to L* as q grows (the gap is O(r/q²) per
corner). The project's metrics use the outer graph with q = 8 (offset excess
r·(sec(π/32) − 1) = 0.48 % of r, 0.17 mm for a Khepera II) and report the inner/outer gap.

Free space is the table shrunk by r minus the union of the inflated obstacles. Graph
nodes are its reflex vertices (convex corners of obstacles: the only places a shortest
path can bend) plus the query points; two points see each other when the open segment
between them stays in free space.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from shapely.geometry import box

from planner.geometry import (
    FAR,
    cross2,
    norm2,
)
from planner.geometry import inflate as inflate_polygons
from planner.kernels import (
    blocked_grid,
    blocked_pairs,
    capsule_pairs,
    first_visible,
    geodesic_query,
    local_geodesic,
)


def _rings(geom: shapely.Geometry) -> list[NDArray]:
    polys = [geom] if geom.geom_type == "Polygon" else list(getattr(geom, "geoms", []))
    out = []
    for p in polys:
        if p.is_empty:
            continue
        p = shapely.geometry.polygon.orient(p, sign=1.0)  # exterior CCW, holes CW
        for ring in [p.exterior, *p.interiors]:
            out.append(np.asarray(ring.coords)[:-1])
    return out


@dataclass
class VisibilityGraph:
    """Visibility graph of the free space of a disc robot (see module docstring)."""

    free: shapely.Geometry
    nodes: NDArray[np.float64]  # (M, 2) reflex vertices of the free space
    edges: NDArray[np.float64]  # (E, 2, 2) boundary edges of the free space
    weights: NDArray[np.float64]  # (M, M) node-to-node distances, inf where not visible
    radius: float
    quad_segs: int
    outer: bool
    tol: float = 1e-7
    _free_tol: shapely.Geometry = field(default=None, repr=False)  # type: ignore[assignment]
    _edges_c: NDArray = field(default=None, repr=False)  # type: ignore[assignment]

    @classmethod
    def build(
        cls,
        width: float,
        height: float,
        polygons: list[ArrayLike],
        radius: float,
        quad_segs: int = 8,
        outer: bool = True,
        reduced: bool = False,
    ) -> VisibilityGraph:
        """Free space of a disc of ``radius`` on a ``width`` × ``height`` table.

        ``reduced`` keeps only *bitangent* node pairs (the line through both nodes supports
        the obstacle at each end), the only ones a shortest path can use: same shortest
        paths, far fewer visibility tests on big maps."""
        tol = 1e-9 * max(width, height, 1.0)
        free = box(radius, radius, width - radius, height - radius)
        if polygons:
            free = free.difference(inflate_polygons(polygons, radius, quad_segs, outer))
        rings = _rings(free)
        nodes, edges, nb_prev, nb_next = [], [], [], []
        for ring in rings:
            prev, nxt = np.roll(ring, 1, axis=0), np.roll(ring, -1, axis=0)
            turn = (ring[:, 0] - prev[:, 0]) * (nxt[:, 1] - ring[:, 1]) - (
                ring[:, 1] - prev[:, 1]
            ) * (nxt[:, 0] - ring[:, 0])
            nodes.append(ring[turn < 0])  # free space on the left: right turns are reflex
            nb_prev.append(prev[turn < 0])
            nb_next.append(nxt[turn < 0])
            edges.append(np.stack([ring, nxt], axis=1))
        g = cls(
            free=free,
            nodes=np.concatenate(nodes) if nodes else np.zeros((0, 2)),
            edges=np.concatenate(edges) if edges else np.zeros((0, 2, 2)),
            weights=np.zeros((0, 0)),
            radius=radius,
            quad_segs=quad_segs,
            outer=outer,
            tol=tol,
        )
        g._edges_c = np.ascontiguousarray(g.edges, dtype=float)
        g._free_tol = free.buffer(100 * tol)
        shapely.prepare(g._free_tol)
        if reduced and len(g.nodes):
            vis = g._bitangent_visibility(np.concatenate(nb_prev), np.concatenate(nb_next))
        else:
            vis = g.visible(g.nodes, g.nodes, check_interior=True)
        dist = norm2(g.nodes[:, None, :] - g.nodes[None, :, :])
        g.weights = np.where(vis, dist, np.inf)
        return g

    @classmethod
    def for_scenario(
        cls,
        scenario,
        radius: float,
        quad_segs: int = 8,
        outer: bool = True,
        reduced: bool = False,
    ) -> VisibilityGraph:
        """The graph of a :class:`khsim.sim.scenario.Scenario` for robots of ``radius``."""
        return cls.build(
            scenario.width,
            scenario.height,
            [o.polygon for o in scenario.obstacles],
            radius,
            quad_segs,
            outer,
            reduced,
        )

    def _bitangent_visibility(self, prev: NDArray, nxt: NDArray) -> NDArray[np.bool_]:
        """(M, M) visibility restricted to pairs whose line supports both end vertices."""
        u = self.nodes
        d = u[None, :, :] - u[:, None, :]  # d[i, j] = u_j − u_i

        def supports(at: int) -> NDArray:
            # Line along d through node i (at=0) or node j (at=1): both ring neighbours of
            # that node on one side (or on the line).
            if at == 0:
                a = cross2(d, prev[:, None, :] - u[:, None, :])
                b = cross2(d, nxt[:, None, :] - u[:, None, :])
            else:
                a = cross2(d, prev[None, :, :] - u[None, :, :])
                b = cross2(d, nxt[None, :, :] - u[None, :, :])
            return a * b >= -self.tol

        cand = supports(0) & supports(1)
        np.fill_diagonal(cand, False)
        i, j = np.nonzero(np.triu(cand, k=1))
        ok = self.visible_segments(u[i], u[j], check_interior=True)
        out = np.zeros((len(u), len(u)), dtype=bool)
        out[i[ok], j[ok]] = True
        return out | out.T

    def visible_segments(
        self, a: NDArray, b: NDArray, check_interior: bool = False
    ) -> NDArray[np.bool_]:
        """``(K,)``: does each segment a_k → b_k stay in free space? (see :meth:`visible`)"""
        out = np.zeros(len(a), dtype=bool)
        if len(a) == 0:
            return out
        c = np.ascontiguousarray
        hit = blocked_pairs(c(a, dtype=float), c(b, dtype=float), self._edges_c, self.tol**2)
        out = ~hit & self.in_free(a) & self.in_free(b)
        if check_interior:
            k = np.flatnonzero(out)
            for f in (0.25, 0.5, 0.75):
                bad = ~self.in_free(a[k] + f * (b[k] - a[k]))
                out[k[bad]] = False
        return out

    def in_free(self, points: ArrayLike) -> NDArray[np.bool_]:
        """Is each point in free space (boundary included, within a tiny tolerance)?"""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        return shapely.contains_xy(self._free_tol, p[:, 0], p[:, 1])

    def visible(
        self, p: ArrayLike, q: ArrayLike, check_interior: bool = False
    ) -> NDArray[np.bool_]:
        """``(P, Q)``: does the segment from each ``p`` to each ``q`` stay in free space?

        Both ends must be in free space. A segment is blocked when it properly crosses a
        boundary edge; ``check_interior`` also samples it at 1/4, 1/2 and 3/4, which
        catches chords between two boundary vertices that run inside an obstacle
        (needed for vertex-to-vertex tests; a generic point needs only the crossings).
        """
        p = np.asarray(p, dtype=float).reshape(-1, 2)
        q = np.asarray(q, dtype=float).reshape(-1, 2)
        out = np.zeros((len(p), len(q)), dtype=bool)
        if len(p) == 0 or len(q) == 0:
            return out
        ok_p, ok_q = self.in_free(p), self.in_free(q)
        c = np.ascontiguousarray
        out = ~blocked_grid(c(p), c(q), self._edges_c, self.tol**2)
        out &= ok_p[:, None] & ok_q[None, :]
        if check_interior:
            i, j = np.nonzero(out)
            for f in (0.25, 0.5, 0.75):
                m = p[i] + f * (q[j] - p[i])
                bad = ~self.in_free(m)
                out[i[bad], j[bad]] = False
        return out

    def _augmented(self, extra: NDArray) -> tuple[NDArray, NDArray]:
        """Weights of the graph with ``extra`` points appended (as the last nodes)."""
        pts = np.concatenate([self.nodes, extra])
        m, k = len(self.nodes), len(extra)
        w = np.full((m + k, m + k), np.inf)
        w[:m, :m] = self.weights
        vis = self.visible(extra, pts, check_interior=True)
        d = norm2(extra[:, None, :] - pts[None, :, :])
        w[m:, :] = np.where(vis, d, np.inf)
        w[:, m:] = w[m:, :].T
        np.fill_diagonal(w, np.inf)
        return pts, w

    @staticmethod
    def _dijkstra(w: NDArray, source: int) -> tuple[NDArray, NDArray]:
        i, j = np.nonzero(np.isfinite(w))
        n = len(w)
        # Zero-length edges would vanish in a sparse matrix; lift them to a tiny weight.
        mat = coo_matrix((np.maximum(w[i, j], 1e-300), (i, j)), shape=(n, n)).tocsr()
        dist, pred = dijkstra(mat, directed=False, indices=source, return_predecessors=True)
        return dist, pred

    def shortest_path(self, start: ArrayLike, goal: ArrayLike) -> tuple[float, NDArray]:
        """Length and vertices ``(K, 2)`` of the shortest free path; ``(inf, [])`` if none."""
        s = np.asarray(start, dtype=float).reshape(2)
        g = np.asarray(goal, dtype=float).reshape(2)
        if np.array_equal(s, g):
            return (0.0, s[None].copy()) if self.in_free(s[None])[0] else (np.inf, s[:0])
        pts, w = self._augmented(np.stack([s, g]))
        n = len(pts)
        dist, pred = self._dijkstra(w, n - 1)
        if not np.isfinite(dist[n - 2]):
            return float("inf"), np.zeros((0, 2))
        path, k = [n - 2], n - 2
        while k != n - 1:
            k = int(pred[k])
            path.append(k)
        return float(dist[n - 2]), pts[path]

    def cost_to_go(self, goal: ArrayLike) -> CostToGo:
        """Exact shortest free distance to ``goal`` from every node (see :class:`CostToGo`)."""
        g = np.asarray(goal, dtype=float).reshape(1, 2)
        pts, w = self._augmented(g)
        dist, pred = self._dijkstra(w, len(pts) - 1)
        return CostToGo(self, g[0], pts, dist, pred)


@dataclass
class CostToGo:
    """D(x): the exact shortest collision-free distance from x to one goal.

    D(x) = min over graph points u visible from x of |x − u| + D(u) (the goal itself is
    one of the points, with D = 0), since a shortest path's first bend is at a visible
    reflex vertex. ``points`` is the nodes with the goal last; ``dist`` their D.
    """

    graph: VisibilityGraph
    goal: NDArray[np.float64]
    points: NDArray[np.float64]
    dist: NDArray[np.float64]
    pred: NDArray[np.int32] | None = None  # each node's next node towards the goal (< 0: none)
    _free: NDArray[np.bool_] | None = field(default=None, repr=False, compare=False)

    def query(self, x: ArrayLike) -> NDArray[np.float64]:
        """D at each point ``(P, 2)``; inf outside free space or where the goal is cut off."""
        return self.query_with_parent(x)[0]

    def query_with_parent(self, x: ArrayLike) -> tuple[NDArray, NDArray]:
        """D and the index into ``points`` of the first waypoint (-1 if none)."""
        x = np.ascontiguousarray(np.asarray(x, dtype=float).reshape(-1, 2))
        g = self.graph
        if self._free is None:  # which points are in free space: fixed, asked once
            self._free = g.in_free(self.points)
        if len(x) == 0:
            return np.zeros(0), np.zeros(0, dtype=np.int64)
        total = norm2(x[:, None, :] - self.points[None]) + self.dist[None, :]
        total = np.where(g.in_free(x)[:, None] & self._free[None, :], total, np.inf)
        # :meth:`reference_query_with_parent`'s argmin over the visible points, the
        # crossing tests stopping at the first visible point by total.
        order = np.argsort(total, axis=1, kind="stable")
        pts = np.ascontiguousarray(self.points, dtype=float)
        arg = first_visible(x, pts, total, order, g._edges_c, g.tol**2)
        best = np.where(arg >= 0, total[np.arange(len(x)), np.maximum(arg, 0)], np.inf)
        return best, arg

    def reference_query_with_parent(self, x: ArrayLike) -> tuple[NDArray, NDArray]:
        """:meth:`query_with_parent` testing every point's visibility (the tests compare)."""
        x = np.asarray(x, dtype=float).reshape(-1, 2)
        vis = self.graph.visible(x, self.points)
        total = norm2(x[:, None, :] - self.points[None]) + self.dist[None, :]
        total = np.where(vis, total, np.inf)
        arg = np.argmin(total, axis=1)
        best = total[np.arange(len(x)), arg]
        return best, np.where(np.isfinite(best), arg, -1)

    def next_waypoint(self, x: ArrayLike) -> NDArray[np.float64]:
        """The first point on the shortest path from each ``x`` (the goal if in sight)."""
        _, parent = self.query_with_parent(x)
        return self.points[np.where(parent >= 0, parent, len(self.points) - 1)]


@dataclass
class LocalCostToGo:
    """Exact D for candidates within ``reach`` of known centres, for a batch of robots.

    For a feasible candidate n with |n − c| ≤ v: D(n) ≤ D(c) + v, and its first waypoint u
    satisfies |c − u| + D(u) ≤ D(c) + 2v; only those points are kept. Only boundary edges
    within v of the segment c→u can cut a segment n→u (n ⊂ the disc B(c, v), so n→u lies
    in that capsule); those (point, edge) pairs are the only crossing tests, and a
    candidate tests only the pairs of the points it tries, from the smallest
    |n − u| + D(u) up, until one is in sight (usually the first). The result is exact,
    not an estimate. Queries run in
    :func:`planner.kernels.geodesic_query`; :meth:`reference_totals` is the same test in
    numpy, kept for the tests.
    """

    points: NDArray[np.float64]  # (B, U, 2), padded far away
    dist: NDArray[np.float64]  # (B, U), inf padding
    n_points: NDArray[np.int64]  # (B,)
    pair_u: NDArray[np.int64]  # (B, P): the point of each (point, edge) pair, 0 padding
    pair_edges: NDArray[np.float64]  # (B, P, 2, 2), FAR padding
    n_pairs: NDArray[np.int64]  # (B,)
    eps: float
    centres: NDArray[np.float64] | None = None  # (B, 2): lets a query stop early
    # Derived (see __post_init__), computed there unless given:
    ptr: NDArray[np.int64] | None = None  # (B, U + 1): point u's pairs are ptr[u]:ptr[u + 1]
    side: NDArray[np.float64] | None = None  # (B, P): u's side of each pair's edge
    perm: NDArray[np.int64] | None = None  # (B, U): the points by score at the centre
    score_lo: NDArray[np.float64] | None = None  # (B, U): those scores less a margin

    @classmethod
    def build(
        cls, ctg: list[CostToGo], centres: NDArray, d_centres: NDArray, reach: NDArray
    ) -> LocalCostToGo:
        """The kept points and pairs of robots with tables ``ctg`` at ``centres``, their
        D there ``d_centres`` and move lengths ``reach``; compiled
        (:func:`planner.kernels.local_geodesic`) when the tables share one graph, as in
        a planning step, else :meth:`build_reference`."""
        if not ctg or len({id(c.graph) for c in ctg}) > 1:
            return cls.build_reference(ctg, centres, d_centres, reach)
        graph, c = ctg[0].graph, np.ascontiguousarray
        centres = c(centres, dtype=float)
        out = local_geodesic(
            np.stack([t.points for t in ctg]),
            np.stack([t.dist for t in ctg]),
            centres,
            c(d_centres, dtype=float),
            c(reach, dtype=float),
            c(graph.edges, dtype=float).reshape(-1, 2, 2),
            graph.tol * graph.tol,
        )
        pts, dist, n_pts, pu, pe, n_pairs, ptr, side, perm, score_lo, _ = out
        eps = graph.tol * graph.tol
        return cls(pts, dist, n_pts, pu, pe, n_pairs, eps, centres, ptr, side, perm, score_lo)

    @classmethod
    def build_reference(
        cls, ctg: list[CostToGo], centres: NDArray, d_centres: NDArray, reach: NDArray
    ) -> LocalCostToGo:
        """:meth:`build` in numpy (the compiled build is checked against it)."""
        sel_pts, sel_d, pair_u, pair_e = [], [], [], []
        for k, c in enumerate(ctg):
            cen, v = centres[k], float(reach[k])
            bound = d_centres[k] + 2.0 * v + 1e-9 * (1.0 + abs(d_centres[k]))
            if not np.isfinite(bound):
                bound = np.inf
            score = norm2(c.points - cen) + c.dist
            keep = np.flatnonzero(np.isfinite(c.dist) & (score <= bound))
            pts = np.ascontiguousarray(c.points[keep])
            edges = c.graph.edges
            if len(pts) and len(edges):
                iu, ie = capsule_pairs(float(cen[0]), float(cen[1]), v, pts, edges)
            else:
                iu = ie = np.zeros(0, dtype=np.int64)
            sel_pts.append(pts)
            sel_d.append(c.dist[keep])
            pair_u.append(iu)
            pair_e.append(edges[ie])
        b = len(ctg)
        umax = max(1, max((len(p) for p in sel_pts), default=0))
        pmax = max(1, max((len(p) for p in pair_u), default=0))
        points = np.full((b, umax, 2), FAR)
        dist = np.full((b, umax), np.inf)
        pu = np.zeros((b, pmax), dtype=np.int64)
        pe = np.full((b, pmax, 2, 2), FAR)
        for k in range(b):
            points[k, : len(sel_pts[k])] = sel_pts[k]
            dist[k, : len(sel_d[k])] = sel_d[k]
            pu[k, : len(pair_u[k])] = pair_u[k]
            pe[k, : len(pair_u[k])] = pair_e[k]
        tol = ctg[0].graph.tol if ctg else 1e-9
        n_pts = np.array([len(p) for p in sel_pts], dtype=np.int64)
        n_pairs = np.array([len(p) for p in pair_u], dtype=np.int64)
        return cls(points, dist, n_pts, pu, pe, n_pairs, tol * tol, np.asarray(centres, float))

    def __post_init__(self) -> None:
        if self.ptr is not None:
            return
        # Each robot's pairs grouped by point (stable: capsule_pairs already emits them
        # so), ptr[b, u]:ptr[b, u + 1] being point u's; the order of a point's pairs does
        # not change any answer.
        u_count = self.points.shape[1]
        real = np.arange(self.pair_u.shape[1]) < self.n_pairs[:, None]
        key = np.where(real, self.pair_u, u_count)
        order = np.argsort(key, axis=1, kind="stable")
        self.pair_u = np.take_along_axis(self.pair_u, order, axis=1)
        self.pair_edges = np.take_along_axis(self.pair_edges, order[..., None, None], axis=1)
        key = np.take_along_axis(key, order, axis=1)
        rows = [np.searchsorted(row, np.arange(u_count + 1)) for row in key]
        self.ptr = np.array(rows, dtype=np.int64).reshape(len(key), u_count + 1)
        # The side of u (segment end) w.r.t. each pair's edge does not depend on the query
        # point: folded into a sign, so the per-candidate test is one product.
        e = self.pair_edges
        u = np.take_along_axis(self.points, self.pair_u[..., None], axis=1)
        dq = e[:, :, 1] - e[:, :, 0]
        d2 = dq[..., 0] * (u[..., 1] - e[:, :, 0, 1]) - dq[..., 1] * (u[..., 0] - e[:, :, 0, 0])
        eps = self.eps
        self.side = np.where(d2 < -eps, 1.0, np.where(d2 > eps, -1.0, 0.0))
        self._order_by_score()

    def _order_by_score(self) -> None:
        """Each robot's points by |c − u| + D(u) (``perm``), with that score less a
        rounding margin (``score_lo``): |n − u| + D(u) ≥ score − |n − c| for every n, so
        a query may stop at the first point whose bound exceeds its best total. Without
        centres the points keep their order and the bound is −inf."""
        b, u_count = self.dist.shape
        if self.centres is None:
            self.perm = np.tile(np.arange(u_count, dtype=np.int64), (b, 1))
            self.score_lo = np.full((b, u_count), -np.inf)
            return
        score = norm2(self.points - self.centres[:, None, :]) + self.dist
        self.perm = np.argsort(score, axis=1, kind="stable").astype(np.int64)
        s = np.take_along_axis(score, self.perm, axis=1)
        finite = np.isfinite(s)  # padding scores are inf
        self.score_lo = np.where(finite, s - 1e-9 * (1.0 + np.abs(np.where(finite, s, 0))), np.inf)

    def query(self, x: NDArray) -> NDArray[np.float64]:
        """D at candidates ``(B, N, 2)`` -> ``(B, N)`` (inf where no kept point is visible)."""
        return self._query(x)[0]

    def query_waypoint(self, x: NDArray) -> tuple[NDArray, NDArray]:
        """D ``(B, N)`` and the first waypoint ``(B, N, 2)`` of the path from each ``x``."""
        d, arg = self._query(x)
        pts = np.take_along_axis(
            self.points, np.maximum(arg, 0).reshape(len(arg), -1)[..., None], axis=1
        )
        return d, pts.reshape(*arg.shape, 2)

    def kernel_args(self) -> tuple:
        """The arrays :func:`planner.kernels.geodesic_query` takes after ``x``."""
        return (
            self.points,
            self.dist,
            self.n_points,
            self._centres_or_zero(),
            self.perm,
            self.score_lo,
            self.ptr,
            self.pair_edges,
            self.side,
            self.eps,
        )

    def _centres_or_zero(self) -> NDArray:
        c = self.centres if self.centres is not None else np.zeros((len(self.dist), 2))
        return np.ascontiguousarray(c, dtype=float)

    def _query(self, x: NDArray) -> tuple[NDArray, NDArray]:
        return geodesic_query(np.ascontiguousarray(x, dtype=float), *self.kernel_args())

    def reference_totals(self, x: NDArray) -> NDArray:
        """|x − u| + D(u) per kept point ``(B, N, U)``, inf where a pair's edge cuts x→u:
        the numpy statement of what the kernel computes (the test of :func:`segments_cross`
        with the per-step half folded into ``side``)."""
        xx, xy = x[:, :, None, 0], x[:, :, None, 1]
        ux, uy = self.points[:, None, :, 0], self.points[:, None, :, 1]
        total = np.sqrt((xx - ux) ** 2 + (xy - uy) ** 2) + self.dist[:, None, :]
        e = self.pair_edges[:, None]
        q0x, q0y, q1x, q1y = e[..., 0, 0], e[..., 0, 1], e[..., 1, 0], e[..., 1, 1]
        u = np.take_along_axis(self.points, self.pair_u[..., None], axis=1)[:, None]
        eps = self.eps
        rx, ry = xx - q0x, xy - q0y
        d1 = ((q1x - q0x) * ry - (q1y - q0y) * rx) * self.side[:, None]
        dpx, dpy = u[..., 0] - xx, u[..., 1] - xy
        d3 = dpx * -ry - dpy * -rx
        d4 = dpx * (q1y - xy) - dpy * (q1x - xx)
        hit = (d1 > eps) & (((d3 > eps) & (d4 < -eps)) | ((d3 < -eps) & (d4 > eps)))
        real = np.arange(self.pair_u.shape[1]) < self.n_pairs[:, None]
        hit &= real[:, None, :]
        onehot = np.zeros((*self.pair_u.shape, self.points.shape[1]))
        np.put_along_axis(onehot, self.pair_u[..., None], 1.0, axis=2)
        blocked = np.matmul(hit.astype(float), onehot) > 0
        return np.where(blocked, np.inf, total)
