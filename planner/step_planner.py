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

Robots that stop making progress are handled by the deadlock state machine of
:mod:`planner.deadlock` (yield, sub-goals, the final step onto the goal).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from khsim.base.body import BODY_RADIUS_MM
from planner.coordination import Reservations
from planner.deadlock import DeadlockResolution, Event, Mode, RobotState
from planner.fitness import FitnessParams, StepFitness, StepProblem
from planner.geometry import FAR, norm2, polygon_edges, swept_distance
from planner.names import Algorithm, Coordination, RankOrder, Variant, default_coordination
from planner.optimizers import Params, minimise_batch, params_for
from planner.spacetime import SpaceTimeCoordination
from planner.visibility import CostToGo, LocalCostToGo, VisibilityGraph

REDUCE_ABOVE = 1000  # estimated graph nodes above which the bitangent graph is used


@dataclass(frozen=True)
class PlannerConfig:
    """How to plan. Lengths are in the scenario's units (mm)."""

    algorithm: Algorithm = Algorithm.IPSO_IGSA
    variant: Variant = Variant.GEODESIC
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
    coordination: Coordination | None = None  # None: default_coordination(variant)
    reserve_horizon: int = 3  # reserve: steps of shortest path each robot reserves
    reserve_order: RankOrder = RankOrder.LONGEST  # reserve: who ranks first
    spacetime_wait: float = 0.2  # spacetime: cost of a step, in step lengths, besides its length
    jit: bool = True  # compiled fitness and update (planner.kernels); False: numpy reference
    threads: int = 1  # jit: threads the robots' swarms of a step share (the moves are the same)

    def __post_init__(self) -> None:
        if self.coordination is None:  # spacetime for geodesic, the paper's rules for paper
            object.__setattr__(self, "coordination", default_coordination(self.variant))

    @property
    def eps(self) -> float:
        return self.goal_tol if self.goal_tol is not None else 0.02 * self.step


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


