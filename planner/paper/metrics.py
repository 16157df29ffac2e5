"""Metrics of planned runs (Section 7 of the paper, plus safety figures).

Per run: steps, per-robot path length, turns, arrival step/time, collisions, minimum
separation and clearance, success. Across runs: ATTPN, ATTPD and ATTPT against the exact
shortest collision-free path of each robot, and AUTTD per step.

Definitions chosen where the paper is loose (documented in docs/planner.md too):

* a *turn* is a heading change of more than ``turn_tol_deg`` (default 5°) between two
  successive non-zero moves (waits do not reset the heading);
* a *collision* is a step during which two robots' swept discs overlap (closest approach
  of the two straight moves < 2r) or a robot's swept disc overlaps an obstacle or leaves
  the table (segment-to-polygon distance < r); each (step, pair) or (step, robot) counts
  once;
* *minimum separation* is the smallest surface gap between two robots over all steps
  (swept, so it includes the moment of closest approach inside a step);
* ATTPN_k = mean over runs of robot k's path length; ATTPD = Σ_k |TP_k,real − ATTPN_k|;
  ATTPT = mean over robots of ATTPN_k; UTTD(step) = Σ_k |g_k − c_k|, AUTTD its mean over
  the steps of a run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.geometry import (
    cross2,
    dot2,
    norm2,
    point_segment_distance,
    polygon_edges,
    segments_cross,
    swept_distance,
)
from planner.visibility import VisibilityGraph


def path_lengths(traj: ArrayLike) -> NDArray[np.float64]:
    """Travelled length of each robot, ``traj`` (S + 1, R, 2) -> (R,)."""
    t = np.asarray(traj, dtype=float)
    if len(t) < 2:
        return np.zeros(t.shape[1])
    return norm2(np.diff(t, axis=0)).sum(axis=0)


def turns(traj: ArrayLike, turn_tol_deg: float = 5.0) -> NDArray[np.int64]:
    """Heading changes above the tolerance per robot (waits skipped), (R,)."""
    t = np.asarray(traj, dtype=float)
    out = np.zeros(t.shape[1], dtype=np.int64)
    moves = np.diff(t, axis=0)  # (S, R, 2)
    tol = np.radians(turn_tol_deg)
    for k in range(t.shape[1]):
        m = moves[:, k]
        m = m[norm2(m) > 1e-9]
        if len(m) < 2:
            continue
        a, b = m[:-1], m[1:]
        ang = np.arctan2(np.abs(cross2(a, b)), dot2(a, b))
        out[k] = int(np.count_nonzero(ang > tol))
    return out


def uttd(traj: ArrayLike, goals: ArrayLike) -> NDArray[np.float64]:
    """Untravelled target distance Σ_k |g_k − c_k| at every step, (S + 1,)."""
    t = np.asarray(traj, dtype=float)
    return norm2(t - np.asarray(goals, dtype=float)[None]).sum(axis=1)


@dataclass(frozen=True)
class Safety:
    robot_collisions: int
    obstacle_collisions: int
    min_separation: float  # smallest surface gap between two robots (inf for one robot)
    min_clearance: float  # smallest gap between a robot and an obstacle or wall

    @property
    def collisions(self) -> int:
        return self.robot_collisions + self.obstacle_collisions


def safety(
    traj: ArrayLike,
    radius: float,
    polygons: list[ArrayLike],
    width: float,
    height: float,
) -> Safety:
    """Collisions and margins of a run (swept discs, exact distances)."""
    t = np.asarray(traj, dtype=float)
    a, b = t[:-1], t[1:]  # (S, R, 2)
    r_count = 0
    min_sep = np.inf
    n = t.shape[1]
    if n > 1 and len(a):
        i, j = np.triu_indices(n, k=1)
        d = swept_distance(a[:, i], b[:, i], a[:, j], b[:, j])  # (S, P)
        r_count = int(np.count_nonzero(d < 2 * radius * (1 - 1e-9)))
        min_sep = float(d.min() - 2 * radius)
    elif n > 1:
        i, j = np.triu_indices(n, k=1)
        min_sep = float(norm2(t[0, i] - t[0, j]).min() - 2 * radius)
    walls = np.minimum(
        np.minimum(t[..., 0], width - t[..., 0]), np.minimum(t[..., 1], height - t[..., 1])
    )
    clear = walls.min(axis=0) - radius  # (R,)
    wall_hits = np.count_nonzero(walls < radius * (1 - 1e-9), axis=0)
    obst_hits = np.zeros(n, dtype=np.int64)
    edges = polygon_edges(polygons)
    if len(edges) and len(a):
        e0, e1 = edges[None, None, :, 0], edges[None, None, :, 1]
        p0, p1 = a[:, :, None, :], b[:, :, None, :]
        seg = np.minimum(
            np.minimum(point_segment_distance(p0, e0, e1), point_segment_distance(p1, e0, e1)),
            np.minimum(point_segment_distance(e0, p0, p1), point_segment_distance(e1, p0, p1)),
        )
        seg = np.where(segments_cross(p0, p1, e0, e1), 0.0, seg).min(axis=2)  # (S, R)
        obst_hits = np.count_nonzero(seg < radius * (1 - 1e-9), axis=0)
        clear = np.minimum(clear, seg.min(axis=0) - radius)
    return Safety(
        robot_collisions=r_count,
        obstacle_collisions=int(np.maximum(obst_hits, wall_hits).sum()),
        min_separation=min_sep,
        min_clearance=float(clear.min()),
    )


@dataclass(frozen=True)
class ShortestPaths:
    """Exact shortest collision-free path length per robot, bracketed (see visibility)."""

    upper: NDArray[np.float64]  # circumscribed offset: a realisable path, >= optimum
    lower: NDArray[np.float64]  # inscribed offset: <= optimum
    paths: list[NDArray]


def shortest_paths(
    scenario, radius: float, quad_segs: int = 8, starts=None, goals=None
) -> ShortestPaths:
    """TP_k,real for every robot of ``scenario`` (robots with a goal)."""
    robots = [r for r in scenario.robots if r.goal is not None]
    s = np.array([r.start[:2] for r in robots]) if starts is None else np.asarray(starts)
    g = np.array([r.goal for r in robots]) if goals is None else np.asarray(goals)
    outer = VisibilityGraph.for_scenario(scenario, radius, quad_segs, outer=True, reduced=True)
    inner = VisibilityGraph.for_scenario(scenario, radius, quad_segs, outer=False, reduced=True)
    up, lo, paths = [], [], []
    for a, b in zip(s, g, strict=True):
        length, path = outer.shortest_path(a, b)
        up.append(length)
        paths.append(path)
        lo.append(inner.shortest_path(a, b)[0])
    return ShortestPaths(np.array(up), np.array(lo), paths)


@dataclass(frozen=True)
class RunMetrics:
    steps: int
    success: bool
    path_length: NDArray  # (R,)
    turns: NDArray  # (R,)
    arrival_step: NDArray  # (R,), -1 if never
    collisions: int
    min_separation: float
    min_clearance: float
    uttd: NDArray  # (S + 1,)

    @property
    def auttd(self) -> float:
        return float(self.uttd.mean())


def run_metrics(result, scenario, turn_tol_deg: float = 5.0) -> RunMetrics:
    """Metrics of a :class:`planner.step_planner.PlanResult` on ``scenario``."""
    t = result.trajectories
    sf = safety(
        t,
        result.radius,
        [o.polygon for o in scenario.obstacles],
        scenario.width,
        scenario.height,
    )
    return RunMetrics(
        steps=result.steps,
        success=result.success,
        path_length=path_lengths(t),
        turns=turns(t, turn_tol_deg),
        arrival_step=np.asarray(result.arrival_step),
        collisions=sf.collisions,
        min_separation=sf.min_separation,
        min_clearance=sf.min_clearance,
        uttd=uttd(t, result.goals),
    )


def attpn(lengths: ArrayLike) -> NDArray[np.float64]:
    """Mean path length per robot over runs: ``lengths`` (runs, R) -> (R,)."""
    return np.asarray(lengths, dtype=float).mean(axis=0)


def attpd(lengths: ArrayLike, shortest: ArrayLike) -> float:
    """Σ_k |TP_k,real − ATTPN_k| (Eq. 39)."""
    return float(np.abs(np.asarray(shortest, dtype=float) - attpn(lengths)).sum())


def attpt(lengths: ArrayLike) -> float:
    """Average total trajectory path travelled: mean over robots of ATTPN_k."""
    return float(attpn(lengths).mean())
