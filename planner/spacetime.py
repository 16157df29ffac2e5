"""The ``spacetime`` coordination: prioritised planning in space and time along the
exact shortest paths, waiting instead of dodging.

Every robot gets a whole trajectory, one position per planning step, before anyone
moves. Robots are planned one after another in a priority order; each plans against

* the trajectories of the robots planned before it (each of them, once arrived, parks on
  its goal for good), with the exact swept-disc test of the step planner, and
* the robots not planned yet, as discs standing where they are now (they will plan
  round everything above them later, so every pair is safe by construction).

A robot's trajectory is a best-first (A*) search over (position, step) states. From a
state it may wait, advance along its own exact shortest path by a whole, three quarters,
half or a quarter step (the chord is tested against the obstacles exactly), or step a
whole or half step in one of eight directions. A step costs its length plus ``wait_cost``
(in step lengths), so the search takes the shortest path in length first and among those
the earliest arrival, and it waits rather than detouring unless the wait is long; the
heuristic is the exact remaining distance plus ``wait_cost`` times the steps it needs at
least: to cover that distance, and no fewer than until its goal is free of the robots
planned before it (admissible). A robot is done when it stands on its goal and no robot
planned before it touches the goal from then on.

The priority order starts with the longest shortest path first and is then fixed up by
two rules that decide most crowded encounters before they happen: a robot standing on
another robot's shortest path goes first (it moves out of the way by going on), and a
robot whose path crosses another robot's goal goes before that robot (it passes before
the other parks). A robot whose search fails, or whose path would exceed ``ratio_bound``
times its shortest, is moved to the front and every robot is planned again
(``restarts`` at most); the best complete plan is kept.

The step planner plays the plan back one step per ``plan_step`` and plans again from the
measured positions when a robot is off its planned position (HIL runs); where no
complete plan is found the deadlock rules take over (``fallback``).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from planner import spacetime_kernels as kernels
from planner.geometry import (
    edges_near,
    norm2,
    point_segment_distance,
    segment_segment_distance,
    swept_distance,
)
from planner.spacetime_kernels import as_points
from planner.state import PlannerState
from planner.visibility import CostToGo, LocalCostToGo

DIRECTIONS = np.linspace(0.0, 2.0 * np.pi, 8, endpoint=False)
ADVANCES = (1.0, 0.75, 0.5, 0.25)  # shares of a step along the shortest path
# Pushes of each advance away from the nearest obstacle (in body radii): a straight move
# cannot follow a rounded corner (a whole step round a Khepera's corner swings 0.41 r
# out), and the cost-to-go graph's offset may cut a corner by 0.05 r.
SPACETIME_TOLERANCE = 0.05  # off the plan by more than this × r: plan again
REPLAN_TRIES = 20  # steps in a row a failed re-plan is tried again before reserve takes over
PUSHES = (0.0, 0.03, 0.07, 0.15, 0.3, 0.45)
SIDE_STEPS = (1.0, 0.5)  # shares of a step in each direction
# Where the near-shortest search runs out of expansions (a robot must dodge one that
# passes through where it stands), greedier ones: each dives for the goal, found fast.
GREEDIER = ((1.5, 800), (3.0, 800))  # (heuristic weight, expansions)
# Where no complete plan is found with those, the whole plan once more with deeper ones
# (as deep as a search may go: ``max_expansions``).
GREEDIER_RETRY = ((1.5, 1500), (3.0, 1500))
LONG_WAITS = (2, 4, 8, 16)  # steps of waiting a search takes in one go


@dataclass(frozen=True)
class SpaceTimeParams:
    """How the space-time plan is searched (lengths in the scenario's units)."""

    radius: float  # robot radius (with any planning margin)
    step: float  # step length v
    contact_margin: float = 1e-3  # a gap below this fraction of r counts as contact
    goal_tol: float = 1.4  # ε: within it of its goal a robot has arrived
    wait_cost: float = 0.05  # cost of a step, in step lengths, on top of its length
    horizon: int = 300  # steps a trajectory may take at most
    max_expansions: int = 1500  # per robot search
    ratio_bound: float = 1.2  # a planned path longer than this × shortest is re-ordered
    restarts: int = 10  # re-orderings tried after the first pass
    greed: float = 1.05  # weight of the heuristic (> 1: deeper first, paths within it)
    greedier: tuple[tuple[float, int], ...] = GREEDIER  # the searches after that one
    jit: bool = True  # the map tests compiled (planner.spacetime_kernels); False: numpy

    @property
    def contact(self) -> float:
        return 2.0 * self.radius * (1.0 + self.contact_margin)


@dataclass
class SpaceTimePlan:
    """Trajectories ``(T + 1, R, 2)`` from the planned positions at step 0, and the order."""

    positions: NDArray
    order: list[int]
    lengths: NDArray  # planned path length per robot
    shortest: NDArray  # exact shortest distance per robot at planning time
    restarts: int  # re-orderings it took
    contact: NDArray | None = None  # (R, R): how near each pair was planned to come, at most

    def at(self, t: int) -> NDArray:
        """Everyone's planned position at step ``t`` (parked on the last one after)."""
        return self.positions[min(t, len(self.positions) - 1)]


class MapView:
    """What the search needs of the static map: edges, table size, cost-to-go graphs."""

    def __init__(self, world, params: SpaceTimeParams) -> None:
        self.world = world
        self.p = params
        self.edges = world.edges
        self._edges = as_points(np.asarray(world.edges).reshape(-1, 2, 2))
        self.width, self.height = float(world.width), float(world.height)
        self._index: dict[int, dict[bytes, int]] = {}
        self._tables: dict[int, tuple] = {}
        self._moves: dict[tuple[int, bytes], tuple] = {}
        v = params.step
        self._offsets = np.array(
            [(s * v * math.cos(a), s * v * math.sin(a)) for s in SIDE_STEPS for a in DIRECTIONS]
        )
        graph = world.graph
        self._graph_edges = as_points(np.asarray(graph.edges).reshape(-1, 2, 2))
        self._graph_eps = graph.tol * graph.tol
        r = params.radius
        self._geo = np.array([r, v, params.contact_margin, self.width, self.height])
        self._pushes = np.array(PUSHES) * r
        self._advances = np.array(ADVANCES)

    def ctg(self, goal: NDArray) -> CostToGo:
        return self.world.cost_to_go(goal)

    def node_index(self, ctg: CostToGo) -> dict[bytes, int]:
        key = id(ctg)
        if key not in self._index:
            self._index[key] = {row.tobytes(): k for k, row in enumerate(ctg.points)}
        return self._index[key]

    def _table(self, ctg: CostToGo) -> tuple:
        """``ctg``'s arrays as :func:`planner.spacetime_kernels.moves` takes them, kept
        per table: points, D, next nodes, each node's index by :meth:`node_index` (a
        repeated point has its last one), the goal."""
        key = id(ctg)
        if key not in self._tables:
            index = self.node_index(ctg)
            canon = np.array([index[row.tobytes()] for row in ctg.points], dtype=np.int64)
            pred = np.zeros(0, np.int64) if ctg.pred is None else ctg.pred.astype(np.int64)
            goal = as_points(ctg.goal)
            self._tables[key] = (as_points(ctg.points), as_points(ctg.dist), pred, canon, goal)
        return self._tables[key]

    def feasible(self, p: NDArray, q: NDArray) -> NDArray[np.bool_]:
        """Do the straight moves p → q ``(C, 2)`` keep the disc off obstacles and walls?

        From a ``p`` already nearer an obstacle than the disc's radius (a measured pose
        in a HIL run, the planning radius carrying a margin over the body's), a move is
        allowed that comes no nearer than ``p`` is: the robot can leave, never go deeper.
        Compiled (:mod:`planner.spacetime_kernels`) unless ``params.jit`` is off.
        """
        if not self.p.jit:
            return self.feasible_numpy(p, q)
        c = self.p.radius * (1.0 + self.p.contact_margin)
        reach = self.p.step + c + 1.0
        return kernels.feasible(
            as_points(p), as_points(q), self._edges, reach, c, self.width, self.height
        )

    def feasible_numpy(self, p: NDArray, q: NDArray) -> NDArray[np.bool_]:
        """:meth:`feasible` in numpy: the reference."""
        c = self.p.radius * (1.0 + self.p.contact_margin)
        ok = (q[:, 0] >= c) & (q[:, 0] <= self.width - c)
        ok &= (q[:, 1] >= c) & (q[:, 1] <= self.height - c)
        near = edges_near(self.edges, p[None], self.p.step + c + 1.0)[0]
        if len(near):
            d = segment_segment_distance(
                p[None, None], q[:, None], near[None, :, 0], near[None, :, 1]
            ).min(axis=1)
            inside = float(point_segment_distance(p[None], near[:, 0], near[:, 1]).min())
            ok &= d > c if inside > c else d >= inside
        return ok

    def moves(
        self, ctg: CostToGo, pos: NDArray, d: float, wp: int
    ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """The moves from ``pos`` the map allows, towards ``ctg``'s goal: end points
        ``(C, 2)`` (waiting first), their D, first waypoints and lengths. They do not
        depend on the step, so they are kept per (goal, exact position). Compiled
        (:func:`planner.spacetime_kernels.moves`) unless ``params.jit`` is off."""
        key = (id(ctg), pos.tobytes())
        hit = self._moves.get(key)
        if hit is not None:
            return hit
        if self.p.jit:
            points, dist, pred, canon, goal = self._table(ctg)
            out = kernels.moves(
                as_points(pos), float(d), int(wp), points, dist, pred, canon, goal,
                self._edges, self._graph_edges, self._graph_eps, self._offsets,
                self._advances, self._pushes, self._geo, float(self.p.goal_tol),
            )  # fmt: skip
        else:
            out = self.moves_numpy(ctg, pos, d, wp)
        if len(self._moves) > 200_000:
            self._moves.clear()
        self._moves[key] = out
        return out

    def moves_numpy(
        self, ctg: CostToGo, pos: NDArray, d: float, wp: int
    ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """:meth:`moves` in numpy, uncached: the reference."""
        v = self.p.step
        cands = [pos[None]]
        if d > 1e-9 and wp >= 0:
            ahead = np.array([advance(ctg, wp, pos, f * v) for f in ADVANCES])
            cands.append(self.least_pushed(pos, ahead))
        # Side steps land on a lattice of quarter steps, so dodging and coming back
        # revisits the same positions (their moves are cached, their states merge).
        lattice = 0.25 * v
        side = np.round((pos + self._offsets) / lattice) * lattice
        side = side[(norm2(side - pos) > 0.2 * v) & (norm2(side - pos) <= v)]
        ahead = np.concatenate(cands[1:]) if len(cands) > 1 else np.zeros((0, 2))
        if len(ahead) and len(side):  # a side step next to an advance adds only ties
            side = side[norm2(side[:, None] - ahead[None]).min(axis=1) > 0.1 * v]
        if len(side):
            side = side[self.feasible(pos, side)]
        cand = np.concatenate([*cands, side])
        local = LocalCostToGo.build([ctg], pos[None], np.array([d]), np.array([v + 1.0]))
        dc, wpts = local.query_waypoint(cand[None])
        dc, wpts = dc[0], wpts[0]
        dc[0] = d  # waiting
        index = self.node_index(ctg)
        wc = np.array([index.get(w.tobytes(), -1) for w in wpts])
        wc[0] = wp
        at_goal = (dc <= 1e-9) | (norm2(cand - ctg.goal) <= self.p.goal_tol)
        dc[at_goal], wc[at_goal] = 0.0, len(ctg.points) - 1  # arrived (within ε)
        keep = np.isfinite(dc)
        keep[0] = True
        return cand[keep], dc[keep], wc[keep], norm2(cand[keep] - pos)

    def pushed(self, p: NDArray, q: NDArray) -> NDArray:
        """Each ``q`` ``(A, 2)`` and copies pushed away from the obstacle edge nearest to
        the middle of p → q by :data:`PUSHES` (``(A · len(PUSHES), 2)``). Compiled unless
        ``params.jit`` is off."""
        if not self.p.jit:
            return self.pushed_numpy(p, q)
        reach = self.p.step + 2.0 * self.p.radius
        push = np.array(PUSHES) * self.p.radius
        return kernels.pushed(as_points(p), as_points(q), self._edges, reach, push, self.p.step)

    def pushed_numpy(self, p: NDArray, q: NDArray) -> NDArray:
        """:meth:`pushed` in numpy: the reference."""
        near = edges_near(self.edges, p[None], self.p.step + 2.0 * self.p.radius)[0]
        if not len(near):
            return q
        m = 0.5 * (p[None] + q)  # (A, 2)
        a, b = near[None, :, 0], near[None, :, 1]
        ab = b - a
        s = np.clip(((m[:, None] - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0, 1)
        foot = a + s[..., None] * ab  # (A, E, 2)
        k = norm2(m[:, None] - foot).argmin(axis=1)
        away = m - foot[np.arange(len(m)), k]
        away = away / np.maximum(norm2(away), 1e-9)[:, None]
        push = np.array(PUSHES) * self.p.radius
        out = (q[:, None] + push[None, :, None] * away[:, None]).reshape(-1, 2)
        # never more than a step: a pushed point is pulled back along its move
        d = norm2(out - p)
        return p + (out - p) * np.minimum(1.0, self.p.step / np.maximum(d, 1e-12))[:, None]

    def least_pushed(self, p: NDArray, q: NDArray) -> NDArray:
        """Each ``q`` pushed by the least of :data:`PUSHES` that makes p → q feasible
        (those no push makes feasible are left out)."""
        k = len(PUSHES)
        cand = self.pushed(p, q)
        if len(cand) == len(q):
            return q
        ok = self.feasible(p, cand).reshape(len(q), k)
        first = ok.argmax(axis=1)
        keep = ok.any(axis=1)
        return cand.reshape(len(q), k, 2)[np.arange(len(q)), first][keep]


def advance(ctg: CostToGo, first: int, p: NDArray, length: float) -> NDArray:
    """The point ``length`` along the shortest path from ``p`` (first waypoint index
    ``first``) to the goal; the goal if that is nearer."""
    goal_idx = len(ctg.points) - 1
    q, rem, k = p, length, first
    while True:
        u = ctg.points[k]
        seg = float(norm2(u - q))
        if seg >= rem:
            return q + (u - q) * (rem / seg)
        rem -= seg
        q = u
        if k == goal_idx or ctg.pred is None or ctg.pred[k] < 0:
            return q.copy()
        k = int(ctg.pred[k])


class Occupancy:
    """The robots planned before one robot (trajectories) and after it (standing discs).

    Two discs touch at ``params.contact``; a robot starting nearer a teammate than that
    (``origin``: a measured pose in a HIL run, an execution error of a fraction of a mm)
    may not come nearer than it starts, as it may not go deeper into an obstacle's margin
    (:meth:`MapView.feasible`); it can leave. Likewise a robot whose ``goal`` is nearer
    a planned teammate's last position than contact (goals drawn a body diameter and a
    few mm apart, planned with a radius carrying a margin: ``clutter-30x25-s8``'s robots
    1 and 16, 75.1 mm against 76.08) may come as near that teammate as its goal is to
    the teammate's last position, and no nearer: both can park."""

    def __init__(
        self,
        traj: NDArray,
        standing: NDArray,
        params: SpaceTimeParams,
        origin: NDArray | None = None,
        goal: NDArray | None = None,
    ) -> None:
        self.traj = traj  # (T + 1, H, 2); parked on the last row after T
        self.standing = standing  # (K, 2)
        self.p = params
        self._traj = as_points(traj)
        self._standing = as_points(np.asarray(standing).reshape(-1, 2))
        first, last = (self._traj[0], self._traj[-1]) if len(self._traj) else (None, None)
        self.contact_traj = np.minimum(
            _pair_contact(first, origin, params), _pair_contact(last, goal, params)
        )
        self.contact_standing = _pair_contact(self._standing, origin, params)

    def at(self, t: int) -> NDArray:
        return self.traj[min(t, len(self.traj) - 1)]

    def free(self, p: NDArray, q: NDArray, t: int) -> NDArray[np.bool_]:
        """Are the moves p → q ``(C, 2)`` over step t → t + 1 clear of everyone?
        Compiled (:mod:`planner.spacetime_kernels`) unless ``params.jit`` is off."""
        if not self.p.jit:
            return self.free_numpy(p, q, t)
        reach = 2.0 * self.p.step + self.p.contact + 1.0
        last = len(self._traj) - 1
        a0, a1 = self._traj[min(t, last)], self._traj[min(t + 1, last)]
        return kernels.free(
            as_points(p),
            as_points(q),
            a0,
            a1,
            self._standing,
            self.contact_traj,
            self.contact_standing,
            reach,
        )

    def free_numpy(self, p: NDArray, q: NDArray, t: int) -> NDArray[np.bool_]:
        """:meth:`free` in numpy: the reference."""
        contact = self.p.contact
        reach = 2.0 * self.p.step + contact + 1.0
        ok = np.ones(len(q), dtype=bool)
        if self.traj.shape[1]:
            a0, a1 = self.at(t), self.at(t + 1)
            near = norm2(a0 - p) <= reach
            if near.any():
                d = swept_distance(p[None, None], q[:, None], a0[near][None], a1[near][None])
                ok &= (d > self.contact_traj[near][None]).all(axis=1)
        if len(self.standing):
            near = norm2(self.standing - p) <= reach
            if near.any():
                s = self.standing[near]
                d = point_segment_distance(s[None], p[None, None], q[:, None])
                ok &= (d > self.contact_standing[near][None]).all(axis=1)
        return ok

    def can_wait(self, p: NDArray, t: int, most: int) -> int:
        """How many steps from ``t`` on (at most ``most``) standing at ``p`` stays clear.
        Compiled unless ``params.jit`` is off."""
        if not self.traj.shape[1]:
            return most
        if not self.p.jit:
            return self.can_wait_numpy(p, t, most)
        return int(kernels.can_wait(as_points(p), self._traj, t, most, self.contact_traj))

    def can_wait_numpy(self, p: NDArray, t: int, most: int) -> int:
        """:meth:`can_wait` in numpy: the reference."""
        if not self.traj.shape[1]:
            return most
        rows = np.minimum(np.arange(t, t + most + 1), len(self.traj) - 1)
        seg = self.traj[rows]  # (most + 1, H, 2)
        gap = point_segment_distance(p[None, None], seg[:-1], seg[1:])
        hit = (gap <= self.contact_traj[None]).any(axis=1)
        k = np.flatnonzero(hit)
        return int(k[0]) if len(k) else most

    def goal_free_from(self, goal: NDArray) -> float:
        """The first step from which nobody touches ``goal`` again (inf: never)."""
        if len(self.standing) and (norm2(self.standing - goal) <= self.contact_standing).any():
            return math.inf
        if not self.traj.shape[1]:
            return 0.0
        if (norm2(self.traj[-1] - goal) <= self.contact_traj).any():
            return math.inf
        a0, a1 = self.traj[:-1], self.traj[1:]
        if not len(a0):
            return 0.0
        gap = point_segment_distance(goal[None, None], a0, a1)
        hit = (gap <= self.contact_traj[None]).any(axis=1)
        k = np.flatnonzero(hit)
        return float(k[-1] + 1) if len(k) else 0.0


def _pair_contact(
    others: NDArray | None, origin: NDArray | None, params: SpaceTimeParams
) -> NDArray[np.float64]:
    """The contact distance to each of ``others`` ``(H, 2)`` of a robot starting at
    ``origin``: ``params.contact``, or a hair under their distance where that is less."""
    n = 0 if others is None else len(others)
    contact = np.full(n, params.contact)
    if n and origin is not None:
        start = norm2(others - np.asarray(origin, dtype=float))
        inside = start < contact
        contact[inside] = start[inside] * (1.0 - 1e-9)
    return contact


def search(view: MapView, occ: Occupancy, start: NDArray, goal: NDArray) -> NDArray | None:
    """Robot's trajectory ``(T + 1, 2)`` from ``start`` to ``goal``, or None: the
    near-shortest search first, then greedier ones (``view.p.greedier``)."""
    for greed, budget in ((view.p.greed, view.p.max_expansions // 4), *view.p.greedier):
        found = _search(view, occ, start, goal, greed, min(budget, view.p.max_expansions))
        if found is not None:
            return found
    return None


def _search(
    view: MapView,
    occ: Occupancy,
    start: NDArray,
    goal: NDArray,
    greed: float,
    budget: int,
    t0: int = 0,
) -> NDArray | None:
    """Weighted A* (heuristic × ``greed``) over (position, step) states."""
    p = view.p
    v, lam = p.step, p.wait_cost * p.step
    ctg = view.ctg(goal)
    d0, parent = ctg.query_with_parent(start[None])
    if norm2(start - goal) <= p.goal_tol:
        d0[0] = 0.0
    elif not np.isfinite(d0[0]):
        d0[0] = _distance_off_graph(view, ctg, start)
        if not np.isfinite(d0[0]):
            return None
    free_from = occ.goal_free_from(goal)
    if not math.isfinite(free_from):
        return None
    if norm2(start - goal) <= p.goal_tol and t0 >= free_from:
        return start[None].copy()

    def h(d: float, t: int) -> float:
        # every step costs at least lam: d / v steps to go at least, and no arrival
        # before free_from (a robot planned earlier passes the goal until then)
        wait = free_from - t - d / v
        if wait > 0:
            return greed * (d * (1.0 + lam / v) + lam * wait)
        return greed * d * (1.0 + lam / v)

    states = [(start.copy(), t0, float(d0[0]), int(parent[0]), -1)]  # pos, t, D, wp, prev
    heap = [(round(h(float(d0[0]), t0), 3), -0.0, 0)]  # ties: the deeper state first
    best_g = {_key(start, t0, float(d0[0])): 0.0}
    expansions = 0
    while heap and expansions < budget:
        _, neg_g, k = heapq.heappop(heap)
        g = -neg_g
        pos, t, d, wp, _ = states[k]
        if best_g.get(_key(pos, t, d), math.inf) < g - 1e-9:
            continue
        if d <= 1e-9 and t >= free_from:
            return _trace(states, k, t0)
        expansions += 1
        if t - t0 >= p.horizon:
            continue
        cand, dc, wc, step_len = view.moves(ctg, pos, d, wp)
        ok = occ.free(pos, cand, t)
        if not ok.any():
            continue
        succ = [(c, 1) for c in np.flatnonzero(ok)]
        if ok[0]:  # long waits in one expansion each (the search need not crawl through)
            free = occ.can_wait(pos, t, LONG_WAITS[-1])
            succ += [(0, w) for w in LONG_WAITS if w <= free]
        for c, w in succ:
            q, dq, wq = cand[c], float(dc[c]), int(wc[c])
            if c == 0:  # waiting keeps the state's D (a start off the graph: see above)
                dq, wq = d, wp
            ng = g + float(step_len[c]) + w * lam
            key = _key(q, t + w, dq)
            if ng >= best_g.get(key, math.inf) - 1e-9:
                continue
            best_g[key] = ng
            states.append((q, t + w, dq, wq, k))
            heapq.heappush(heap, (round(ng + h(dq, t + w), 3), -ng, len(states) - 1))
    return None


def _distance_off_graph(view: MapView, ctg: CostToGo, start: NDArray) -> float:
    """D at a start the cost-to-go graph cannot see from: a measured pose a hair inside
    an obstacle's planning margin (HIL runs), which no waypoint is visible from. The
    least over the start's side steps (which may leave the margin, never go deeper) of
    the step's length plus D where it ends; inf if none has a finite D."""
    cand, dc, _, step_len = view.moves(ctg, start, math.inf, -1)
    total = dc[1:] + step_len[1:]
    return float(total.min()) if len(total) else math.inf


def _key(p: NDArray, t: int, d: float) -> tuple[int, int, int, bool]:
    """A state's merge key: its 2 mm cell and step, and whether it has arrived (D = 0): a
    last move onto the goal ends in the cell it starts in when under 2 mm, and a wait
    there, cheaper, took the key (clutter-20x25-s6's robot 15 never arrived, alone)."""
    return (round(float(p[0]) * 0.5), round(float(p[1]) * 0.5), t, d <= 1e-9)


def _trace(states: list, k: int, t0: int) -> NDArray:
    """The positions of state k's chain, one per step (a long wait repeats one)."""
    out = []
    while k >= 0:
        pos, t, _, _, prev = states[k]
        steps = t - states[prev][1] if prev >= 0 else 1
        out.extend([pos] * steps)
        k = prev
    return np.array(out[::-1])


def initial_order(view: MapView, pos: NDArray, goals: NDArray) -> list[int]:
    """Longest shortest path first, fixed up by who stands on whose path (see the module
    doc): a robot standing on i's shortest path goes before i; i goes before a robot whose
    goal is on i's path."""
    n = len(pos)
    paths, dist = [], np.zeros(n)
    for i in range(n):
        d, path = view.world.graph.shortest_path(pos[i], goals[i])
        dist[i] = d if np.isfinite(d) else norm2(pos[i] - goals[i])
        paths.append(path if len(path) >= 2 else np.array([pos[i], goals[i]]))
    contact = view.p.contact
    before: list[set[int]] = [set() for _ in range(n)]  # before[i]: robots that go before i
    for i in range(n):
        a, b = paths[i][:-1], paths[i][1:]
        for j in range(n):
            if j == i:
                continue
            if point_segment_distance(pos[j][None], a, b).min() <= contact:
                before[i].add(j)  # j stands on i's path: j goes first
            if point_segment_distance(goals[j][None], a, b).min() <= contact:
                before[j].add(i)  # j's goal on i's path: i passes first
    rank = np.argsort(np.lexsort((np.arange(n), -dist)))
    return _topological(before, rank)


def _topological(before: list[set[int]], rank: NDArray) -> list[int]:
    """An order honouring ``before`` where it has no cycle; ties and cycles by rank."""
    n = len(before)
    left = set(range(n))
    order: list[int] = []
    while left:
        ready = [i for i in left if not (before[i] & left)]
        pick = min(ready or left, key=lambda i: rank[i])
        order.append(pick)
        left.remove(pick)
    return order


def plan_with_retry(
    view: MapView, pos: NDArray, goals: NDArray, order: list[int] | None = None
) -> SpaceTimePlan | None:
    """:func:`plan_all`; where it finds no complete plan, :func:`plan_all` once more with
    the deeper greedier searches of :data:`GREEDIER_RETRY` (a plan found the first time
    is the same as without the retry)."""
    plan = plan_all(view, pos, goals, order)
    if plan is None and view.p.greedier != GREEDIER_RETRY:
        view.p = replace(view.p, greedier=GREEDIER_RETRY)
        plan = plan_all(view, pos, goals, order)
    return plan


def plan_all(
    view: MapView, pos: NDArray, goals: NDArray, order: list[int] | None = None
) -> SpaceTimePlan | None:
    """Plan every robot in priority order, re-ordering on a failure or a long path; the
    complete plan with the smallest mean path ratio, or None."""
    p = view.p
    n = len(pos)
    order = list(order) if order is not None else initial_order(view, pos, goals)
    shortest = np.array(
        [float(view.ctg(goals[i]).query(pos[i][None])[0]) for i in range(n)], dtype=float
    )
    passes = Passes(view, pos, goals)
    tried = {passes.state(order)}
    best: SpaceTimePlan | None = None
    best_score = math.inf
    for attempt in range(p.restarts + 1):
        trajs, bad = passes.plan(order)
        if trajs is not None:
            positions = _stack([trajs[i] for i in range(n)])
            lengths = norm2(np.diff(positions, axis=0)).sum(axis=0)
            ratio = np.where(shortest > 1e-9, lengths / np.maximum(shortest, 1e-9), 1.0)
            score = float(ratio.mean())
            if score < best_score:
                contact = _plan_contact(p, positions, goals, order)
                best = SpaceTimePlan(positions, list(order), lengths, shortest, attempt, contact)
                best_score = score
            over = [i for i in order if ratio[i] > p.ratio_bound]
            if not over:
                break
            bad = max(over, key=lambda i: ratio[i])
        order = passes.repair(order, bad, tried)
        if order is None:
            break
        tried.add(passes.state(order))
    return best


def _plan_contact(
    p: SpaceTimeParams, positions: NDArray, goals: NDArray, order: list[int]
) -> NDArray:
    """The nearest each pair of a plan ``positions`` ``(T + 1, R, 2)`` may come: the
    contact its :class:`Occupancy` gave the robot planned later against the earlier one
    (``(R, R)``, symmetric). The safety net of a HIL run holds the robots to it."""
    n = positions.shape[1]
    out = np.full((n, n), p.contact)
    for k, i in enumerate(order):
        higher = order[:k]
        if not higher:
            continue
        start = _pair_contact(positions[0, higher], positions[0, i], p)
        parked = _pair_contact(positions[-1, higher], goals[i], p)
        out[i, higher] = out[higher, i] = np.minimum(start, parked)
    return out


class Passes:
    """Planning passes over priority orders, and how a failed robot re-orders them.

    A robot's trajectory depends only on who goes before it and which of the robots after
    it it may ignore (``ignore``: pairs (i, j), i plans as if j were not standing there;
    j, planned later, then keeps out of i's way), so trajectories are cached by that."""

    def __init__(self, view: MapView, pos: NDArray, goals: NDArray) -> None:
        self.view, self.pos, self.goals = view, pos, goals
        self.ignore: set[tuple[int, int]] = set()
        self.cache: dict[tuple, NDArray | None] = {}

    def state(self, order: list[int]) -> tuple:
        return (tuple(order), frozenset(self.ignore))

    def _key(self, order: list[int], k: int) -> tuple:
        i = order[k]
        return (tuple(order[: k + 1]), frozenset(j for a, j in self.ignore if a == i))

    def plan(self, order: list[int]) -> tuple[dict[int, NDArray] | None, int]:
        """One pass: trajectories by robot, or (None, the robot whose search failed)."""
        trajs: dict[int, NDArray] = {}
        for k, i in enumerate(order):
            key = self._key(order, k)
            if key not in self.cache:
                later = [j for j in order[k + 1 :] if (i, j) not in self.ignore]
                self.cache[key] = self._search(i, [trajs[j] for j in order[:k]], later)
            if self.cache[key] is None:
                return None, i
            trajs[i] = self.cache[key]
        return trajs, -1

    def _search(self, i: int, higher: list[NDArray], standing: list[int]) -> NDArray | None:
        occ = Occupancy(_stack(higher), self.pos[standing], self.view.p, self.pos[i], self.goals[i])
        return search(self.view, occ, self.pos[i], self.goals[i])

    def _higher(self, order: list[int], i: int) -> list[NDArray] | None:
        k = order.index(i)
        out = [self.cache.get(self._key(order, m)) for m in range(k)]
        return None if any(h is None for h in out) else out

    def repair(self, order: list[int], i: int, tried: set) -> list[int] | None:
        """The next order to try after robot ``i`` failed (or went too long), or None."""
        higher = self._higher(order, i)
        later = order[order.index(i) + 1 :]
        contact = self.view.p.contact
        free = self._search(i, higher, []) if higher is not None else None
        if free is not None and len(free) >= 2:
            a, b = free[:-1], free[1:]
            blockers = [
                j for j in later if point_segment_distance(self.pos[j][None], a, b).min() <= contact
            ]
            if blockers:
                rest = [j for j in order if j not in blockers]
                k = rest.index(i)
                new = rest[:k] + blockers + rest[k:]
                if self.state(new) not in tried:
                    return new
                self.ignore |= {(i, j) for j in blockers}
                return order if self.state(order) not in tried else None
        # Blocked by robots before it (one parked on its way): go before them.
        _, path = self.view.world.graph.shortest_path(self.pos[i], self.goals[i])
        k = order.index(i)
        parked = []
        if len(path) >= 2:
            a, b = path[:-1], path[1:]
            parked = [
                j
                for j in order[:k]
                if point_segment_distance(self.goals[j][None], a, b).min() <= contact
                or point_segment_distance(self.pos[j][None], a, b).min() <= contact
            ]
        first = order.index(parked[0]) if parked else 0
        new = order[:first] + [i] + [j for j in order[first:] if j != i]
        self.ignore |= {(i, j) for j in parked}
        if self.state(new) in tried:
            new = [i] + [j for j in order if j != i]
            self.ignore |= {(i, j) for j in order if j != i}
        return new if self.state(new) not in tried else None


def _stack(trajs: list[NDArray]) -> NDArray:
    """Trajectories as ``(T + 1, H, 2)``, each parked on its last position after its end."""
    if not trajs:
        return np.zeros((1, 0, 2))
    t = max(len(tr) for tr in trajs)
    out = np.empty((t, len(trajs), 2))
    for c, tr in enumerate(trajs):
        out[: len(tr), c] = tr
        out[len(tr) :, c] = tr[-1]
    return out


class SpaceTimeCoordination(PlannerState):
    """The ``spacetime`` coordination of :class:`planner.step_planner.StepPlanner`: plays
    a :class:`SpaceTimePlan` back one step per ``plan_step`` (see the module doc). Mixed
    into the step planner; reads and changes its state."""

    def _init_spacetime(self) -> None:
        self.spacetime_plan: SpaceTimePlan | None = None
        self._plan_from = 0  # the step the plan starts at
        self.spacetime_plans = 0  # plans made (1 in a pure-geometry run)
        self.spacetime_failed = False  # no complete plan: the reserve layer took over
        self._last_order: list[int] | None = None  # the order of the last complete plan
        self._failed_in_row = 0  # steps in a row without a complete plan

    def spacetime_params(self) -> SpaceTimeParams:
        c = self.cfg
        return SpaceTimeParams(
            radius=c.radius,
            step=c.step,
            contact_margin=c.fitness.contact_margin,
            goal_tol=c.eps,
            wait_cost=c.spacetime_wait,
            horizon=c.max_steps,
            jit=c.jit,
        )

    def _spacetime_current(self) -> SpaceTimePlan | None:
        """The plan, made again when a robot is off its planned position, or when the plan
        is played out and a robot is not at its goal (a HIL run: its last planned position
        within ε of the goal, the robot's measured one just outside)."""
        plan = self.spacetime_plan
        if plan is not None:
            t = self.step_index - self._plan_from
            off = norm2(plan.at(t) - self.pos).max()
            played_out = t >= len(plan.positions) - 1 and not self.arrived().all()
            if off <= SPACETIME_TOLERANCE * self.cfg.radius and not played_out:
                return plan
        view = MapView(self.world, self.spacetime_params())
        order = plan.order if plan is not None else self._last_order
        self.spacetime_plan = plan_with_retry(view, self.pos.copy(), self.goals.copy(), order)
        self._plan_from = self.step_index
        self.spacetime_plans += 1
        if self.spacetime_plan is not None:
            self._last_order = self.spacetime_plan.order
        return self.spacetime_plan

    def _plan_spacetime(self) -> NDArray[np.float64]:
        """One step of the ``spacetime`` coordination: the plan's next positions."""
        plan = self._spacetime_current()
        if plan is None:
            # No first plan: reserve plans the run. A later plan that fails (a HIL run
            # off its plan: a safety stop) lets reserve plan this step and tries again
            # from where the robots are then, up to REPLAN_TRIES steps in a row.
            self._failed_in_row += 1
            if self._last_order is None or self._failed_in_row > REPLAN_TRIES:
                self.spacetime_failed = True
            self._update_modes()
            return self._plan_reserved()
        self._failed_in_row = 0
        moves = plan.at(self.step_index - self._plan_from + 1).copy()
        # A safety net (a plan is collision-free by construction, so in pure geometry
        # this never acts): whoever still conflicts waits, and the plan is made again.
        for _ in range(self.n + 1):
            pairs = self._conflicts(moves, relax=True, limit=plan.contact)
            if not pairs:
                break
            for i, j in pairs:
                for k in (i, j):
                    moves[k] = self.pos[k]
            self.spacetime_plan = None
        for i, rb in enumerate(self.robots):
            mv = moves[i] - self.pos[i]
            rb.last_move = mv if norm2(mv) > 0 else np.zeros(2)
            rb.d_cache = None
        self.step_index += 1
        return moves
