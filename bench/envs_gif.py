"""The README's picture of the environments: an episode of ``sofgan/CircleCrossing-v0`` and one of
``sofgan/Zara1-v0`` (10 recorded people) with the engine's social force robot
(`learned.envs.policies.social_force`), side by side, written with `learned.envs.render.write_gif` to
``docs/envs.gif``. Each is the first seed (0, 1, ...) whose episode the robot finishes: an illustration,
not a sample (the robot's rates are bench/results/envs_ppo's).

    python -m bench.envs_gif
"""
from __future__ import annotations

import numpy as np

from bench._common import ROOT


def episode(env_id: str, policy, max_steps: int = 160) -> list[np.ndarray]:
    """The frames of the first seed's episode that ``policy`` finishes."""
    import gymnasium

    env = gymnasium.make(env_id, render_mode="rgb_array")
    for seed in range(100):
        obs, _ = env.reset(seed=seed)
        frames = [env.render()]
        for _ in range(max_steps):
            obs, _, term, trunc, info = env.step(policy(obs))
            frames.append(env.render())
            if term or trunc:
                break
        print(f"{env_id} seed {seed}: success {info['success']}, collision {info['collision']}, "
              f"time {info['time']:.2f} s, closest gap {info['min_distance']:.2f} m")
        if info["success"]:
            return frames
    raise RuntimeError(f"no episode of {env_id} finished in 100 seeds")


def main() -> None:
    from PIL import Image

    import learned.envs  # noqa: F401  (registers the ids)
    from learned.envs import policies
    from learned.envs.render import write_gif

    left = episode("sofgan/CircleCrossing-v0", policies.social_force)
    right = episode("sofgan/Zara1-v0", policies.social_force)
    height = 300

    def fit(f):
        img = Image.fromarray(f)
        return np.asarray(img.resize((round(img.width * height / img.height), height)))
    n = max(len(left), len(right))
    frames = [np.concatenate([fit(left[min(i, len(left) - 1)]), fit(right[min(i, len(right) - 1)])], 1)
              for i in range(n)]
    path = write_gif(frames, ROOT / "docs" / "envs.gif", fps=8)
    print(f"wrote {path.relative_to(ROOT)} ({n} frames)")


if __name__ == "__main__":
    main()
