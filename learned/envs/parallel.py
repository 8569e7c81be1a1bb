"""`CrowdNavParallelEnv`: several robots in one crowd, a PettingZoo ``ParallelEnv``.

Agents ``robot_0 .. robot_{R-1}`` share one world of `learned.envs.episodes` (observations, rewards and
metrics as in the single-robot environment; each robot's ``humans`` table holds the other robots too, marked
in its last column). A robot that arrives or collides leaves ``agents`` and stands where it stopped; the
episode ends for everyone at the time limit or when no robot is left. A live robot that gets no action in a
step stands still in it.
"""
from __future__ import annotations

import functools
from typing import Any

import gymnasium
import numpy as np
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from learned.envs.episodes import EnvConfig, Episodes, check_render_mode, positive_count
from learned.envs.render import draw


class CrowdNavParallelEnv(ParallelEnv):
    """``robots`` robots crossing one crowd.

    Args:
        robots: R.
        render_mode: None or ``"rgb_array"``.
        **config: `EnvConfig` fields.
    """

    metadata = {"name": "sofgan_crowdnav_v0", "render_modes": ["rgb_array"], "render_fps": 4,
                "is_parallelizable": True}

    def __init__(self, robots: int = 2, render_mode: str | None = None, **config: Any) -> None:
        robots = positive_count("robots", robots)
        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        self.config = EnvConfig(**config)
        self.episodes = Episodes(self.config, 1, robots)
        self.possible_agents = [f"robot_{i}" for i in range(robots)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._rng = seeding.np_random(None)[0]
        self._started = False

    @functools.lru_cache(maxsize=None)  # noqa: B019  (PettingZoo's documented pattern: one space per agent)
    def observation_space(self, agent: str) -> gymnasium.Space:
        self._check_agent(agent)
        return self.episodes.observation_space

    @functools.lru_cache(maxsize=None)  # noqa: B019
    def action_space(self, agent: str) -> gymnasium.Space:
        self._check_agent(agent)
        return self.episodes.action_space

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None or not self._started:
            self._rng = seeding.np_random(seed)[0]
        self.episodes.reset(np.array([0]), [self._rng])
        self.agents = list(self.possible_agents)
        self._started = True
        return self._observations(self.agents), self._infos(self.agents)

    def step(self, actions: dict) -> tuple[dict, dict, dict, dict, dict]:
        if not self._started or not self.agents:
            raise gymnasium.error.ResetNeeded("call reset() before step(): the episode has not started or has ended")
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict of agent name to action, got {type(actions).__name__}")
        unknown = set(actions) - set(self.agents)
        if unknown:
            raise ValueError(f"actions for agents not in the episode: {sorted(unknown)} (live: {self.agents})")
        R = len(self.possible_agents)
        if self.config.actions == "discrete":
            full = np.zeros((1, R), np.int64)
        else:
            full = np.zeros((1, R, 2))
        for agent, action in actions.items():
            full[0, self._index[agent]] = self.episodes.check_actions(action, ())
        reward, terminated, truncated = self.episodes.step(full)
        live = list(self.agents)
        obs = self._observations(live)
        rewards = {a: float(reward[0, self._index[a]]) for a in live}
        terms = {a: bool(terminated[0, self._index[a]]) for a in live}
        truncs = {a: bool(truncated[0]) and not terms[a] for a in live}
        infos = self._infos(live)
        self.agents = [a for a in live if not (terms[a] or truncs[a])]
        return obs, rewards, terms, truncs, infos

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode: make the env with render_mode='rgb_array'")
            return None
        return draw(self.episodes, 0)

    def close(self) -> None:
        pass

    def _check_agent(self, agent: str) -> None:
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; the agents are {self.possible_agents}")

    def _observations(self, agents: list[str]) -> dict:
        obs = self.episodes.observe()
        return {a: {k: v[0, self._index[a]] for k, v in obs.items()} for a in agents}

    def _infos(self, agents: list[str]) -> dict:
        return {a: self.episodes.info(0, self._index[a]) for a in agents}
