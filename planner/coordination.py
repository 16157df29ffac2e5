"""The ``reserve`` coordination of the step planner: fixed priorities, robots planned in
priority order, and space-time reservations along the shortest paths.

The default rules (``rules``) optimise every robot in one batch against teammates predicted
to repeat their last move, repair the conflicts pairwise and resolve stand-offs once a
robot has stalled (yield, sub-goals; :mod:`planner.deadlock`). ``reserve`` resolves
robots *before* they meet:

* **Fixed priorities.** Robots are ranked once, by their exact shortest distance at the
  start, longest first (the robot that sets the run's length is never delayed; or
  shortest first, ``reserve_order``). A robot
  that has reached its goal ranks below every robot still travelling, for the rest of
  the run.
* **Planned in order.** Each robot's move is optimised (by whichever algorithm) against
  the moves already chosen this step by higher-ranked robots and the current positions
  of lower-ranked ones, all as hard swept-disc constraints. Robots farther apart than two
  steps share a layer and one optimiser batch, so a step costs a few batches, not one per
  robot. No conflict is left to repair.
* **Reservations.** A travelling robot reserves its exact shortest path for the next
  ``reserve_horizon`` steps (points every half step, from one step ahead). A lower-ranked
  robot may not move into a higher-ranked robot's reservation (hard constraint, static
  discs), and one already standing in it *clears*: it heads for the nearest free spot
  off every higher-ranked reservation, preferring spots on its own way to its goal, and
  resumes as soon as it is out. Crossing robots so wait at the edge of the reserved
  corridor instead of dodging, and head-on pairs step aside by about a body width before
  they meet instead of stalling.

The progress watch of :mod:`planner.deadlock` stays on as a safety net (a robot that
still stalls yields, by the fixed ranks). Mixed into
:class:`planner.step_planner.StepPlanner`; reads and changes its state.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from planner.geometry import norm2, point_segment_distance
from planner.state import PlannerState

if TYPE_CHECKING:
    from planner.visibility import CostToGo

CLEAR_RINGS = np.arange(1, 13) * 0.5  # clear-spot candidates, in body radii from the robot
CLEAR_ANGLES = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
HAND_OVER_WINDOW = 30  # steps without team progress before the rules take over
PASS_PATIENCE = 8  # steps a robot may take to pass a parked one before that one clears


class Reservations(PlannerState):
    """Ranks, planning layers, reservations and clear spots (see the module doc)."""

    def _init_reservations(self) -> None:
        self._rank: NDArray | None = None
        self.done = np.zeros(self.n, dtype=bool)  # reached its goal at least once
        self.clear: list[NDArray | None] = [None] * self.n  # clear spot, or None
        # (point, parked robot) a travelling robot passes by instead of moving it
        self.passing: list[tuple[NDArray, int, int] | None] = [None] * self.n  # + since
        self._no_pass: set[tuple[int, int]] = set()  # passing that timed out: i clears
        self.handed_over = False  # reserve stalled: the rules plan the rest of the run
        self._left: list[float] = []  # total remaining distance after each step

    # ----------------------------------------------------------------- ranks
    def _ranks(self) -> NDArray:
        """Effective rank of each robot (0 = highest): fixed, done robots last."""
        if self._rank is None:
            d = np.array([self.world.cost_to_go(g).query(p[None])[0] for p, g in self._pairs()])
            d = np.where(np.isfinite(d), d, norm2(self.pos - self.goals))
            key = -d if self.cfg.reserve_order == "longest" else d
            order = np.lexsort((np.arange(self.n), key))
            self._rank = np.empty(self.n, dtype=int)
            self._rank[order] = np.arange(self.n)
        return self._rank + self.n * self.done

    def _pairs(self) -> list[tuple[NDArray, NDArray]]:
        return [(self.pos[i], self.goals[i]) for i in range(self.n)]

    def reserve_priority(self) -> NDArray:
        """Priorities for the repair and the deadlock rules: higher goes first."""
        return (2 * self.n - self._ranks()).astype(float)

    # ----------------------------------------------------------------- reservations
    def _path_ahead(self, i: int, factor: int = 1) -> NDArray:
        """Points of robot i's shortest path to its goal, every half step from one step
        ahead to ``factor`` × ``reserve_horizon`` steps ahead (fewer near the goal)."""
        ctg: CostToGo = self.world.cost_to_go(self.goals[i])
        p = self.pos[i]
        _, parent = ctg.query_with_parent(p[None])
        verts = [p]
        k = int(parent[0])
        goal_idx = len(ctg.points) - 1
        reach = factor * self.cfg.reserve_horizon * self.cfg.step
        length = 0.0
        while k >= 0 and length < reach:
            q = ctg.points[k]
            length += float(norm2(q - verts[-1]))
            verts.append(q)
            if k == goal_idx or ctg.pred is None:
                break
            k = int(ctg.pred[k])
        if k < 0 and len(verts) == 1:
            verts.append(self.goals[i])
        return _resample(np.array(verts), self.cfg.step, reach)

    def _reservations(self, arrived: NDArray) -> list[NDArray]:
        """Each robot's reserved points ``(K, 2)`` (empty: clearing, arrived or done)."""
        out = []
        for i in range(self.n):
            if arrived[i] or self.done[i] or self.clear[i] is not None:
                out.append(np.zeros((0, 2)))
            else:
                out.append(self._path_ahead(i))
        return out

    def _contact(self) -> float:
        return 2.0 * self.cfg.radius * (1.0 + self.cfg.fitness.contact_margin)

    def _reserved_against(self, i: int, res: list[NDArray], rank: NDArray) -> NDArray:
        """The reserved points of robots ranked above i, ``(K, 2)``."""
        pts = [res[j] for j in range(self.n) if rank[j] < rank[i] and len(res[j])]
        return np.concatenate(pts) if pts else np.zeros((0, 2))

    def _update_clear(self, res: list[NDArray], rank: NDArray) -> None:
        """Robots standing in a higher-ranked reservation get (or keep) a clear spot;
        a parked robot is passed by instead, where there is room."""
        contact = self._contact()
        self._release_passing(res)
        for i in range(self.n):
            pts = self._reserved_against(i, res, rank)
            inside = len(pts) and norm2(pts - self.pos[i]).min() <= contact
            if inside and self.done[i] and self._passed_by(i, res, rank):
                inside = False
            if not inside:
                if self.clear[i] is not None:
                    self.clear[i] = None
                    self.robots[i].history.clear()
                    self.robots[i].d_cache = None
                continue
            spot = self.clear[i]
            if spot is not None and norm2(pts - spot).min() > contact:
                continue  # still a good spot
            # The spot is off the owners' paths for three horizons: a reservation slides
            # ahead of its robot, and a spot just off its front would not stay clear.
            owners = [
                j
                for j in range(self.n)
                if rank[j] < rank[i]
                and len(res[j])
                and norm2(res[j] - self.pos[i]).min() <= contact
            ]
            far = [self._path_ahead(j, 3) for j in owners]
            self.clear[i] = self._clear_spot(i, np.concatenate([pts, *far]))
            self.robots[i].history.clear()
            self.robots[i].d_cache = None

    def _release_passing(self, res: list[NDArray]) -> None:
        contact = self._contact()
        for j, p in enumerate(self.passing):
            if p is None:
                continue
            point, i, since = p
            near = norm2(self.pos[j] - point) <= 0.5 * self.cfg.step
            gone = not len(res[j]) or norm2(res[j] - self.pos[i]).min() > contact
            late = self.step_index - since > PASS_PATIENCE
            if late:
                self._no_pass.add((j, i))
            if near or gone or late or not self.done[i]:
                self.passing[j] = None
                self.robots[j].history.clear()
                self.robots[j].d_cache = None

    def _passed_by(self, i: int, res: list[NDArray], rank: NDArray) -> bool:
        """Every higher-ranked robot whose reservation holds parked robot i passes it
        by (a pass point beside it, set here where missing); False if one cannot."""
        contact = self._contact()
        owners = [
            j
            for j in range(self.n)
            if rank[j] < rank[i] and len(res[j]) and norm2(res[j] - self.pos[i]).min() <= contact
        ]
        for j in owners:
            if self.passing[j] is not None and self.passing[j][1] == i:
                continue
            if self.passing[j] is not None or (j, i) in self._no_pass:
                return False
            point = self._pass_point(j, i, res[j])
            if point is None:
                return False
            self.passing[j] = (point, i, self.step_index)
            self.robots[j].history.clear()
            self.robots[j].d_cache = None
        return True

    def _pass_point(self, j: int, i: int, reserved: NDArray) -> NDArray | None:
        """A point beside parked robot i, off j's way by a body width and a bit."""
        r, p, b = self.cfg.radius, self.pos[j], self.pos[i]
        u = reserved[-1] - p
        u = u / max(float(norm2(u)), 1e-9)
        side = np.array([-u[1], u[0]])
        off = self._contact() + 0.3 * r
        cand = np.array([b + s * off * side + f * r * u for s in (-1, 1) for f in (-1, 0, 1)])
        ok = self.world.graph.in_free(cand)
        others = np.delete(np.arange(self.n), j)
        ok &= norm2(cand[:, None, :] - self.pos[others][None]).min(axis=1) > self._contact()
        if not ok.any():
            return None
        cand = cand[ok]
        ok = self.world.graph.visible(p[None], cand)[0]
        if not ok.any():
            return None
        cand = cand[ok]
        to_goal = self.world.cost_to_go(self.goals[j]).query(cand)
        cost = norm2(cand - p) + np.where(np.isfinite(to_goal), to_goal, np.inf)
        k = int(np.argmin(cost))
        return cand[k].copy() if np.isfinite(cost[k]) else None

    def _clear_spot(self, i: int, reserved: NDArray) -> NDArray | None:
        """The free spot off ``reserved`` that costs robot i least on its way to its goal."""
        r, p = self.cfg.radius, self.pos[i]
        rings = CLEAR_RINGS * r
        cand = p + np.stack(
            [
                np.outer(rings, np.cos(CLEAR_ANGLES)).ravel(),
                np.outer(rings, np.sin(CLEAR_ANGLES)).ravel(),
            ],
            axis=1,
        )
        graph = self.world.graph
        contact = self._contact()
        ok = graph.in_free(cand)
        ok &= norm2(cand[:, None, :] - reserved[None]).min(axis=1) > contact + 0.25 * r
        others = np.delete(np.arange(self.n), i)
        if len(others):
            ok &= norm2(cand[:, None, :] - self.pos[others][None]).min(axis=1) > contact
        if not ok.any():
            return None
        cand = cand[ok]
        ok = graph.visible(p[None], cand)[0]
        ahead = reserved[norm2(reserved - p) > contact]  # those it does not touch yet
        if len(ahead):  # the way there stays off them too
            gap = point_segment_distance(ahead[None], p[None, None], cand[:, None, :])
            ok &= gap.min(axis=1) > contact
        if not ok.any():
            return None
        cand = cand[ok]
        to_goal = self.world.cost_to_go(self.goals[i]).query(cand)
        cost = norm2(cand - p) + np.where(np.isfinite(to_goal), to_goal, np.inf)
        k = int(np.argmin(cost))
        return cand[k].copy() if np.isfinite(cost[k]) else None

    def _watch_stall(self) -> None:
        """Hand over to the rules when the team as a whole stops getting closer: the
        total remaining distance fell by less than a step over ``HAND_OVER_WINDOW``."""
        left = float(sum(self._distance(i)[0] for i in range(self.n) if self.clear[i] is None))
        self._left.append(left)
        w = HAND_OVER_WINDOW
        if len(self._left) > w and self._left[-1 - w] - left < self.cfg.step:
            self.handed_over = True
            self.clear = [None] * self.n
            self.passing = [None] * self.n
            for rb in self.robots:
                rb.history.clear()
                rb.d_cache = None

    # ----------------------------------------------------------------- layers
    def _layers(self, idx: NDArray, rank: NDArray) -> list[NDArray]:
        """``idx`` in rank order, grouped so a robot comes after every higher-ranked one
        it could touch this step (both moving a step)."""
        order = idx[np.argsort(rank[idx], kind="stable")]
        reach = 2.0 * self.cfg.step + self._contact()
        layer = {}
        for k, i in enumerate(order):
            near = [layer[j] for j in order[:k] if norm2(self.pos[i] - self.pos[j]) <= reach]
            layer[i] = 1 + max(near, default=-1)
        count = 1 + max(layer.values(), default=-1)
        return [np.array([i for i in order if layer[i] == m]) for m in range(count)]

    def _static_rows(self, idx: NDArray, res: list[NDArray], rank: NDArray) -> NDArray:
        """Reservation rows for the step problem of robots ``idx``: ``(B, K, 2, 2)``
        static discs (start = end), those a robot already touches or cannot reach this
        step left out (far)."""
        from planner.geometry import FAR

        contact = self._contact()
        rows = []
        for i in idx:
            pts = self._reserved_against(i, res, rank)
            if len(pts):  # those it can reach this step and does not touch yet
                d = norm2(pts - self.pos[i])
                pts = pts[(d > contact) & (d <= self.cfg.step + contact + 1.0)]
            rows.append(pts)
        width = max((len(p) for p in rows), default=0)
        out = np.full((len(idx), width, 2, 2), FAR)
        for b, pts in enumerate(rows):
            out[b, : len(pts), 0] = pts
            out[b, : len(pts), 1] = pts
        return out


def _resample(path: NDArray, step: float, reach: float) -> NDArray:
    """Points every half ``step`` along ``path`` from ``step`` to ``reach`` (or its end)."""
    seg = np.diff(path, axis=0)
    lens = norm2(seg)
    cum = np.concatenate([[0.0], np.cumsum(lens)])
    total = float(cum[-1])
    if total <= 0:
        return np.zeros((0, 2))
    s = np.arange(step, min(reach, total) + 1e-9, 0.5 * step)
    if total < reach and (len(s) == 0 or s[-1] < total - 1e-9):
        s = np.append(s, total)  # the goal itself, when it is within the horizon
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    f = np.where(lens[k] > 0, (s - cum[k]) / np.where(lens[k] > 0, lens[k], 1.0), 0.0)
    return path[k] + f[:, None] * seg[k]
