"""``khsim bench planner``: the compiled planner against its numpy reference and a
plain-Python per-particle loop.

Cases (``paper-table1``, 6 robots, N = 50 particles, T = 30 iterations, IPSO–IGSA):

* ``world``: map preprocessing (visibility graph), excluded from the runs;
* ``jit-load``: the first planning run of the process minus a warm run: loading the
  compiled kernels from numba's cache (or compiling them after an install);
* ``step-<variant>``: mean wall time of one planning step for all robots (batched swarms,
  compiled kernels), over a whole run; ``run-<variant>``: that whole planning-only run;
* ``step-<variant>-numpy``: the same with the numpy reference code (``jit=False``);
  ``ratio`` = numpy / compiled step;
* ``baseline-step`` (geodesic), ``baseline-step-paper``: the same hybrid update written
  as plain Python loops over robots, particles and dimensions, calling the numpy fitness
  one candidate at a time; measured on the first planning step of the same run.
  ``ratio`` = baseline / compiled step of that variant.
* ``step-geodesic-<n>-threads`` (with ``--threads`` n > 1, at most numba's
  ``NUMBA_NUM_THREADS``):
  ``step-geodesic`` with the robots' swarms of each step shared among n threads
  (``PlannerConfig.threads``; every other case runs on one); ``ratio`` = this / the
  one-thread step (the moves are the same);
* ``step-geodesic-reserve``: ``step-geodesic`` with the ``reserve`` coordination;
  ``ratio`` = reserve / rules step.
* ``step-geodesic-spacetime``: a whole run of the paper's map with ``spacetime`` (the
  geodesic variant's default: the first step plans every trajectory, the others play
  them back) per step; ``ratio`` = spacetime / rules step.
* ``crowd-step-<coordination>`` (``rules``, ``reserve``, ``spacetime``; geodesic) and
  ``crowd-step-paper`` (the paper variant, its rules), and
  ``crowd-step-rules-<n>-threads`` (n threads, as above): a crowded map,
  ``clutter-30x25-s0`` (25 robots, 30 obstacles), mean step over its first
  ``--crowd-steps`` steps; ``crowd-baseline-step`` (geodesic) and
  ``crowd-baseline-step-paper``: the plain-Python loop on the first
  ``--crowd-baseline-robots`` robots of its first step, scaled to all 25 (each robot's
  swarm is independent, so the loop's time is linear in robots); ``ratio`` = baseline /
  ``crowd-step-rules`` or ``crowd-step-paper``.

Timings come from one process on a shared machine; the ratios are what to compare.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from khsim.base import argtypes

HELP = "planning step and whole-run timings vs a plain-Python per-particle baseline"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=argtypes.seed, default=0, help="seed, %(type)s")
    parser.add_argument(
        "--baseline-steps",
        type=argtypes.int_in(1, 1000),
        default=1,
        help="steps of the slow loop, %(type)s",
    )
    parser.add_argument(
        "--crowd-steps",
        type=argtypes.int_in(1, 400),
        default=10,
        help="steps timed on the 25-robot map, %(type)s",
    )
    parser.add_argument(
        "--threads",
        type=argtypes.int_in(1, 256),
        default=1,
        help="also time the geodesic steps with the swarms shared among this many of "
        "numba's threads (at most NUMBA_NUM_THREADS), %(type)s",
    )
    parser.add_argument(
        "--crowd-baseline-robots",
        type=argtypes.int_in(1, 25),
        default=2,
        help="robots of the 25-robot step the slow loop runs, %(type)s",
    )


def main(args: argparse.Namespace) -> int:
    import numba

    from khsim.base.body import BODY_RADIUS_MM
    from khsim.sim.scenario import load_scenario
    from planner.names import Variant
    from planner.paper.experiments import STEP_MM
    from planner.step_planner import PlannerConfig, PlanningWorld, StepPlanner

    sc = load_scenario("paper-table1")
    t0 = time.perf_counter()
    world = PlanningWorld(sc, BODY_RADIUS_MM)
    rows = [("world", time.perf_counter() - t0, None)]

    def timed_run(
        variant: str, jit: bool, threads: int = 1, coordination: str = "rules"
    ) -> tuple[float, float]:
        cfg = PlannerConfig(
            variant=variant,
            radius=BODY_RADIUS_MM,
            step=STEP_MM,
            jit=jit,
            threads=threads,
            coordination=coordination,  # the swarm's step: the rules, whatever the default
        )
        pl = StepPlanner(sc, cfg, rng=args.seed, world=world)
        t0 = time.perf_counter()
        res = pl.run()
        run_s = time.perf_counter() - t0
        return run_s / max(res.steps, 1), run_s

    first = timed_run(Variant.GEODESIC, True)[1]
    warm = timed_run(Variant.GEODESIC, True)[1]
    rows.append(("jit-load", max(first - warm, 0.0), None))
    step_time = {}
    for variant in (Variant.GEODESIC, Variant.PAPER):
        step_time[variant], run_s = timed_run(variant, True)
        rows.append((f"step-{variant}", step_time[variant], None))
        rows.append((f"run-{variant}", run_s, None))
        numpy_step = timed_run(variant, False)[0]
        rows.append((f"step-{variant}-numpy", numpy_step, numpy_step / step_time[variant]))
    threads = min(args.threads, numba.config.NUMBA_NUM_THREADS)
    if threads > 1:
        shared = timed_run(Variant.GEODESIC, True, threads)[0]
        ratio = shared / step_time[Variant.GEODESIC]
        rows.append((f"step-geodesic-{threads}-threads", shared, ratio))
    timed_run(Variant.GEODESIC, True, coordination="spacetime")  # its kernels compiled
    spacetime = timed_run(Variant.GEODESIC, True, coordination="spacetime")[0]
    rows.append(("step-geodesic-spacetime", spacetime, spacetime / step_time[Variant.GEODESIC]))
    for variant in (Variant.GEODESIC, Variant.PAPER):
        cfg = PlannerConfig(
            variant=variant, radius=BODY_RADIUS_MM, step=STEP_MM, coordination="rules"
        )
        pl = StepPlanner(sc, cfg, rng=args.seed, world=world)
        base = 0.0
        for _ in range(args.baseline_steps):
            base += _baseline_step(pl)
        base /= args.baseline_steps
        case = "baseline-step" if variant == Variant.GEODESIC else f"baseline-step-{variant}"
        rows.append((case, base, base / step_time[variant]))
    reserve = _reserve_step(sc, world, args.seed)
    rows.append(("step-geodesic-reserve", reserve, reserve / step_time[Variant.GEODESIC]))
    rows += _crowd_rows(args)
    for line in format_rows(rows, args.json):
        print(line)
    return 0


def format_rows(rows: list[tuple[str, float, float | None]], as_json: bool) -> list[str]:
    """The output lines: JSON objects, or ``case  ms  ratio (vs what)``."""
    out = []
    for case, seconds, ratio in rows:
        if as_json:
            out.append(json.dumps({"case": case, "seconds": seconds, "ratio": ratio}))
            continue
        against = _AGAINST.get(case, "the compiled step")
        if case.endswith("-threads"):
            against = f"{case.rsplit('-', 2)[0]}, one thread"
        extra = f"  ratio {ratio:.1f}x (vs {against})" if ratio else ""
        out.append(f"{case:26s} {seconds * 1e3:10.2f} ms{extra}")
    return out


_AGAINST = {
    "baseline-step-paper": "step-paper",
    "step-geodesic-reserve": "step-geodesic, the rules",
    "crowd-step-reserve": "crowd-step-rules",
    "step-geodesic-spacetime": "step-geodesic, the rules",
    "crowd-step-spacetime": "crowd-step-rules",
    "crowd-baseline-step": "crowd-step-rules",
    "crowd-baseline-step-paper": "crowd-step-paper",
}


def _reserve_step(sc, world, seed: int) -> float:
    from khsim.base.body import BODY_RADIUS_MM
    from planner.paper.experiments import STEP_MM
    from planner.step_planner import PlannerConfig, StepPlanner

    cfg = PlannerConfig(radius=BODY_RADIUS_MM, step=STEP_MM, coordination="reserve")
    pl = StepPlanner(sc, cfg, rng=seed, world=world)
    t0 = time.perf_counter()
    res = pl.run()
    return (time.perf_counter() - t0) / max(res.steps, 1)


def _crowd_rows(args: argparse.Namespace) -> list[tuple[str, float, float | None]]:
    """The 25-robot / 30-obstacle cases (see the module doc)."""
    import numba

    from khsim.base.body import BODY_RADIUS_MM
    from khsim.sim.scenario import load_scenario
    from planner.names import Variant
    from planner.paper.experiments import STEP_MM
    from planner.step_planner import PlannerConfig, PlanningWorld, StepPlanner

    sc = load_scenario("clutter-30x25-s0")
    world = PlanningWorld(sc, BODY_RADIUS_MM)
    out: list[tuple[str, float, float | None]] = []
    step = {}
    threads = min(args.threads, numba.config.NUMBA_NUM_THREADS)
    cases = [
        ("crowd-step-rules", Variant.GEODESIC, "rules", 1),
        ("crowd-step-reserve", Variant.GEODESIC, "reserve", 1),
        ("crowd-step-spacetime", Variant.GEODESIC, "spacetime", 1),
        ("crowd-step-paper", Variant.PAPER, "rules", 1),
    ]
    if threads > 1:
        cases.append((f"crowd-step-rules-{threads}-threads", Variant.GEODESIC, "rules", threads))
    for case, variant, coord, n_threads in cases:
        cfg = PlannerConfig(
            variant=variant,
            radius=BODY_RADIUS_MM,
            step=STEP_MM,
            coordination=coord,
            threads=n_threads,
        )
        pl = StepPlanner(sc, cfg, rng=args.seed, world=world)
        t0 = time.perf_counter()
        for _ in range(args.crowd_steps):
            pl.pos = pl.plan_step()
        step[case] = (time.perf_counter() - t0) / args.crowd_steps
        vs_rules = coord != "rules" or n_threads > 1
        ratio = step[case] / step["crowd-step-rules"] if vs_rules else None
        out.append((case, step[case], ratio))
    for case, variant, against in (
        ("crowd-baseline-step", Variant.GEODESIC, "crowd-step-rules"),
        ("crowd-baseline-step-paper", Variant.PAPER, "crowd-step-paper"),
    ):
        cfg = PlannerConfig(
            variant=variant, radius=BODY_RADIUS_MM, step=STEP_MM, coordination="rules"
        )
        pl = StepPlanner(sc, cfg, rng=args.seed, world=world)
        k = args.crowd_baseline_robots
        base = _baseline_step(pl, robots=k) * pl.n / k
        out.append((case, base, base / step[against]))
    return out


def _baseline_step(planner, robots: int | None = None) -> float:
    """One planning step with the optimiser as nested Python loops (same equations);
    ``robots``: only the first that many robots' swarms."""
    from planner.fitness import StepFitness

    idx = np.flatnonzero(planner._active())
    pos = planner.pos
    planned = pos + np.array([rb.last_move for rb in planner.robots])
    others = np.stack([pos, planned], axis=1)
    t0 = time.perf_counter()
    pb = planner._problem(idx, others)
    fit = StepFitness(pb, planner.cfg.fitness, jit=False)
    p = planner.opt
    rng = planner.rng
    moves = []
    for b in range(len(idx) if robots is None else min(robots, len(idx))):
        lo = [pb.centres[b, d] - pb.step[b] for d in range(2)]
        hi = [pb.centres[b, d] + pb.step[b] for d in range(2)]

        def f(x, b=b):
            arr = np.zeros((len(idx), 1, 2))
            arr[:] = pb.centres[:, None, :]
            arr[b, 0] = x
            return float(fit(arr)[b, 0])

        moves.append(_hybrid_loop(f, lo, hi, p, rng))
    seconds = time.perf_counter() - t0
    del moves
    return seconds


