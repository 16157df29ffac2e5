"""Same scenario, seed and commands: bit-identical state in two separate processes."""

from __future__ import annotations

import subprocess
import sys

SCRIPT = r"""
import hashlib, sys
import numpy as np
from khsim.clutter import random_clutter
from khsim.simulation import Simulation
from khsim.wander import Wanderer

seed = int(sys.argv[1])
sim = Simulation(random_clutter(6, 8, seed=2), seed=seed, slip_std=0.02)
sim.add_tick_callback(Wanderer(sim))
h = hashlib.sha256()
for _ in range(15):
    sim.step(0.1)
    h.update(sim.poses().tobytes())
    h.update(sim.proximity_array().tobytes())
    h.update(sim.ambient_array().tobytes())
    h.update(np.array([r.encoders for r in sim.robots]).tobytes())
print(h.hexdigest(), sim.poses()[0].tolist())
sim.close()
"""


def run(seed: int) -> str:
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(seed)],
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    return out.stdout.strip().splitlines()[-1]


def test_two_processes_with_the_same_seed_give_identical_state():
    first, second = run(7), run(7)
    assert first == second
    assert run(8).split()[0] != first.split()[0]  # the seed matters
