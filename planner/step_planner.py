"""Step-wise centralised multi-robot planning (the paper's Section 6), with deadlock
detection and resolution.

Every step, each robot that has not arrived gets its next position from the swarm
optimiser on the fitness of :mod:`planner.fitness`; all robots are optimised together as
one batch (one loop of T iterations for the whole team). Then all robots move at once.

Within a step, teammates are predicted to repeat their last move (Eq. 35's prediction).
After the batch, the chosen moves are checked pairwise for contact of the *swept* discs
(both robots moving in straight lines over the same interval). The lower-priority robot of
each conflicting pair is re-planned against the others' chosen moves (hard constraints);
what still conflicts after that waits in place. Waiting is always safe, so no step ever
produces a collision. Priority: the robot with the longer remaining path goes first; a
yielding robot ranks just below the one it yields to.

Deadlocks are detected from progress, not from the step limit: a robot whose distance to
its current target has dropped by less than ``stuck_progress`` steps over the last
``stuck_window`` steps is stuck, and then

* if a teammate is close in front of it (two robots blocking each other, or a robot parked
  on its goal in the way), the one with lower priority *yields*: it gets a temporary goal,
  the nearest free point (by exact shortest path) off the other robot's shortest path,
  and holds it until the other has passed (or a timeout);
* if it is within one step of its goal and no teammate is in the way, it is held back by
  the repulsion of an obstacle next to the goal: it takes the step onto the goal as soon
  as that move is feasible (``final``);
* otherwise it is trapped by obstacles (the ``paper`` variant's greedy goal term in a
  concave pocket): it follows *sub-goals*, the successive waypoints of its exact
  shortest path, until the goal is in plain sight.

Both resolutions are recorded as events, so a run reports how often each happened.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from khsim.body import BODY_RADIUS_MM
from planner.fitness import FitnessParams, StepFitness, StepProblem
from planner.geometry import FAR, norm2, point_segment_distance, polygon_edges, swept_distance
from planner.optimizers import Params, minimise_batch, params_for
from planner.visibility import CostToGo, LocalCostToGo, VisibilityGraph

VARIANTS = ("paper", "geodesic")
REDUCE_ABOVE = 1000  # estimated graph nodes above which the bitangent graph is used


@dataclass(frozen=True)
class PlannerConfig:
    """How to plan. Lengths are in the scenario's units (mm)."""

    algorithm: str = "ipso-igsa"
    variant: str = "geodesic"
    radius: float = BODY_RADIUS_MM  # robot radius (Khepera II)
    step: float = 2.0 * BODY_RADIUS_MM  # step length v: one body diameter per step
    goal_tol: float | None = None  # ε; default 2 % of a step
    max_steps: int = 300
    optimizer: Params | None = None  # default: params_for(algorithm)
    fitness: FitnessParams = field(default_factory=FitnessParams)
    plan_quad_segs: int = 3  # vertices per quarter circle of the cost-to-go graph
    stuck_window: int = 4
    stuck_progress: float = 0.5  # steps of progress expected per window
    resolve_deadlocks: bool = True
    jit: bool = True  # compiled fitness and update (planner.kernels); False: numpy reference

    @property
    def eps(self) -> float:
        return self.goal_tol if self.goal_tol is not None else 0.02 * self.step


@dataclass
class Event:
    step: int
    robot: int
    kind: str  # "yield", "release", "subgoal", "subgoal-done"
    other: int = -1


@dataclass
class _Robot:
    goal: NDArray
    mode: str = "normal"  # "normal", "subgoal", "yield", "final"
    target: NDArray | None = None  # yield point
    yield_to: int = -1
    yield_steps: int = 0
    yield_min_dist: float = np.inf
    history: list[float] = field(default_factory=list)
    last_move: NDArray = field(default_factory=lambda: np.zeros(2))
    d_cache: tuple[NDArray, float, NDArray] | None = None  # (pos, D, first waypoint)
    d_next: tuple[NDArray, float, NDArray] | None = None  # D at the planned move


