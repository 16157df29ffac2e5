"""Swarm optimisers: the hybrid IPSO–IGSA of Das et al. (2016), its two halves, and the
classic references (Shi–Eberhart PSO, Rashedi's GSA).

One vectorised implementation serves every case. A *batch* of ``B`` independent problems
(one per robot when planning) is optimised at once: positions are ``(B, N, D)`` arrays and
the fitness callable maps ``(B, N, D) -> (B, N)``, so one planning step for all robots is
a single loop of ``T`` iterations with no Python inside it over robots or particles.

Hybrid velocity (Eq. 24–27)::

    V_PSO = w_i V + C1 φ1 (pbest − x) + C2 φ2 (gbest − x)        (adaptive w_i, Eq. 5–7;
                                                                  C1, C2 linear in t, Eq. 8–9)
    V_GSA = β V + a                                             (IGSA, Eq. 13–23)
    V     = C3 φ3 V_PSO + C4 (1 − φ3) V_GSA ;  x ← x + V

``ipso`` is this code with ``C4 = 0`` and ``igsa`` with ``C3 = 0`` (the other coefficient
keeps the paper's 0.5, so exactly one switch differs between the three algorithms).

Choices where the paper is silent (documented, tested):

* Positions leaving the box are clipped to it and that velocity component is zeroed.
  Velocities are clamped to ``vmax_frac`` × box width per dimension (1.0: a particle never
  jumps more than the whole box in one iteration).
* GSA accelerations are computed in a frame where the box is ``gsa_frame`` units wide
  per dimension (default 24: the paper's search box of ±12 px around a robot, the pixel
  scale its G0 = 10 was tuned in), so IGSA behaves the same in pixels or millimetres.
  ``gsa_frame=None`` uses native coordinates (Rashedi's GSA on its benchmark domains).
* ``rand_j`` in F_i = Σ_j rand_j F_ij is drawn per (i, j) pair; φ1, φ2, φ3 and β per
  particle and dimension. Kbest falls linearly (rounded) from N to ``k_final``.
* All-equal fitness: all masses are equal (the paper's m_i formula is 0/0 there).
* ``T`` iterations = ``T`` fitness evaluations of the swarm; the best is tracked over all.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from enum import StrEnum
from functools import lru_cache

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.kernels import hybrid_minimise, hybrid_minimise_threads, hybrid_move, update_bests
from planner.names import OPTIMISERS, Algorithm

BatchFitness = Callable[[NDArray[np.float64]], NDArray[np.float64]]
Fitness = Callable[[NDArray[np.float64]], NDArray[np.float64]]


class UpdateRule(StrEnum):
    """Which velocity update a :class:`Params` runs."""

    HYBRID = "hybrid"  # the IPSO-IGSA family (ipso and igsa switch one half off)
    PSO = "pso"  # Shi & Eberhart's classic PSO
    GSA = "gsa"  # Rashedi et al.'s GSA


@dataclass(frozen=True)
class Params:
    """Optimiser parameters; the defaults are the paper's hybrid IPSO–IGSA."""

    kind: UpdateRule = UpdateRule.HYBRID
    n_particles: int = 50
    iterations: int = 30
    w_min: float = 0.4
    w_max: float = 0.9
    c1_i: float = 2.5
    c1_f: float = 0.5
    c2_i: float = 0.5
    c2_f: float = 2.5
    c3: float = 0.5
    c4: float = 0.5
    g0: float = 10.0
    alpha_min: float = 0.2
    alpha_max: float = 0.4
    k_final: float = 1.0  # final Kbest: >= 1 an agent count, < 1 a fraction of N
    gsa_frame: float | None = 24.0
    vmax_frac: float = 1.0
    eps: float = 1e-9  # the ε in R_ij + ε, in GSA-frame units


