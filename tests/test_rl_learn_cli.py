"""``khsim learn``: the command line of evolution, PPO and the sim-to-serial gap."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from khsim.cli import main


@pytest.mark.slow
def test_evolve_saves_a_policy_that_loads_and_refuses_to_replace_it(tmp_path: Path, capsys) -> None:
    from khsim.rl.policy import MLPPolicy

    out = tmp_path / "avoid.npz"
    args = ["learn", "evolve", "--out", str(out), "--generations", "2", "--popsize", "4"]
    assert main([*args, "--episodes", "1", "--seconds", "1"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["generation"] for r in lines[:-1]] == [0, 1]
    assert lines[-1] == {"saved": str(out)}
    assert MLPPolicy.load(out).act(np.zeros(18)).shape == (2,)  # the avoidance task
    before = out.read_bytes()
    assert main([*args, "--episodes", "1", "--seconds", "1"]) == 2
    assert "exists (pass --overwrite" in capsys.readouterr().err
    assert out.read_bytes() == before


@pytest.mark.parametrize(
    "argv",
    [
        ["learn", "evolve", "--out", "x.npz", "--popsize", "1"],
        ["learn", "gap", "p.npz", "--starts", "0"],
        ["learn", "ppo", "--out", "x.npz", "--envs", "0"],
        ["learn"],
    ],
)
def test_nonsense_is_a_usage_error(argv: list[str], capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "error:" in capsys.readouterr().err
