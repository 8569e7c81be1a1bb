"""A real client: stable-baselines3's PPO trains on the circle crossing, is saved and reloaded, and its
episodes end with the metrics in ``info``."""
import gymnasium
import numpy as np
import pytest

import learned.envs  # noqa: F401  (registers the ids)

sb3 = pytest.importorskip("stable_baselines3")


def test_ppo_trains_saves_reloads_and_reports_the_episode_metrics(tmp_path):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env
    from stable_baselines3.common.env_util import make_vec_env

    sb3_check_env(gymnasium.make("sofgan/CircleCrossing-v0").unwrapped)
    venv = make_vec_env(lambda: gymnasium.make("sofgan/CircleCrossing-v0"), n_envs=2, seed=0)
    model = sb3.PPO("MultiInputPolicy", venv, n_steps=256, batch_size=64, n_epochs=2, seed=0, device="cpu")
    model.learn(2048)
    assert model.num_timesteps >= 2048
    model.save(tmp_path / "ppo")
    again = sb3.PPO.load(tmp_path / "ppo", device="cpu")
    env = gymnasium.make("sofgan/CircleCrossing-v0")
    obs, _ = env.reset(seed=3)
    a1 = model.predict(obs, deterministic=True)[0]
    assert np.array_equal(a1, again.predict(obs, deterministic=True)[0])
    for _ in range(200):
        obs, reward, term, trunc, info = env.step(again.predict(obs, deterministic=True)[0])
        if term or trunc:
            break
    assert term or trunc
    assert info["success"] + info["collision"] + info["timeout"] == 1
    assert info["time"] > 0 and info["path_length"] >= 0 and np.isfinite(info["intrusion_fraction"])