def params_for(algorithm: str, **overrides: float | int | str | None) -> Params:
    """Default parameters of ``algorithm`` (one of :data:`planner.names.OPTIMISERS`), with
    overrides.

    ``pso`` is Shi & Eberhart's PSO (inertia 0.9 → 0.4, C1 = C2 = 2, vmax = 20 % of the box);
    ``gsa`` is Rashedi et al.'s GSA (G0 = 100, α = 20, Kbest to 2 %, native coordinates).
    """
    presets: dict[str, Params] = {
        Algorithm.IPSO_IGSA: Params(),
        Algorithm.IPSO: Params(c4=0.0),
        Algorithm.IGSA: Params(c3=0.0),
        Algorithm.PSO: Params(
            kind=UpdateRule.PSO,
            w_min=0.4,
            w_max=0.9,
            c1_i=2.0,
            c1_f=2.0,
            c2_i=2.0,
            c2_f=2.0,
            vmax_frac=0.2,
        ),
        Algorithm.GSA: Params(
            kind=UpdateRule.GSA,
            g0=100.0,
            alpha_min=20.0,
            alpha_max=20.0,
            k_final=0.02,
            gsa_frame=None,
        ),
    }
    if algorithm not in presets:
        raise ValueError(f"unknown algorithm {algorithm!r}; choose one of {', '.join(OPTIMISERS)}")
    return replace(presets[algorithm], **overrides)  # type: ignore[arg-type]


@dataclass(frozen=True)
class BatchResult:
    best_x: NDArray[np.float64]  # (B, D)
    best_f: NDArray[np.float64]  # (B,)
    history: NDArray[np.float64]  # (T, B): best fitness after each iteration


@dataclass(frozen=True)
class Result:
    best_x: NDArray[np.float64]  # (D,)
    best_f: float
    history: NDArray[np.float64]  # (T,)


def _bounds(lo: ArrayLike, hi: ArrayLike) -> tuple[NDArray, NDArray]:
    lo_a = np.atleast_2d(np.asarray(lo, dtype=float))
    hi_a = np.atleast_2d(np.asarray(hi, dtype=float))
    lo_a, hi_a = np.broadcast_arrays(lo_a, hi_a)
    if np.any(hi_a < lo_a):
        raise ValueError("every upper bound must be >= its lower bound")
    return lo_a.copy(), hi_a.copy()


def gsa_acceleration(
    x: NDArray, fit: NDArray, g: float, k: int, rand: NDArray, eps: float
) -> NDArray:
    """IGSA acceleration a_i = Σ_{j∈Kbest, j≠i} rand_ij G M_j (x_j − x_i) / (R_ij + ε).

    ``x`` (B, N, D) in the GSA frame, ``fit`` (B, N) (lower is better, finite), ``rand``
    (B, N, K) or wider (column j weighs the j-th heaviest agent). Masses
    m_i = (fit_i − worst)/(best − worst), M = m/Σm; all equal if best == worst. Only the
    K heaviest agents attract, so the work is (B, N, K), not (B, N, N); the j = i term is
    exactly zero (its weight is cleared, as is the weight of any agent at distance < 1e-6
    of i, whose pull is zero anyway).
    """
    b, n, _ = x.shape
    k = max(1, min(int(k), n))
    ranks = np.argsort(fit, axis=1, kind="stable")
    order = ranks[:, :k]  # (B, K), heaviest first
    rows = np.arange(b)[:, None]
    best = fit[rows[:, 0], order[:, 0]][:, None]
    worst = fit.max(axis=1, keepdims=True)
    span = best - worst  # <= 0
    flat = span == 0
    m = np.where(flat, 1.0, (fit - worst) / np.where(flat, -1.0, span))
    total = m.sum(axis=1, keepdims=True)
    mk = m[rows, order] / np.where(total > 0, total, 1.0)  # (B, K)
    xk = x[rows, order]  # (B, K, D)
    sq = np.einsum("bnd,bnd->bn", x, x)
    r2 = sq[:, :, None] + sq[rows, order][:, None, :] - 2.0 * np.matmul(x, xk.transpose(0, 2, 1))
    r = np.sqrt(np.maximum(r2, 0.0))
    w = rand[:, :, :k] * (g * mk[:, None, :]) / (r + eps)  # (B, N, K)
    w[r < 1e-6] = 0.0  # includes j == i
    return np.matmul(w, xk) - w.sum(axis=2, keepdims=True) * x


def _k_best(p: Params, n: int, t: int, iters: int) -> int:
    final = p.k_final if p.k_final >= 1 else max(1.0, p.k_final * n)
    frac = t / max(iters - 1, 1)
    return max(1, int(round(n - (n - final) * frac)))