class PlanningWorld:
    """The static map as the planner sees it: obstacle edges, the cost-to-go graph."""

    def __init__(self, scenario, radius: float, quad_segs: int = 3):
        self.width = float(scenario.width)
        self.height = float(scenario.height)
        self.polygons = [np.asarray(o.polygon, dtype=float) for o in scenario.obstacles]
        self.edges = polygon_edges(self.polygons)
        self.radius = radius
        # The inscribed offset: every position the robot may legally take is in its free
        # space, so D is defined wherever the robot can be; its shortest paths may cut a
        # rounded corner by at most r·(1 − cos(π/4q)) (1.7 mm for a Khepera at q = 3),
        # which the exact feasibility test of every move then keeps the robot out of.
        # Big maps (many polygons) use the reduced, bitangent-only graph: the same exact D
        # at every query point, at a fraction of the O(M² E) build cost.
        reduced = sum(len(p) for p in self.polygons) * (4 * quad_segs + 1) > REDUCE_ABOVE
        self.graph = VisibilityGraph.build(
            self.width, self.height, self.polygons, radius, quad_segs, False, reduced
        )
        self._ctg: dict[tuple[float, float], CostToGo] = {}

    def cost_to_go(self, goal: ArrayLike) -> CostToGo:
        g = np.asarray(goal, dtype=float).reshape(2)
        key = (float(g[0]), float(g[1]))
        if key not in self._ctg:
            self._ctg[key] = self.graph.cost_to_go(g)
        return self._ctg[key]


