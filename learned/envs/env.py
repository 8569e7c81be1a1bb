"""`CrowdNavEnv`: one robot in one crowd, a `gymnasium.Env` (the spaces, reward and metrics of
`learned.envs.episodes`)."""
from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from learned.envs.episodes import EnvConfig, Episodes, check_render_mode
from learned.envs.render import draw


class CrowdNavEnv(gymnasium.Env):
    """A robot crossing a crowd of the engine's humans (`learned.envs.episodes` documents the observation,
    reward and ``info``).

    Args:
        render_mode: None, ``"rgb_array"`` (``render()`` returns the frame) or ``"human"`` (a matplotlib
            window, drawn every step).
        **config: `EnvConfig` fields (``scenario``, ``humans``, ``kinematics``, ``actions``, ...).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 4}

    def __init__(self, render_mode: str | None = None, **config: Any) -> None:
        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        self.config = EnvConfig(**config)
        self.episodes = Episodes(self.config, 1, 1)
        self.observation_space = self.episodes.observation_space
        self.action_space = self.episodes.action_space
        self.metadata = {**self.metadata, "render_fps": max(1, round(1.0 / self.config.dt))}
        self._needs_reset = True
        self._window = None
        self._last_obs: dict | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        self.episodes.reset(np.array([0]), [self.np_random])
        self._needs_reset = False
        return self._observation(), self._info()

    def step(self, action) -> tuple[dict, float, bool, bool, dict]:
        if self._needs_reset:
            raise gymnasium.error.ResetNeeded("call reset() before step(): the episode has not started or has "
                                              "ended (terminated or truncated)")
        a = self.episodes.check_actions(action, ())
        reward, terminated, truncated = self.episodes.step(a[None, None])
        term, trunc = bool(terminated[0, 0]), bool(truncated[0]) and not bool(terminated[0, 0])
        self._needs_reset = term or trunc
        obs = self._observation()
        if self.render_mode == "human":
            self.render()
        return obs, float(reward[0, 0]), term, trunc, self._info()

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode: make the env with render_mode='rgb_array'")
            return None
        preds = self._last_obs.get("predictions") if self._last_obs else None
        frame = draw(self.episodes, 0, None if preds is None else preds[None])
        if self.render_mode == "rgb_array":
            return frame
        import matplotlib.pyplot as plt

        if self._window is None:
            plt.ion()
            self._window = plt.figure()
            self._image = self._window.add_subplot().imshow(frame)
            self._window.axes[0].set_axis_off()
        else:
            self._image.set_data(frame)
        plt.pause(1.0 / self.metadata["render_fps"])
        return None

    def close(self) -> None:
        if self._window is not None:
            import matplotlib.pyplot as plt

            plt.close(self._window)
            self._window = None

    def _observation(self) -> dict:
        obs = self.episodes.observe()
        self._last_obs = {k: v[0, 0] for k, v in obs.items()}
        return dict(self._last_obs)

    def _info(self) -> dict:
        return self.episodes.info(0, 0)