def minimise_batch(
    fitness: BatchFitness,
    lo: ArrayLike,
    hi: ArrayLike,
    rng: np.random.Generator,
    params: Params | None = None,
    x0: ArrayLike | None = None,
    jit: bool = True,
    threads: int = 1,
) -> BatchResult:
    """Minimise ``B`` problems at once. ``lo``/``hi`` are ``(B, D)`` (or broadcastable).

    ``fitness`` maps positions ``(B, N, D)`` to values ``(B, N)``. ``x0`` optionally seeds
    the first particles, shape ``(B, K, D)`` with ``K <= N`` (clipped to the box); the
    rest start uniformly at random. Every random draw comes from ``rng``, in the same
    order with or without ``jit`` (the compiled update of the hybrid family,
    :func:`planner.kernels.hybrid_move`; the numpy code below is its reference). A
    fitness with ``kernel_args`` (:class:`planner.fitness.StepFitness`) and a PCG64
    generator run the whole loop in one compiled call instead, with the same draws and
    the same results (:func:`planner.kernels.hybrid_minimise`), its ``B`` swarms shared
    among ``threads`` of numba's threads (at most ``NUMBA_NUM_THREADS``; the results do
    not depend on it).
    """
    p = params or Params()
    lo_a, hi_a = _bounds(lo, hi)
    b, d = lo_a.shape
    n, iters = int(p.n_particles), int(p.iterations)
    if n < 1 or iters < 1:
        raise ValueError("n_particles and iterations must be >= 1")
    lo3, hi3 = lo_a[:, None, :], hi_a[:, None, :]
    width = hi3 - lo3
    x = lo3 + rng.random((b, n, d)) * width
    if x0 is not None:
        seeds = np.asarray(x0, dtype=float).reshape(b, -1, d)[:, :n]
        x[:, : seeds.shape[1]] = np.clip(seeds, lo3, hi3)
    vmax = p.vmax_frac * width
    frame = 1.0 if p.gsa_frame is None else p.gsa_frame / np.where(width > 0, width, 1.0)
    if jit and p.kind == UpdateRule.HYBRID:
        args = getattr(fitness, "kernel_args", None)
        if args is not None and type(getattr(rng, "bit_generator", None)) is np.random.PCG64:
            return _minimise_fused(args, p, x, lo3, hi3, vmax, frame, rng, threads)
        return _minimise_compiled(fitness, p, x, lo3, hi3, vmax, frame, rng)
    v = np.zeros_like(x)
    pbest_x, pbest_f = x.copy(), np.full((b, n), np.inf)
    gbest_x, gbest_f = x[:, 0].copy(), np.full(b, np.inf)
    history = np.empty((iters, b))
    rows = np.arange(b)
    for t in range(iters):
        fit = np.asarray(fitness(x), dtype=float).reshape(b, n)
        fit[np.isnan(fit)] = np.inf
        better = fit < pbest_f
        pbest_f[better] = fit[better]
        pbest_x[better] = x[better]
        arg = np.argmin(pbest_f, axis=1)
        cand = pbest_f[rows, arg]
        improve = cand < gbest_f
        gbest_f[improve] = cand[improve]
        gbest_x[improve] = pbest_x[rows[improve], arg[improve]]
        history[t] = gbest_f
        if t == iters - 1:
            break
        v = _velocity(p, x, v, fit, pbest_x, gbest_x, t, iters, frame, rng)
        np.clip(v, -vmax, vmax, out=v)
        x = x + v
        out = (x < lo3) | (x > hi3)
        np.clip(x, lo3, hi3, out=x)
        v[out] = 0.0
    return BatchResult(best_x=gbest_x, best_f=gbest_f, history=history)


def _hybrid_schedule(p: Params, t: int, iters: int) -> tuple[float, float, float]:
    """C1, C2 (Eq. 8–9) and IGSA's α at iteration ``t`` of ``iters``: linear in t/T."""
    frac = t / iters
    c1 = p.c1_i - (p.c1_i - p.c1_f) * frac
    c2 = p.c2_i + (p.c2_f - p.c2_i) * frac
    alpha = p.alpha_max - (p.alpha_max - p.alpha_min) * frac
    return c1, c2, alpha


def _gravity(p: Params, alpha: float, t: int, iters: int) -> float:
    """G(t) = G0 · exp(−α t / T)."""
    return p.g0 * np.exp(-alpha * t / iters)