class StepPlanner:
    """Plans all robots of a scenario step by step. See the module docstring.

    ``plan_step(positions)`` answers "next waypoint for each robot" from the given current
    positions (an executive can call it with measured poses); ``run()`` plans a whole
    pure-geometry run, assuming every planned move is executed exactly.
    """

    def __init__(
        self,
        scenario,
        config: PlannerConfig | None = None,
        rng: np.random.Generator | int = 0,
        world: PlanningWorld | None = None,
    ) -> None:
        self.cfg = config or PlannerConfig()
        if self.cfg.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, not {self.cfg.variant!r}")
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self.opt = self.cfg.optimizer or params_for(self.cfg.algorithm)
        self.world = world or PlanningWorld(scenario, self.cfg.radius, self.cfg.plan_quad_segs)
        robots = [r for r in scenario.robots if r.goal is not None]
        if not robots:
            raise ValueError("the scenario has no robot with a goal")
        self.starts = np.array([r.start[:2] for r in robots], dtype=float)
        self.goals = np.array([r.goal for r in robots], dtype=float)
        self.n = len(robots)
        self.pos = self.starts.copy()
        self.robots = [_Robot(goal=g) for g in self.goals]
        self.step_index = 0
        self.events: list[Event] = []
        self.last_violation = np.zeros(self.n)
        # Fitness of each robot's chosen candidate in the last plan_step (NaN: not planned,
        # i.e. arrived); penalised (>= FitnessParams.penalty) where the best was infeasible.
        self.last_best_fitness = np.full(self.n, np.nan)
        self._subgoal_memo: dict[tuple[bytes, bytes], NDArray] = {}

    # ----------------------------------------------------------------- public API
    def arrived(self, positions: ArrayLike | None = None) -> NDArray[np.bool_]:
        pos = self.pos if positions is None else np.asarray(positions, dtype=float)
        return norm2(pos - self.goals) <= self.cfg.eps

    def set_goal(self, i: int, goal: ArrayLike) -> None:
        """Robot ``i`` heads for ``goal`` from the next step on (its yield or sub-goal
        mode ends; a teammate yielding to it goes on yielding)."""
        self.goals[i] = np.asarray(goal, dtype=float).reshape(2)
        self.robots[i] = _Robot(goal=self.goals[i], last_move=self.robots[i].last_move)

    def plan_step(self, positions: ArrayLike | None = None) -> NDArray[np.float64]:
        """Next position ``(R, 2)`` for every robot (its current one if it waits/arrived)."""
        if positions is not None:
            pos = np.asarray(positions, dtype=float).reshape(self.n, 2)
            moved = pos - self.pos
            for i, rb in enumerate(self.robots):
                if np.any(moved[i] != 0):
                    rb.last_move = moved[i] if norm2(moved[i]) > 0 else rb.last_move
            self.pos = pos.copy()
        pos = self.pos
        self.last_best_fitness = np.full(self.n, np.nan)
        self._update_modes()
        active = self._active()
        moves = pos.copy()
        if active.any():
            idx = np.flatnonzero(active)
            planned = pos + np.array([rb.last_move for rb in self.robots])
            planned[~active] = pos[~active]
            moves[idx] = self._optimise(idx, planned)
            moves = self._repair(moves, active)
        self._after_step(moves, active)
        self.step_index += 1
        return moves

    def run(self, max_steps: int | None = None) -> PlanResult:
        """Plan until every robot is within ε of its goal or ``max_steps``."""
        limit = max_steps or self.cfg.max_steps
        traj = [self.pos.copy()]
        arrival = np.where(self.arrived(), 0, -1)
        while self.step_index < limit and not self.arrived().all():
            nxt = self.plan_step()
            traj.append(nxt.copy())
            done = self.arrived(nxt) & (arrival < 0)
            arrival[done] = self.step_index
            arrival[~self.arrived(nxt)] = -1  # a robot that left its goal to yield
            self.pos = nxt
        return PlanResult(
            trajectories=np.array(traj),
            arrival_step=arrival,
            goals=self.goals.copy(),
            events=list(self.events),
            radius=self.cfg.radius,
            step=self.cfg.step,
        )

    # ----------------------------------------------------------------- internals
    def _active(self) -> NDArray[np.bool_]:
        arrived = self.arrived()
        yielding = np.array([rb.mode == "yield" for rb in self.robots])
        return ~arrived | yielding

    def _target(self, i: int) -> NDArray:
        rb = self.robots[i]
        return rb.target if rb.mode == "yield" and rb.target is not None else rb.goal

    def _ctg(self, i: int) -> CostToGo:
        return self.world.cost_to_go(self._target(i))

    def _distance(self, i: int) -> tuple[float, NDArray]:
        """Exact remaining distance from robot i to its target and its first waypoint."""
        rb, p = self.robots[i], self.pos[i]
        if rb.d_cache is not None and np.array_equal(rb.d_cache[0], p):
            return rb.d_cache[1], rb.d_cache[2]
        ctg = self._ctg(i)
        d, parent = ctg.query_with_parent(p[None])
        wp = ctg.points[parent[0]] if parent[0] >= 0 else self._target(i)
        d0 = float(d[0]) if np.isfinite(d[0]) else float(norm2(p - self._target(i)))
        rb.d_cache = (p.copy(), d0, wp)
        return d0, wp

    def _subgoal(self, i: int) -> NDArray:
        """Pure pursuit along the exact shortest path: its farthest vertex in plain sight.

        Memoised on the exact position and goal (mode update and step problem ask twice)."""
        key = (self.pos[i].tobytes(), self.robots[i].goal.tobytes())
        if key not in self._subgoal_memo:
            if len(self._subgoal_memo) > 64:
                self._subgoal_memo.clear()
            self._subgoal_memo[key] = self._compute_subgoal(i)
        return self._subgoal_memo[key]

    def _compute_subgoal(self, i: int) -> NDArray:
        graph = self.world.graph
        _, path = graph.shortest_path(self.pos[i], self.robots[i].goal)
        if len(path) < 2:
            return self.robots[i].goal
        seen = graph.visible(self.pos[i][None], path[1:])[0]
        k = int(np.flatnonzero(seen).max()) + 1 if seen.any() else 1
        if k < len(path) - 1 and norm2(path[k] - self.pos[i]) < self.cfg.step:
            k += 1  # at a corner: aim past it, the feasibility test slides the robot round
        return path[k]

    def _remaining(self, i: int) -> float:
        """Remaining distance for priorities and progress: exact, except in the paper
        variant's plain mode, which knows only the straight line."""
        rb = self.robots[i]
        if self.cfg.variant == "paper" and rb.mode == "normal":
            return float(norm2(self.pos[i] - rb.goal))
        return self._distance(i)[0]

    def _priority(self) -> NDArray:
        prio = np.array([self._remaining(i) for i in range(self.n)])
        for i, rb in enumerate(self.robots):
            if rb.mode == "yield" and rb.yield_to >= 0:
                prio[i] = prio[rb.yield_to] - 1e-6 * (1 + abs(prio[rb.yield_to]))
        return prio

    def _problem(self, idx: NDArray, others: NDArray) -> StepProblem:
        """The step problem of robots ``idx``; ``others`` (R, 2, 2) are everyone's moves."""
        cfg, pos = self.cfg, self.pos
        centres = pos[idx]
        b = len(idx)
        step = np.full(b, cfg.step)
        reach = step + cfg.radius * (1.0 + cfg.fitness.contact_margin) + cfg.fitness.eta0 * step
        edges = StepProblem.local_edges(self.world.edges, centres, reach)
        team = np.repeat(others[None], b, axis=0)
        team[np.arange(b), idx] = FAR  # not one's own teammate
        goals, aims, geo_rows = [], [], []
        for i in idx:
            rb = self.robots[i]
            if rb.mode == "subgoal":
                wp = self._subgoal(i)
                goals.append(wp)
                aims.append(wp)
                geo_rows.append(False)
            elif cfg.variant == "geodesic" or rb.mode == "yield":
                goals.append(self._target(i))
                aims.append(self._target(i))
                geo_rows.append(True)
            else:
                goals.append(rb.goal)
                aims.append(rb.goal)
                geo_rows.append(False)
        use_geo = np.array(geo_rows)
        local = None
        if use_geo.any():
            ctgs = [self._ctg(i) for i in idx]
            dc = np.array([self._distance(i)[0] for i in idx])
            local = LocalCostToGo.build(ctgs, centres, dc, step)
        return StepProblem(
            centres=centres,
            goals=np.array(goals),
            aims=np.array(aims),
            step=step,
            radius=cfg.radius,
            width=self.world.width,
            height=self.world.height,
            edges=edges,
            teammates=team,
            geodesic=local,
            use_geodesic=use_geo,
        )

    def _optimise(self, idx: NDArray, planned: NDArray) -> NDArray:
        """Best moves of robots ``idx`` given everyone's moves ``planned`` this step
        (contact with any of them is infeasible; a move still infeasible becomes a wait)."""
        pos = self.pos
        others = np.stack([pos, planned], axis=1)  # (R, 2, 2)
        pb = self._problem(idx, others)
        fit = StepFitness(pb, self.cfg.fitness, jit=self.cfg.jit)
        v = pb.step[:, None]
        lo, hi = pb.centres - v, pb.centres + v
        seeds = pb.centres[:, None, :]  # "wait" is always a candidate
        res = minimise_batch(fit, lo, hi, self.rng, self.opt, x0=seeds, jit=self.cfg.jit)
        best = res.best_x[:, None, :]
        final = np.array([self.robots[i].mode == "final" for i in idx])
        if final.any():  # try the step onto the goal itself
            onto = np.where(final[:, None, None], self.goals[idx][:, None, :], best)
            _, viol = fit.evaluate(onto)
            best = np.where((final & (viol[:, 0] <= 0))[:, None, None], onto, best)
        moves = fit.moves(best)[:, 0]
        best_f, viol = fit.evaluate(best)
        self.last_violation[idx] = viol[:, 0]
        self.last_best_fitness[idx] = best_f[:, 0]
        # A move that is still infeasible (boxed in) becomes a wait.
        moves[viol[:, 0] > 0] = pb.centres[viol[:, 0] > 0]
        if pb.geodesic is not None:
            d, wp = pb.geodesic.query_waypoint(moves[:, None, :])
            for k, i in enumerate(idx):
                if pb.use_geodesic[k] and np.isfinite(d[k, 0]):
                    self.robots[i].d_next = (moves[k].copy(), float(d[k, 0]), wp[k, 0].copy())
        return moves

    def _conflicts(self, moves: NDArray) -> list[tuple[int, int]]:
        pos = self.pos
        i, j = np.triu_indices(self.n, k=1)
        gap = swept_distance(pos[i], moves[i], pos[j], moves[j])
        contact = 2.0 * self.cfg.radius * (1.0 + self.cfg.fitness.contact_margin)
        bad = gap <= contact
        return list(zip(i[bad].tolist(), j[bad].tolist(), strict=True))

    def _repair(self, moves: NDArray, active: NDArray) -> NDArray:
        prio = self._priority()
        for _ in range(2):
            pairs = self._conflicts(moves)
            if not pairs:
                return moves
            losers = sorted({j if prio[i] >= prio[j] else i for i, j in pairs})
            losers = [k for k in losers if active[k]]
            if not losers:
                break
            idx = np.array(losers)
            moves[idx] = self._optimise(idx, moves)
        # Whatever still conflicts waits; waiting is always collision-free.
        for _ in range(self.n + 1):
            pairs = self._conflicts(moves)
            if not pairs:
                break
            for i, j in pairs:
                moving = [k for k in (i, j) if np.any(moves[k] != self.pos[k])]
                if not moving:
                    continue
                k = min(moving, key=lambda m: prio[m])
                moves[k] = self.pos[k]
        return moves

    def _after_step(self, moves: NDArray, active: NDArray) -> None:
        for i, rb in enumerate(self.robots):
            mv = moves[i] - self.pos[i]
            if norm2(mv) > 0:
                rb.last_move = mv
            else:
                rb.last_move = np.zeros(2)
            nxt = rb.d_next
            if nxt is not None and np.array_equal(nxt[0], moves[i]):
                rb.d_cache = nxt
            rb.d_next = None
        if not self.cfg.resolve_deadlocks:
            return
        old = self.pos
        self.pos = moves  # progress is measured at the new positions
        try:
            self._detect(active)
        finally:
            self.pos = old

    def _detect(self, active: NDArray) -> None:
        cfg = self.cfg
        w = cfg.stuck_window
        for i in np.flatnonzero(active):
            rb = self.robots[i]
            rb.history.append(self._remaining(i))
            if len(rb.history) <= w:
                continue
            if rb.history[-1 - w] - rb.history[-1] >= cfg.stuck_progress * cfg.step:
                continue
            self._resolve(i)
            rb.history.clear()

    def _blocker(self, i: int) -> int:
        """The teammate close in front of robot i, or -1."""
        p = self.pos[i]
        _, wp = self._distance(i)
        ahead = wp - p
        near = 2 * self.cfg.radius + 2 * self.cfg.step
        best, best_d = -1, np.inf
        for j in range(self.n):
            if j == i:
                continue
            d = float(norm2(self.pos[j] - p))
            if d < near and d < best_d and float(np.dot(self.pos[j] - p, ahead)) > -0.25 * d:
                best, best_d = j, d
        return best

    def _resolve(self, i: int) -> None:
        rb = self.robots[i]
        if rb.mode == "normal" and norm2(self.pos[i] - rb.goal) <= self.cfg.step:
            # Stalled within a step of the goal (F2 holds back a robot whose goal is a few
            # mm from an obstacle): from now on it takes the step onto the goal when feasible.
            rb.mode = "final"
            self.events.append(Event(self.step_index, i, "final"))
            return
        j = self._blocker(i)
        if j < 0:
            if rb.mode == "normal":
                rb.mode = "subgoal"
                self.events.append(Event(self.step_index, i, "subgoal"))
            return
        rj = self.robots[j]
        patience = 3 * self.cfg.stuck_window
        if rj.mode == "yield" and rj.yield_to == i:
            if rb.mode == "normal" and self.cfg.variant == "paper":
                # j makes way and i still stalls: the greedy goal term holds it against an
                # obstacle (j only happened to be near), so i follows sub-goals.
                rb.mode = "subgoal"
                self.events.append(Event(self.step_index, i, "subgoal"))
                return
            if rj.yield_steps < patience:
                return  # j is already making way
            self._release(j)  # it did not help: swap roles
            self._start_yield(i, j)
            return
        if rb.mode == "yield" and rb.yield_to == j:
            self._start_yield(i, j)  # a fresh spot, away from j's current path
            return
        prio = self._priority()
        arrived_j = bool(self.arrived()[j]) and rj.mode != "yield"
        if arrived_j or prio[i] >= prio[j]:
            self._start_yield(j, i)
        else:
            self._start_yield(i, j)

    def _release(self, i: int) -> None:
        rb = self.robots[i]
        q = rb.yield_to
        rb.mode, rb.target, rb.yield_to = "normal", None, -1
        rb.d_cache, rb.history = None, []
        self.events.append(Event(self.step_index, i, "release", q))

    def _start_yield(self, y: int, q: int) -> None:
        """Robot y makes way for robot q: go to the nearest point off q's shortest path."""
        cfg = self.cfg
        r = cfg.radius
        _, path = self.world.graph.shortest_path(self.pos[q], self._target(q))
        if len(path) == 0:
            path = np.stack([self.pos[q], self._target(q)])
        rings = np.arange(2, 25) * r
        ang = np.linspace(0, 2 * np.pi, 32, endpoint=False)
        cand = self.pos[y] + np.stack(
            [np.outer(rings, np.cos(ang)).ravel(), np.outer(rings, np.sin(ang)).ravel()], 1
        )
        clear_graph = self.world.graph
        ok = clear_graph.in_free(cand)
        # Clear of q's path by a body width and of every other robot and goal.
        d_path = _point_polyline_distance(cand, path)
        ok &= d_path >= 3.0 * r
        others = np.delete(np.arange(self.n), [y])
        if len(others):
            d_rob = norm2(cand[:, None, :] - self.pos[others][None]).min(axis=1)
            d_goal = norm2(cand[:, None, :] - self.goals[others][None]).min(axis=1)
            ok &= (d_rob >= 2.5 * r) & (d_goal >= 2.5 * r)
        if not ok.any():
            return
        cand = cand[ok]
        travel = self.world.graph.cost_to_go(self.pos[y]).query(cand)
        # Prefer spots reached in a straight line clear of every teammate: a spot behind
        # the robot it makes way for cannot be reached (that robot is in the way).
        direct = self.world.graph.visible(self.pos[y][None], cand)[0]
        if len(others):
            gap = point_segment_distance(self.pos[others][None], self.pos[y], cand[:, None, :])
            direct &= gap.min(axis=1) >= 2.0 * r * (1.0 + cfg.fitness.contact_margin)
        if (direct & np.isfinite(travel)).any():
            travel = np.where(direct, travel, np.inf)
        k = int(np.argmin(travel))
        if not np.isfinite(travel[k]):
            return
        rb = self.robots[y]
        again = rb.mode == "yield" and rb.yield_to == q
        rb.mode, rb.target, rb.yield_to = "yield", cand[k].copy(), q
        # A fresh spot for the same teammate keeps the count: the other robot's patience
        # runs out and the roles swap, rather than one robot re-yielding forever.
        rb.yield_steps = rb.yield_steps if again else 0
        rb.yield_min_dist = np.inf
        rb.d_cache, rb.history = None, []
        self.events.append(Event(self.step_index, y, "yield", q))

    def _update_modes(self) -> None:
        r = self.cfg.radius
        for i, rb in enumerate(self.robots):
            if rb.mode == "subgoal":
                if norm2(self._subgoal(i) - rb.goal) < 1e-9:
                    rb.mode = "normal"
                    rb.history = []
                    self.events.append(Event(self.step_index, i, "subgoal-done"))
            elif rb.mode == "yield":
                q = rb.yield_to
                rb.yield_steps += 1
                dq = float(norm2(self.pos[q] - rb.target))
                rb.yield_min_dist = min(rb.yield_min_dist, dq)
                passed = dq > rb.yield_min_dist + 2 * r and dq > 4 * r
                q_done = bool(self.arrived()[q]) and self.robots[q].mode != "yield"
                timeout = rb.yield_steps > 40
                if passed or q_done or timeout:
                    self._release(i)


def _point_polyline_distance(p: NDArray, path: NDArray) -> NDArray:
    if len(path) == 1:
        return norm2(p - path[0])
    a, b = path[:-1], path[1:]
    return point_segment_distance(p[:, None, :], a[None], b[None]).min(axis=1)


@dataclass
class PlanResult:
    """A pure-geometry run: ``trajectories`` (S + 1, R, 2) including the starts."""

    trajectories: NDArray
    arrival_step: NDArray  # (R,) step at which each robot arrived, -1 if never
    goals: NDArray
    events: list[Event]
    radius: float
    step: float

    @property
    def steps(self) -> int:
        return len(self.trajectories) - 1

    @property
    def success(self) -> bool:
        return bool(np.all(self.arrival_step >= 0))
