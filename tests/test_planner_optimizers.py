"""The swarm optimisers on the classic benchmark functions, and their invariants."""

from __future__ import annotations

import numpy as np
import pytest

from planner.names import OPTIMISERS
from planner.optimizers import (
    Params,
    gsa_acceleration,
    minimise,
    minimise_batch,
    params_for,
)


def sphere(x: np.ndarray) -> np.ndarray:
    return (x**2).sum(-1)


def rastrigin(x: np.ndarray) -> np.ndarray:
    return 10 * x.shape[-1] + (x**2 - 10 * np.cos(2 * np.pi * x)).sum(-1)


def rosenbrock(x: np.ndarray) -> np.ndarray:
    return (100 * (x[..., 1:] - x[..., :-1] ** 2) ** 2 + (1 - x[..., :-1]) ** 2).sum(-1)


def ackley(x: np.ndarray) -> np.ndarray:
    d = x.shape[-1]
    return (
        -20 * np.exp(-0.2 * np.sqrt((x**2).sum(-1) / d))
        - np.exp(np.cos(2 * np.pi * x).sum(-1) / d)
        + 20
        + np.e
    )


FUNCTIONS = {
    "sphere": (sphere, 100.0),
    "rastrigin": (rastrigin, 5.12),
    "rosenbrock": (rosenbrock, 30.0),
    "ackley": (ackley, 32.0),
}


def run(alg: str, name: str, dim: int, iters: int, seed: int = 1) -> float:
    f, b = FUNCTIONS[name]
    res = minimise(
        f, [(-b, b)] * dim, np.random.default_rng(seed), params_for(alg, iterations=iters)
    )
    return res.best_f


# 2-D: every algorithm reaches the known optimum 0 of all four functions.
TOL_2D = {"sphere": 1e-3, "rastrigin": 1e-2, "rosenbrock": 0.1, "ackley": 0.05}


@pytest.mark.parametrize("alg", OPTIMISERS)
@pytest.mark.parametrize("name", list(FUNCTIONS))
def test_2d_converges_to_the_known_optimum(alg: str, name: str) -> None:
    tol = 1.0 if (alg, name) == ("ipso", "rosenbrock") else TOL_2D[name]  # IPSO stalls early
    assert run(alg, name, 2, 200) < tol


# 30-D, 1000 iterations: Sphere to ~0 (it starts near 1e5); on the hard ones a bound well
# below the start (Rosenbrock's valley and Rastrigin's ripples are not solved by any swarm
# in this budget). The paper's IPSO (C4 = 0, C3 = 0.5) converges prematurely in 30-D, which
# is part of why the hybrid exists: it only has to improve by orders of magnitude.
TOL_30D = {
    "ipso-igsa": {"sphere": 0.05, "rastrigin": 60, "rosenbrock": 100, "ackley": 0.5},
    "igsa": {"sphere": 0.05, "rastrigin": 60, "rosenbrock": 100, "ackley": 0.5},
    "pso": {"sphere": 1e-2, "rastrigin": 120, "rosenbrock": 200, "ackley": 0.5},
    "gsa": {"sphere": 1e-6, "rastrigin": 60, "rosenbrock": 100, "ackley": 1e-3},
    "ipso": {"sphere": 1e4, "rastrigin": 250, "rosenbrock": 1e7, "ackley": 15},
}


@pytest.mark.parametrize("alg", OPTIMISERS)
@pytest.mark.parametrize("name", list(FUNCTIONS))
def test_30d_converges(alg: str, name: str) -> None:
    assert run(alg, name, 30, 1000) < TOL_30D[alg][name]


def test_30d_sphere_start_is_far_from_the_optimum() -> None:
    """The 30-D bounds above are meaningful: one iteration is nowhere near them."""
    assert run("ipso-igsa", "sphere", 30, 1) > 1e4


@pytest.mark.parametrize("alg", OPTIMISERS)
def test_bounds_respected_and_best_never_worsens(alg: str) -> None:
    lo, hi = np.array([2.0, -1.0, 0.0]), np.array([3.0, 4.0, 0.5])
    seen: list[np.ndarray] = []

    def f(x: np.ndarray) -> np.ndarray:
        seen.append(x.copy())
        return sphere(x + 10.0)  # optimum far outside the box: pushes on the lower bounds

    res = minimise(f, np.stack([lo, hi], axis=1), np.random.default_rng(3), params_for(alg))
    pts = np.concatenate(seen)
    assert np.all(pts >= lo) and np.all(pts <= hi)
    assert np.all(np.diff(res.history) <= 0)
    assert res.best_f <= res.history[0] and np.all(res.best_x >= lo) and np.all(res.best_x <= hi)
    assert res.best_f == pytest.approx(sphere(res.best_x + 10.0))
    assert len(res.history) == params_for(alg).iterations