def _minimise_compiled(
    fitness: BatchFitness,
    p: Params,
    x: NDArray,
    lo3: NDArray,
    hi3: NDArray,
    vmax: NDArray,
    frame: NDArray | float,
    rng: np.random.Generator,
) -> BatchResult:
    """The loop of :func:`minimise_batch` for the hybrid family with the update compiled
    (:func:`planner.kernels.hybrid_move`); the same random draws in the same order."""
    b, n, d = x.shape
    iters = int(p.iterations)
    x = np.ascontiguousarray(x)
    v = np.zeros_like(x)
    lo, hi, vmax2, frame2 = _kernel_boxes(lo3, hi3, vmax, frame)
    pbest_x, pbest_f = x.copy(), np.full((b, n), np.inf)
    gbest_x, gbest_f = x[:, 0].copy(), np.full(b, np.inf)
    history = np.empty((iters, b))
    ks, coefs = _schedule(p, n)
    for t in range(iters):
        fit = np.array(fitness(x), dtype=float).reshape(b, n)
        update_bests(x, fit, pbest_x, pbest_f, gbest_x, gbest_f)
        history[t] = gbest_f
        if t == iters - 1:
            break
        r = rng.random((4, b, n, d))
        k = int(ks[t])
        rand = rng.random((b, n, k), dtype=np.float32) if p.c4 != 0.0 else _NO_RAND
        hybrid_move(x, v, fit, pbest_x, gbest_x, r, rand, frame2, lo, hi, vmax2, coefs[t], k)
    return BatchResult(best_x=gbest_x, best_f=gbest_f, history=history)


def _minimise_fused(
    kernel_args: tuple,
    p: Params,
    x: NDArray,
    lo3: NDArray,
    hi3: NDArray,
    vmax: NDArray,
    frame: NDArray | float,
    rng: np.random.Generator,
    threads: int = 1,
) -> BatchResult:
    """:func:`_minimise_compiled` on the step fitness whose compiled arguments are
    ``kernel_args`` (:attr:`planner.fitness.StepFitness.kernel_args`): the whole loop,
    fitness and random draws included, in one call of
    :func:`planner.kernels.hybrid_minimise` (the same draws, the same arithmetic)."""
    n = x.shape[1]
    ks, coefs = _schedule(p, n)
    lo, hi, vmax2, frame2 = _kernel_boxes(lo3, hi3, vmax, frame)
    x = np.ascontiguousarray(x)
    bits = rng.bit_generator
    state = bits.state
    carry = np.array([state["has_uint32"], state["uinteger"]], dtype=np.int64)
    pcg = _pcg_words(state["state"]["state"], state["state"]["inc"])
    threads = max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS))
    args = (pcg, carry, x, lo, hi, vmax2, frame2, ks, coefs, *kernel_args)
    if threads == 1:
        best_x, best_f, history = hybrid_minimise(*args)
    else:
        before = numba.get_num_threads()  # numba's count is per calling thread
        numba.set_num_threads(threads)
        try:
            best_x, best_f, history = hybrid_minimise_threads(*args)
        finally:
            numba.set_num_threads(before)
    lo_hi = [int(w) for w in pcg]  # the generator as the kernel left it
    state["state"]["state"] = lo_hi[0] | lo_hi[1] << 64
    state["has_uint32"], state["uinteger"] = int(carry[0]), int(carry[1])
    bits.state = state
    return BatchResult(best_x=best_x, best_f=best_f, history=history)


def _pcg_words(state: int, inc: int) -> NDArray:
    """PCG64's 128-bit state and increment as the kernel takes them: (state low,
    state high, inc low, inc high), uint64."""
    mask = (1 << 64) - 1
    words = [state & mask, state >> 64, inc & mask, inc >> 64]
    return np.array(words, dtype=np.uint64)


def _kernel_boxes(
    lo3: NDArray, hi3: NDArray, vmax: NDArray, frame: NDArray | float
) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """The box, velocity limit and GSA frame scale as the kernels take them, (B, D)."""
    b, _, d = lo3.shape
    lo, hi = np.ascontiguousarray(lo3[:, 0]), np.ascontiguousarray(hi3[:, 0])
    vmax2 = np.ascontiguousarray(np.broadcast_to(vmax, (b, 1, d))[:, 0])
    frame2 = np.ascontiguousarray(np.broadcast_to(frame, (b, 1, d))[:, 0], dtype=float)
    return lo, hi, vmax2, frame2


