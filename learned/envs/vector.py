"""`CrowdNavVectorEnv`: B crowd-navigation environments stepped in one engine call, a native
`gymnasium.vector.VectorEnv`.

The B episodes are independent worlds of one `sfm.step` (`learned.envs.crowd`), so a batch costs about one
large step instead of B small ones. It behaves as Gymnasium's ``SyncVectorEnv`` of B `CrowdNavEnv`
(tests/envs/test_vector.py compares them step by step): ``reset(seed=s)`` seeds environment i with ``s + i``
(or takes a list of seeds), ``options={"reset_mask": mask}`` resets only the environments ``mask`` [B] selects
(as Gymnasium's own vector envs), autoreset is Gymnasium's default ``next-step`` mode (the step after an episode
ended resets that environment, ignores its action and returns reward 0), and ``info`` holds each metric as
an array ``[B]`` with its ``_name`` mask.
"""
from __future__ import annotations

from typing import Any, Sequence

import gymnasium
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from learned.envs.episodes import EnvConfig, Episodes, check_render_mode, positive_count
from learned.envs.render import draw


class CrowdNavVectorEnv(VectorEnv):
    """``num_envs`` `CrowdNavEnv` episodes of one configuration in one engine call.

    Args:
        num_envs: B.
        render_mode: None or ``"rgb_array"`` (``render()`` returns a tuple of the B frames).
        **config: `EnvConfig` fields.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, **config: Any) -> None:
        self.num_envs = positive_count("num_envs", num_envs)
        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        self.config = EnvConfig(**config)
        self.episodes = Episodes(self.config, self.num_envs, 1)
        self.single_observation_space = self.episodes.observation_space
        self.single_action_space = self.episodes.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = {**self.metadata, "render_fps": max(1, round(1.0 / self.config.dt))}
        self._rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        self._autoreset = np.zeros(self.num_envs, bool)
        self._started = False

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict | None = None
              ) -> tuple[dict, dict]:
        if seed is None:
            seeds: list = [None] * self.num_envs
        elif isinstance(seed, int | np.integer):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"reset got {len(seeds)} seeds for {self.num_envs} environments")
        mask = np.ones(self.num_envs, bool)
        if options and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"])
            if mask.shape != (self.num_envs,) or mask.dtype != bool:
                raise ValueError(f"reset_mask must be a bool array of shape ({self.num_envs},), got "
                                 f"{mask.dtype} {mask.shape}")
            if not self._started and not mask.all():
                raise gymnasium.error.ResetNeeded("the first reset must reset every environment")
        which = np.flatnonzero(mask)
        for i in which:
            if seeds[i] is not None or not self._started:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
        self.episodes.reset(which, [self._rngs[i] for i in which])
        self._autoreset[which] = False
        self._started = True
        return self._observation(), self._infos()

    def step(self, actions) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray, dict]:
        if not self._started:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        a = self.episodes.check_actions(actions, (self.num_envs,))
        reward, terminated, truncated = self.episodes.step(a[:, None])
        reward, terminated = reward[:, 0], terminated[:, 0]
        truncated = truncated & ~terminated
        again = np.flatnonzero(self._autoreset)
        if len(again):  # next-step autoreset: these ended last step; their step above was a no-op
            self.episodes.reset(again, [self._rngs[i] for i in again])
            reward[again] = 0.0
            terminated[again] = False
            truncated[again] = False
        self._autoreset = terminated | truncated
        return self._observation(), reward.astype(np.float64), terminated, truncated, self._infos()

    def render(self) -> tuple | None:
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode: make the env with render_mode='rgb_array'")
            return None
        return tuple(draw(self.episodes, w) for w in range(self.num_envs))

    def _observation(self) -> dict:
        return {k: v[:, 0] for k, v in self.episodes.observe().items()}

    def _infos(self) -> dict:
        infos = {}
        every = np.ones(self.num_envs, bool)
        for k, v in self.episodes.infos().items():
            infos[k] = v[:, 0]
            infos["_" + k] = every
        return infos