class StepPlanner(DeadlockResolution, Reservations, SpaceTimeCoordination):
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
        if self.cfg.variant not in tuple(Variant):
            names = tuple(v.value for v in Variant)
            raise ValueError(f"variant must be one of {names}, not {self.cfg.variant!r}")
        if self.cfg.coordination not in tuple(Coordination):
            names = tuple(c.value for c in Coordination)
            raise ValueError(f"coordination must be one of {names}, not {self.cfg.coordination!r}")
        if self.cfg.reserve_order not in tuple(RankOrder):
            names = tuple(o.value for o in RankOrder)
            raise ValueError(
                f"reserve_order must be one of {names}, not {self.cfg.reserve_order!r}"
            )
        if self.cfg.reserve_horizon < 1:
            raise ValueError(f"reserve_horizon must be >= 1, not {self.cfg.reserve_horizon}")
        if not (isinstance(self.cfg.threads, int) and self.cfg.threads >= 1):
            raise ValueError(f"threads must be an integer >= 1, not {self.cfg.threads!r}")
        if not self.cfg.spacetime_wait >= 0:
            raise ValueError(f"spacetime_wait must be >= 0, not {self.cfg.spacetime_wait}")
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
        self.robots = [RobotState(goal=g) for g in self.goals]
        self.step_index = 0
        self.events: list[Event] = []
        self.last_violation = np.zeros(self.n)
        # Fitness of each robot's chosen candidate in the last plan_step (NaN: not planned,
        # i.e. arrived); penalised (>= FitnessParams.penalty) where the best was infeasible.
        self.last_best_fitness = np.full(self.n, np.nan)
        self._subgoal_memo: dict[tuple[bytes, bytes], NDArray] = {}
        self._init_reservations()
        self._init_spacetime()

    # ----------------------------------------------------------------- public API
    def arrived(self, positions: ArrayLike | None = None) -> NDArray[np.bool_]:
        pos = self.pos if positions is None else np.asarray(positions, dtype=float)
        return norm2(pos - self.goals) <= self.cfg.eps

    def set_goal(self, i: int, goal: ArrayLike) -> None:
        """Robot ``i`` heads for ``goal`` from the next step on (its yield or sub-goal
        mode ends; a teammate yielding to it goes on yielding)."""
        self.goals[i] = np.asarray(goal, dtype=float).reshape(2)
        self.robots[i] = RobotState(goal=self.goals[i], last_move=self.robots[i].last_move)
        self.done[i], self.clear[i], self.passing[i] = False, None, None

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
        if self.cfg.coordination == Coordination.SPACETIME and not self.spacetime_failed:
            return self._plan_spacetime()
        self._update_modes()
        if self.cfg.coordination != Coordination.RULES and not self.handed_over:
            return self._plan_reserved()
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

    def _plan_reserved(self) -> NDArray[np.float64]:
        """One step of the ``reserve`` coordination (:mod:`planner.coordination`)."""
        pos = self.pos
        rank = self._ranks()
        res = self._reservations(self.arrived())
        self._update_clear(res, rank)
        res = self._reservations(self.arrived())
        active = self._active()
        moves = pos.copy()
        idx = np.flatnonzero(active)
        if len(idx):
            # One batch: higher-ranked teammates predicted to repeat their last move,
            # lower-ranked ones waiting; then, in rank order, whoever conflicts with a
            # higher-ranked robot's final move is planned again against the final moves.
            predicted = pos + np.array([rb.last_move for rb in self.robots])
            higher = rank[None, :] < rank[idx][:, None]
            planned = np.where(higher[:, :, None], predicted[None], pos[None])
            moves[idx] = self._optimise(idx, planned, self._static_rows(idx, res, rank))
            for layer in self._layers(idx, rank):
                again = layer[[self._conflicts_higher(i, moves, rank) for i in layer]]
                if len(again):
                    planned = moves.copy()
                    planned[again] = pos[again]
                    lower = rank[None, :] > rank[again][:, None]
                    planned = np.where(lower[:, :, None], pos[None], planned[None])
                    extra = self._static_rows(again, res, rank)
                    moves[again] = self._optimise(again, planned, extra)
        moves = self._repair(moves, active)  # a safety net: nothing should conflict
        self._after_step(moves, active)
        self.done |= self.arrived(moves) & np.array([c is None for c in self.clear])
        self.step_index += 1
        old, self.pos = self.pos, moves
        try:
            self._watch_stall()
        finally:
            self.pos = old
        return moves

    def _conflicts_higher(self, i: int, moves: NDArray, rank: NDArray) -> bool:
        """Does robot i's move touch a higher-ranked robot's move (swept discs)?"""
        j = np.flatnonzero(rank < rank[i])
        if not len(j):
            return False
        p = self.pos
        gap = swept_distance(p[i][None], moves[i][None], p[j], moves[j])
        return bool(np.any(gap <= 2.0 * self.cfg.radius * (1.0 + self.cfg.fitness.contact_margin)))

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
        yielding = np.array([rb.mode == Mode.YIELD for rb in self.robots])
        clearing = np.array([c is not None for c in self.clear])
        return ~arrived | yielding | clearing

    def _target(self, i: int) -> NDArray:
        rb = self.robots[i]
        if self.clear[i] is not None:
            return self.clear[i]
        if self.passing[i] is not None:
            return self.passing[i][0]
        return rb.target if rb.mode == Mode.YIELD and rb.target is not None else rb.goal

    def _ctg(self, i: int) -> CostToGo:
        return self.world.cost_to_go(self._target(i))

    def _distance(self, i: int) -> tuple[float, NDArray]:
        """Exact remaining distance from robot i to its target and its first waypoint."""
        rb, p = self.robots[i], self.pos[i]
        if rb.d_cache is not None and _same_point(rb.d_cache[0], p):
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
        if self.cfg.variant == Variant.PAPER and rb.mode == Mode.NORMAL:
            return float(norm2(self.pos[i] - rb.goal))
        return self._distance(i)[0]

    def _priority(self) -> NDArray:
        if self.cfg.coordination != Coordination.RULES and not self.handed_over:
            prio = self.reserve_priority()
        else:
            prio = np.array([self._remaining(i) for i in range(self.n)])
        for i, rb in enumerate(self.robots):
            if rb.mode == Mode.YIELD and rb.yield_to >= 0:
                prio[i] = prio[rb.yield_to] - 1e-6 * (1 + abs(prio[rb.yield_to]))
        return prio

    def _problem(self, idx: NDArray, others: NDArray, extra: NDArray | None = None) -> StepProblem:
        """The step problem of robots ``idx``; ``others`` (R, 2, 2) are everyone's moves,
        ``extra`` (B, K, 2, 2) more moving discs per robot (reservations)."""
        cfg, pos = self.cfg, self.pos
        centres = pos[idx]
        b = len(idx)
        step = np.full(b, cfg.step)
        reach = step + cfg.radius * (1.0 + cfg.fitness.contact_margin) + cfg.fitness.eta0 * step
        edges = StepProblem.local_edges(self.world.edges, centres, reach)
        team = others.copy() if others.ndim == 4 else np.repeat(others[None], b, axis=0)
        team[np.arange(b), idx] = FAR  # not one's own teammate
        if extra is not None and extra.shape[1]:
            team = np.concatenate([team, extra], axis=1)
        goals, aims, geo_rows = [], [], []
        for i in idx:
            rb = self.robots[i]
            if rb.mode == Mode.SUBGOAL:
                wp = self._subgoal(i)
                goals.append(wp)
                aims.append(wp)
                geo_rows.append(False)
            elif (
                cfg.variant == Variant.GEODESIC
                or rb.mode == Mode.YIELD
                or self.clear[i] is not None
            ):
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

    def _optimise(self, idx: NDArray, planned: NDArray, extra: NDArray | None = None) -> NDArray:
        """Best moves of robots ``idx`` given everyone's moves ``planned`` this step
        (contact with any of them is infeasible; a move still infeasible becomes a wait)."""
        pos = self.pos
        if planned.ndim == 3:  # per robot: (B, R, 2) everyone's moves as robot b sees them
            others = np.stack([np.broadcast_to(pos, planned.shape), planned], axis=2)
        else:
            others = np.stack([pos, planned], axis=1)  # (R, 2, 2)
        pb = self._problem(idx, others, extra)
        fit = StepFitness(pb, self.cfg.fitness, jit=self.cfg.jit)
        v = pb.step[:, None]
        lo, hi = pb.centres - v, pb.centres + v
        seeds = pb.centres[:, None, :]  # "wait" is always a candidate
        res = minimise_batch(
            fit, lo, hi, self.rng, self.opt, x0=seeds, jit=self.cfg.jit, threads=self.cfg.threads
        )
        best = res.best_x[:, None, :]
        final = np.array([self.robots[i].mode == Mode.FINAL for i in idx])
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

    def _conflicts(
        self, moves: NDArray, relax: bool = False, limit: NDArray | None = None
    ) -> list[tuple[int, int]]:
        """Pairs whose swept discs touch; ``relax``: a pair already nearer than contact
        (a measured pose) touches only if it comes nearer (``spacetime``'s rule);
        ``limit`` ``(R, R)``: nearer contacts a plan allowed (goals nearer than contact)."""
        pos = self.pos
        i, j = _pairs(self.n)
        gap = swept_distance(pos[i], moves[i], pos[j], moves[j])
        contact = 2.0 * self.cfg.radius * (1.0 + self.cfg.fitness.contact_margin)
        if relax:
            start = norm2(pos[i] - pos[j])
            contact = np.where(start < contact, start * (1.0 - 1e-9), contact)
        if limit is not None:
            contact = np.minimum(contact, limit[i, j])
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
            if nxt is not None and _same_point(nxt[0], moves[i]):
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


def _same_point(a: NDArray, b: NDArray) -> bool:
    """``np.array_equal`` for two points (2,), without its overhead."""
    return bool(a[0] == b[0]) and bool(a[1] == b[1])


@lru_cache(maxsize=16)
def _pairs(n: int) -> tuple[NDArray, NDArray]:
    """Every robot pair (i < j) of a team of n, as two index arrays (read only)."""
    i, j = np.triu_indices(n, k=1)
    i.setflags(write=False)
    j.setflags(write=False)
    return i, j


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