def _hybrid_loop(f, lo, hi, p, rng) -> list[float]:
    n, iters, dim = p.n_particles, p.iterations, len(lo)
    x = [[lo[d] + rng.random() * (hi[d] - lo[d]) for d in range(dim)] for _ in range(n)]
    v = [[0.0] * dim for _ in range(n)]
    pbest = [xi[:] for xi in x]
    pfit = [math.inf] * n
    gbest, gfit = x[0][:], math.inf
    frame = [p.gsa_frame / (hi[d] - lo[d]) for d in range(dim)]
    for t in range(iters):
        fit = [f(xi) for xi in x]
        for i in range(n):
            if fit[i] < pfit[i]:
                pfit[i], pbest[i] = fit[i], x[i][:]
            if pfit[i] < gfit:
                gfit, gbest = pfit[i], pbest[i][:]
        if t == iters - 1:
            break
        frac = t / iters
        best, worst = min(fit), max(fit)
        m = [1.0 if best == worst else (fi - worst) / (best - worst) for fi in fit]
        total = sum(m)
        mass = [mi / total for mi in m]
        k = max(1, int(round(n - (n - p.k_final) * t / max(iters - 1, 1))))
        heavy = sorted(range(n), key=lambda j: fit[j])[:k]
        g = p.g0 * math.exp(-(p.alpha_max - (p.alpha_max - p.alpha_min) * frac) * t / iters)
        dist = [math.dist(gbest, xi) for xi in x]
        dmax = max(dist) or 1.0
        c1 = p.c1_i - (p.c1_i - p.c1_f) * frac
        c2 = p.c2_i + (p.c2_f - p.c2_i) * frac
        before = [xi[:] for xi in x]  # every particle is attracted to the old positions
        for i in range(n):
            acc = [0.0] * dim
            for j in heavy:
                if j == i:
                    continue
                xj, xi = before[j], before[i]
                r = math.sqrt(sum(((xj[d] - xi[d]) * frame[d]) ** 2 for d in range(dim)))
                w = rng.random() * g * mass[j] / (r + p.eps)
                for d in range(dim):
                    acc[d] += w * (xj[d] - xi[d])
            wi = p.w_min + (p.w_max - p.w_min) * dist[i] / dmax
            for d in range(dim):
                r1, r2, r3, r4 = rng.random(), rng.random(), rng.random(), rng.random()
                v_pso = (
                    wi * v[i][d]
                    + c1 * r1 * (pbest[i][d] - x[i][d])
                    + c2 * r2 * (gbest[d] - x[i][d])
                )
                v_gsa = r4 * v[i][d] + acc[d]
                vel = p.c3 * r3 * v_pso + p.c4 * (1 - r3) * v_gsa
                span = hi[d] - lo[d]
                vel = max(-span, min(span, vel))
                nx = x[i][d] + vel
                if nx < lo[d] or nx > hi[d]:
                    nx, vel = max(lo[d], min(hi[d], nx)), 0.0
                x[i][d], v[i][d] = nx, vel
    return gbest
