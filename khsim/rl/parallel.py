"""The multi-robot PettingZoo ``ParallelEnv``: every robot of a scenario to its goal.

``khsim.rl.parallel_env()`` is the paper's map with its six robots (``paper-table1``);
``parallel_env(scenario="clutter-10x5-s3")`` any scenario with goals, one agent per
robot; ``parallel_env(clutter=(10, 5))`` a new random clutter map of the Table 8 kind
(``khsim.sim.scenario.clutter``: 10 obstacles, 5 robots) at every reset, drawn from the
reset's seed. Each agent has the goal task's observation and reward
(:mod:`khsim.rl.tasks`); an agent that reaches its goal or touches anything (a wall, an
obstacle, another robot) is done and stays where it is, stopped.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from pettingzoo import ParallelEnv

from khsim.rl.envs import DEFAULT_SCENARIO, RENDER_SIZE, spaces
from khsim.rl.episodes import EnvError, Episodes, OwnsWorld, Randomisation, check_options
from khsim.sim.scenario import MAX_CLUTTER_OBSTACLES, MAX_CLUTTER_ROBOTS, Scenario, load_scenario


def agent_name(i: int) -> str:
    return f"robot_{i}"


class KheperaParallelEnv(OwnsWorld, ParallelEnv):
    """Robots of ``scenario`` (or random ``clutter=(obstacles, robots)`` maps) to their
    goals; options as :class:`khsim.rl.envs.KheperaEnv` (``random_start`` default off;
    ``record`` and ``sinks`` record the table and all its robots, not with ``clutter``)."""

    metadata = {"name": "khsim_goal_v0", "render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        scenario: str | Scenario = DEFAULT_SCENARIO,
        *,
        clutter: tuple[int, int] | None = None,
        control_period: float = 0.1,
        max_speed_mm_s: float = 200.0,
        max_steps: int = 600,
        ir_gain: float = 0.0,
        ir_noise: float = 0.0,
        wheel_error: float = 0.0,
        random_start: bool = False,
        render_mode: str | None = None,
        record: str | None = None,
        sinks: tuple = (),
    ) -> None:
        check_options("goal", control_period, max_speed_mm_s, max_steps)
        if render_mode not in (None, "rgb_array"):
            raise EnvError(f"render_mode must be None or 'rgb_array', not {render_mode!r}")
        self.clutter = None if clutter is None else _check_clutter(clutter)
        if self.clutter is None:
            table = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
            self.table: Scenario | None = table
            count = len(table.robots)
        else:
            self.table = None
            count = self.clutter[1]
        if count < 1:
            raise EnvError("the scenario has no robots: nothing to learn")
        self.randomise = Randomisation(ir_gain, ir_noise, wheel_error, random_start).check()
        self.options = dict(
            control_period=control_period,
            max_speed_mm_s=max_speed_mm_s,
            max_steps=max_steps,
            randomise=self.randomise,
        )
        self.render_mode = render_mode
        self.possible_agents = [agent_name(i) for i in range(count)]
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        obs, act = spaces("goal", max_speed_mm_s)
        self._obs_space = {a: obs for a in self.possible_agents}
        self._act_space = {a: act for a in self.possible_agents}
        self.episodes: Episodes | None = None
        self._world_table: Scenario | None = None
        self._renderer: Any = None
        self._rng = np.random.default_rng()
        self._recorder: Any = None
        if record is not None or sinks:
            if self.table is None:
                raise EnvError("record= and sinks= need one map all along: not with clutter")
            from khsim.rl.record import EpisodeRecorder

            self._recorder = EpisodeRecorder(record, self.table, None, control_period, sinks)

    def observation_space(self, agent: str):
        return self._obs_space[agent]

    def action_space(self, agent: str):
        return self._act_space[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if seed is not None or self.episodes is None or self.clutter is not None:
            self._build(int(self._rng.integers(2**31)))
        ep = self.episodes
        obs = ep.reset(np.arange(ep.n), self._rng)
        self.agents = list(self.possible_agents)
        if self._recorder is not None:
            self._recorder.attach(ep.arena)
            self._recorder.start(range(ep.n))
        return self._by_agent(obs), {a: {} for a in self.agents}

    def step(self, actions: dict[str, NDArray]):
        if self.episodes is None:
            raise EnvError("call reset() before step()")
        ep = self.episodes
        index = self._index
        act = np.zeros((ep.n, 2))
        for a, value in actions.items():
            act[index[a]] = np.asarray(value, dtype=float).reshape(2)
        obs, rew, term, trunc = ep.step(act)
        if self._recorder is not None:
            self._recorder.step()
            self._recorder.ended(ep, term, trunc)
        live = list(self.agents)
        idx = [index[a] for a in live]
        rew_, term_, trunc_, active = (
            rew.tolist(),
            term.tolist(),
            trunc.tolist(),
            ep.active.tolist(),
        )
        out = (
            {a: obs[i] for a, i in zip(live, idx, strict=True)},
            {a: rew_[i] for a, i in zip(live, idx, strict=True)},
            {a: term_[i] for a, i in zip(live, idx, strict=True)},
            {a: trunc_[i] for a, i in zip(live, idx, strict=True)},
            {a: {} for a in live},
        )
        self.agents = [a for a, i in zip(live, idx, strict=True) if active[i]]
        return out

    def render(self):
        if self.render_mode != "rgb_array" or self.episodes is None:
            return None
        from khsim.sinks.render.frame import Frame
        from khsim.sinks.render.topdown import TopDownRenderer

        ep = self.episodes
        if self._renderer is None or self._renderer.scenario is not self._world_table:
            self._renderer = TopDownRenderer(self._world_table, *RENDER_SIZE, show_legend=False)
        steps = int(ep.steps.max())
        frame = Frame(
            time=steps * ep.arena.control_period,
            step=steps * ep.arena.ticks,
            poses=ep.arena.poses(),
            goals=ep.goals.copy(),
            proximity=ep.prox.copy(),
        )
        return self._renderer.render(frame)[:, :, ::-1].copy()

    def close(self) -> None:
        self._close_all()

    def _build(self, world_seed: int) -> None:
        self._close_world()
        if self.clutter is not None:
            from khsim.sim.scenario.clutter import random_clutter

            table = random_clutter(*self.clutter, seed=world_seed)
        else:
            table = self.table
        self._world_table = table
        self.episodes = Episodes("goal", [table], world_seed, **self.options)

    def _by_agent(self, obs: NDArray) -> dict[str, NDArray]:
        return {a: obs[i] for i, a in enumerate(self.possible_agents)}


def _check_clutter(clutter: tuple[int, int]) -> tuple[int, int]:
    try:
        obstacles, robots = (int(v) for v in clutter)
    except (TypeError, ValueError):
        raise EnvError(f"clutter must be (obstacles, robots), not {clutter!r}") from None
    if not (0 <= obstacles <= MAX_CLUTTER_OBSTACLES and 1 <= robots <= MAX_CLUTTER_ROBOTS):
        raise EnvError(
            f"clutter must be 0..{MAX_CLUTTER_OBSTACLES} obstacles and "
            f"1..{MAX_CLUTTER_ROBOTS} robots, not {clutter!r}"
        )
    return obstacles, robots