@pytest.mark.parametrize("alg", OPTIMISERS)
def test_seed_reproducibility(alg: str) -> None:
    f, b = FUNCTIONS["rastrigin"]
    a = minimise(f, [(-b, b)] * 5, np.random.default_rng(42), params_for(alg))
    c = minimise(f, [(-b, b)] * 5, np.random.default_rng(42), params_for(alg))
    d = minimise(f, [(-b, b)] * 5, np.random.default_rng(43), params_for(alg))
    np.testing.assert_array_equal(a.best_x, c.best_x)
    np.testing.assert_array_equal(a.history, c.history)
    assert not np.array_equal(a.best_x, d.best_x)


@pytest.mark.parametrize("alg", OPTIMISERS)
def test_all_equal_fitness_is_finite_and_stays_in_bounds(alg: str) -> None:
    res = minimise(
        lambda x: np.zeros(len(x)), [(-1, 1), (-1, 1)], np.random.default_rng(0), params_for(alg)
    )
    assert res.best_f == 0.0
    assert np.all(np.isfinite(res.best_x)) and np.all(np.abs(res.best_x) <= 1)


@pytest.mark.parametrize("alg", OPTIMISERS)
def test_infinite_and_nan_fitness_are_survivable(alg: str) -> None:
    def f(x: np.ndarray) -> np.ndarray:
        out = sphere(x)
        out[x[:, 0] > 0] = np.inf
        out[x[:, 1] > 0.5] = np.nan
        return out

    res = minimise(f, [(-1, 1), (-1, 1)], np.random.default_rng(0), params_for(alg))
    assert np.isfinite(res.best_f) and res.best_x[0] <= 0 and res.best_x[1] <= 0.5


def test_degenerate_box_and_single_particle() -> None:
    res = minimise(sphere, [(1, 1), (-2, 3)], np.random.default_rng(0), Params(n_particles=1))
    assert res.best_x[0] == 1.0 and -2 <= res.best_x[1] <= 3
    with pytest.raises(ValueError):
        minimise(sphere, [(1, 0)], np.random.default_rng(0))
    with pytest.raises(ValueError):
        params_for("nope")


def test_batch_solves_independent_problems_at_once() -> None:
    """Each row of the batch has its own box and optimum; results match the optima."""
    targets = np.array([[1.0, 2.0], [-3.0, 0.5], [0.0, -4.0], [2.5, 2.5]])

    def f(x: np.ndarray) -> np.ndarray:  # (B, N, D) -> (B, N)
        return ((x - targets[:, None, :]) ** 2).sum(-1)

    res = minimise_batch(f, targets - 1.0, targets + 2.0, np.random.default_rng(5))
    np.testing.assert_allclose(res.best_x, targets, atol=1e-2)
    assert res.history.shape == (30, 4)


def test_seeded_particles_are_used() -> None:
    """A seed at the optimum is found in the first iteration."""
    res = minimise(
        sphere, [(-5, 5), (-5, 5)], np.random.default_rng(0), params_for("igsa"), x0=[[0.0, 0.0]]
    )
    assert res.history[0] == 0.0 and np.all(res.best_x == 0.0)


def test_switches_select_the_halves() -> None:
    """C4 = 0 never draws the GSA forces; C3 = 0 never uses the PSO terms (same code)."""
    assert params_for("ipso").c4 == 0.0 and params_for("ipso").c3 == 0.5
    assert params_for("igsa").c3 == 0.0 and params_for("igsa").c4 == 0.5
    # With C3 = 0 the result does not depend on the PSO coefficients at all ...
    f, b = FUNCTIONS["ackley"]
    a = minimise(f, [(-b, b)] * 2, np.random.default_rng(1), params_for("igsa"))
    c = minimise(f, [(-b, b)] * 2, np.random.default_rng(1), params_for("igsa", c1_i=9, c2_f=9))
    np.testing.assert_array_equal(a.best_x, c.best_x)
    # ... and with C4 = 0 not on G0.
    a = minimise(f, [(-b, b)] * 2, np.random.default_rng(1), params_for("ipso"))
    c = minimise(f, [(-b, b)] * 2, np.random.default_rng(1), params_for("ipso", g0=1e6))
    np.testing.assert_array_equal(a.best_x, c.best_x)


def test_gsa_acceleration_points_at_the_heavy_agent() -> None:
    """Two agents: only the better one attracts (Kbest = 1), the best feels no force."""
    x = np.array([[[0.0, 0.0], [3.0, 4.0]]])
    fit = np.array([[0.0, 1.0]])  # agent 0 is best: mass 1, agent 1 mass 0
    acc = gsa_acceleration(x, fit, g=2.0, k=1, rand=np.ones((1, 2, 2)), eps=1e-12)
    np.testing.assert_allclose(acc[0, 0], [0.0, 0.0])
    np.testing.assert_allclose(acc[0, 1], 2.0 * np.array([-3.0, -4.0]) / 5.0)
    # All-equal fitness: equal masses 1/2, both pulled toward each other.
    acc = gsa_acceleration(x, np.zeros((1, 2)), g=1.0, k=2, rand=np.ones((1, 2, 2)), eps=1e-12)
    np.testing.assert_allclose(acc[0, 0], 0.5 * np.array([3.0, 4.0]) / 5.0)
    np.testing.assert_allclose(acc[0, 1], -acc[0, 0])