@lru_cache(maxsize=64)
def _schedule(p: Params, n: int) -> tuple[NDArray, NDArray]:
    """Kbest and the coefficients (w_min, w_max, C1, C2, C3, C4, G, ε) of each move
    t = 0 … T − 2 of an ``n``-particle hybrid run: ``(T − 1,)`` and ``(T − 1, 8)``.
    Cached per parameter set; the kernels only read them."""
    iters = int(p.iterations)
    ks, coefs = [], []
    for t in range(iters - 1):
        ks.append(_k_best(p, n, t, iters))
        c1, c2, alpha = _hybrid_schedule(p, t, iters)
        g = _gravity(p, alpha, t, iters)
        coefs.append([p.w_min, p.w_max, c1, c2, p.c3, p.c4, g, p.eps])
    return np.array(ks, dtype=np.int64), np.array(coefs, dtype=float).reshape(-1, 8)


_NO_RAND = np.zeros((1, 1, 1), dtype=np.float32)


def _velocity(
    p: Params,
    x: NDArray,
    v: NDArray,
    fit: NDArray,
    pbest_x: NDArray,
    gbest_x: NDArray,
    t: int,
    iters: int,
    frame: NDArray | float,
    rng: np.random.Generator,
) -> NDArray:
    b, n, d = x.shape
    frac = t / iters
    if p.kind == UpdateRule.PSO:  # Shi & Eberhart: inertia falls linearly, fixed C1 = C2
        r = rng.random((2, b, n, d))
        w = p.w_max - (p.w_max - p.w_min) * frac
        return w * v + p.c1_i * r[0] * (pbest_x - x) + p.c2_i * r[1] * (gbest_x[:, None] - x)
    if p.kind == UpdateRule.GSA:  # Rashedi: v = rand·v + a, G = G0 exp(−α t/T)
        r = rng.random((b, n, d))
        a = _gsa(p, x, fit, t, iters, frame, rng, alpha=p.alpha_max)
        return r * v + a
    use_pso, use_gsa = p.c3 != 0.0, p.c4 != 0.0
    r = rng.random((4, b, n, d))
    total = np.zeros_like(x)
    if use_pso:
        dist = np.linalg.norm(gbest_x[:, None] - x, axis=2)  # (B, N)
        dmax = dist.max(axis=1, keepdims=True)
        w = p.w_min + (p.w_max - p.w_min) * dist / np.where(dmax > 0, dmax, 1.0)
        c1, c2, _ = _hybrid_schedule(p, t, iters)
        v_pso = w[..., None] * v + c1 * r[0] * (pbest_x - x) + c2 * r[1] * (gbest_x[:, None] - x)
        total += p.c3 * r[2] * v_pso
    if use_gsa:
        a = _gsa(p, x, fit, t, iters, frame, rng, alpha=_hybrid_schedule(p, t, iters)[2])
        total += p.c4 * (1.0 - r[2]) * (r[3] * v + a)
    return total


def _gsa(
    p: Params,
    x: NDArray,
    fit: NDArray,
    t: int,
    iters: int,
    frame: NDArray | float,
    rng: np.random.Generator,
    alpha: float,
) -> NDArray:
    b, n, _ = x.shape
    g = _gravity(p, alpha, t, iters)
    k = _k_best(p, n, t, iters)
    rand = rng.random((b, n, k), dtype=np.float32)
    finite = np.isfinite(fit)
    if not finite.all():  # infinite fitness weighs like the worst finite agent
        worst = np.where(finite, fit, -np.inf).max(axis=1, keepdims=True)
        fit = np.where(finite, fit, np.where(np.isfinite(worst), worst, 0.0))
    acc = gsa_acceleration(x * frame, fit, g, k, rand, p.eps)
    return acc / frame


def minimise(
    fitness: Fitness,
    bounds: ArrayLike,
    rng: np.random.Generator,
    params: Params | None = None,
    x0: ArrayLike | None = None,
    jit: bool = True,
) -> Result:
    """Minimise one problem. ``bounds`` is ``(D, 2)`` rows of (low, high); ``fitness``
    maps ``(N, D) -> (N,)``. See :func:`minimise_batch`."""
    bnd = np.asarray(bounds, dtype=float).reshape(-1, 2)
    seeds = None if x0 is None else np.asarray(x0, dtype=float).reshape(1, -1, len(bnd))
    res = minimise_batch(
        lambda xb: np.asarray(fitness(xb[0]), dtype=float)[None, :],
        bnd[:, 0][None],
        bnd[:, 1][None],
        rng,
        params,
        seeds,
        jit,
    )
    return Result(best_x=res.best_x[0], best_f=float(res.best_f[0]), history=res.history[:, 0])
