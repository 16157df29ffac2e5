"""The compiled PCG64 (planner.pcg64) against numpy's generator, and the planner's
swarms run side by side (planner.kernels.hybrid_minimise) against one thread."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from planner import pcg64
from planner.optimizers import _pcg_words


def _words(gen: np.random.Generator) -> np.ndarray:
    st = gen.bit_generator.state
    return _pcg_words(st["state"]["state"], st["state"]["inc"])


def _state(pcg: np.ndarray) -> int:
    return int(pcg[0]) | int(pcg[1]) << 64


@pytest.mark.parametrize("count", [0, 1, 3, 4, 5, 7, 8, 1001, 40_003])
def test_raw_outputs_in_lanes_are_numpys_in_order(count: int) -> None:
    """Four lanes started by jumps give numpy's outputs in order, for counts below,
    at and above the lane count, and leave the generator where numpy's is."""
    gen = np.random.default_rng(2**40 + count)
    gen.random(3)
    pcg = _words(gen)
    out = np.empty(count, dtype=np.uint64)
    pcg64.raw_into(pcg, out)
    want = gen.bit_generator.random_raw(count) if count else np.empty(0, dtype=np.uint64)
    assert np.array_equal(out, want)
    assert _state(pcg) == gen.bit_generator.state["state"]["state"]


@pytest.mark.parametrize("delta", [0, 1, 2, 63, 2**20 + 5, 2**62 + 12345])
def test_advance_is_numpys_advance(delta: int) -> None:
    gen = np.random.default_rng(99)
    pcg = _words(gen)
    lo, hi = pcg64.advance(pcg[0], pcg[1], pcg[2], pcg[3], delta)
    gen.bit_generator.advance(delta)
    assert (int(lo) | int(hi) << 64) == gen.bit_generator.state["state"]["state"]


_RUN = """
import sys
import numpy as np
from khsim.sim.scenario import load_scenario
from planner.step_planner import PlannerConfig, StepPlanner
import numba
sc = load_scenario(sys.argv[1])
pl = StepPlanner(sc, PlannerConfig(threads=2), rng=3)
for _ in range(int(sys.argv[2])):
    pl.pos = pl.plan_step()
np.save(sys.argv[3], pl.pos)
print(numba.config.NUMBA_NUM_THREADS)
"""


@pytest.mark.parametrize(("name", "steps"), [("paper-table1", 6), ("clutter-30x25-s0", 3)])
def test_moves_do_not_depend_on_the_thread_count(tmp_path, name: str, steps: int) -> None:
    """The swarms of a step run side by side on numba's threads (``threads=2``), each
    reading its own draws: a process with one thread (``NUMBA_NUM_THREADS=1``) plans
    the same moves bit for bit as one with two (the same machine, the same code)."""
    out = {}
    for threads in ("1", "2"):
        env = dict(os.environ, NUMBA_NUM_THREADS=threads)
        path = tmp_path / f"pos{threads}.npy"
        run = subprocess.run(
            [sys.executable, "-c", _RUN, name, str(steps), str(path)],
            env=env,
            capture_output=True,
            text=True,
            check=True,
            timeout=300,
        )
        assert run.stdout.split()[-1] == threads
        out[threads] = np.load(path)
    assert np.array_equal(out["1"], out["2"])
    assert not np.array_equal(out["1"], load_starts(name))  # the robots did move


def load_starts(name: str) -> np.ndarray:
    from khsim.sim.scenario import load_scenario

    sc = load_scenario(name)
    return np.array([r.start[:2] for r in sc.robots if r.goal is not None], dtype=float)


def test_threads_must_be_a_positive_integer() -> None:
    from khsim.sim.scenario import load_scenario
    from planner.step_planner import PlannerConfig, StepPlanner

    sc = load_scenario("paper-table1")
    for bad in (0, -1, 1.5):
        with pytest.raises(ValueError, match="threads must be an integer >= 1"):
            StepPlanner(sc, PlannerConfig(threads=bad))


@pytest.mark.parametrize("alg", ["ipso-igsa", "ipso", "igsa"])
def test_threaded_swarms_equal_the_one_thread_run(alg: str) -> None:
    """``minimise_batch(threads=2)`` (the swarms on two threads, where numba has them)
    against one thread on the step problems of a real run: the same best moves and
    history bit for bit, and the generator left in the same state, its buffered
    half-word included (it starts with one buffered)."""
    from khsim.sim.scenario import load_scenario
    from planner.fitness import StepFitness
    from planner.optimizers import minimise_batch, params_for
    from planner.step_planner import PlannerConfig, StepPlanner

    pl = StepPlanner(load_scenario("paper-table1"), PlannerConfig(), rng=4)
    p = params_for(alg)
    for step in range(3):
        idx = np.flatnonzero(pl._active())
        planned = pl.pos + np.array([rb.last_move for rb in pl.robots])
        pb = pl._problem(idx, np.stack([pl.pos, planned], axis=1))
        fit = StepFitness(pb)
        lo, hi = pb.centres - pb.step[:, None], pb.centres + pb.step[:, None]
        gens = [np.random.default_rng(step), np.random.default_rng(step)]
        for g in gens:
            g.random(1, dtype=np.float32)
        one, two = (
            minimise_batch(fit, lo, hi, g, p, x0=pb.centres[:, None], threads=t)
            for g, t in zip(gens, (1, 2), strict=True)
        )
        assert np.array_equal(one.best_x, two.best_x)
        assert np.array_equal(one.history, two.history)
        assert gens[0].bit_generator.state == gens[1].bit_generator.state
        pl.pos = pl.plan_step()
