"""SoFGAN's predictions in the observation: the predictor fed every step, its samples for the observed
people, relative to the robot."""
import numpy as np
import pytest

pytest.importorskip("torch")

from learned.envs.env import CrowdNavEnv  # noqa: E402


def test_predictions_follow_the_people_the_robot_observes():
    env = CrowdNavEnv(humans=3, predictions=4)
    obs, _ = env.reset(seed=0)
    assert obs["predictions"].shape == (3, 4, 12, 2) and not obs["predictions"].any()  # one observation: none
    for _ in range(4):  # 1 s: the 0.4 s grid has its second and third points
        obs, *_ = env.step(np.zeros(2, np.float32))
    pred = obs["predictions"]
    assert env.observation_space.contains(obs) and pred.any()
    # each row's samples start near that person (relative to the robot) and move on from there
    first = pred[:, :, 0]
    person = obs["humans"][:, None, :2]
    assert np.all(np.hypot(*(first - person).transpose(2, 0, 1)) < 1.0)
    moved = np.hypot(*(pred[:, :, -1] - person).transpose(2, 0, 1))  # [people, samples] m in 4.8 s
    assert np.all(np.median(moved, axis=1) > 1.0)  # they walk at 1 m/s; a sample may stop early


def test_predictions_are_seeded_by_the_episode():
    def last(seed):
        env = CrowdNavEnv(humans=2, predictions=2)
        env.reset(seed=seed)
        for _ in range(4):
            obs, *_ = env.step(np.zeros(2, np.float32))
        return obs["predictions"]

    assert np.array_equal(last(1), last(1)) and not np.array_equal(last(1), last(2))
