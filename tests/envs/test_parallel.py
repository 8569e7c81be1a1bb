"""Several robots in one crowd through PettingZoo's own API test."""
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from learned.envs.parallel import CrowdNavParallelEnv


@pytest.mark.parametrize("kwargs", [{}, {"scenario": "pillar_room", "humans": 8, "actions": "discrete"}])
def test_pettingzoos_parallel_api_test_passes(kwargs):
    parallel_api_test(CrowdNavParallelEnv(robots=3, **kwargs), num_cycles=200)


def test_robots_see_each_other_and_leave_when_they_are_done():
    env = CrowdNavParallelEnv(robots=2, humans=0)
    obs, infos = env.reset(seed=0)
    # with no humans the only other is the other robot, marked as one, at its true offset
    c = env.episodes.crowds
    row = obs["robot_0"]["humans"][0]
    assert row[6] == 1.0 and np.allclose(row[:2], c.robot_pos[0, 1] - c.robot_pos[0, 0], atol=1e-6)
    # robot_0 drives to its goal; robot_1 stands: robot_0 leaves the agents when it arrives
    for _ in range(60):
        goal = obs["robot_0"]["robot"][:2] if "robot_0" in obs else np.zeros(2)
        acts = {a: (goal / max(np.hypot(*goal), 1e-9) if a == "robot_0" else np.zeros(2)) for a in env.agents}
        obs, rewards, terms, truncs, infos = env.step(acts)
        if "robot_0" not in env.agents:
            break
    assert env.agents == ["robot_1"] and rewards["robot_0"] == 1.0 and infos["robot_0"]["success"]
    with pytest.raises(ValueError, match="not in the episode"):
        env.step({"robot_0": np.zeros(2)})


def test_robots_passing_through_each_other_within_a_step_collide():
    env = CrowdNavParallelEnv(robots=2, humans=0)
    env.reset(seed=0)
    c = env.episodes.crowds
    c.robot_pos[0] = [[-0.125, 0.0], [0.125, 0.55]]  # 0.604 m apart before and after the step, 0.55 m midway
    _, _, terms, _, infos = env.step({"robot_0": np.array([1.0, 0.0]), "robot_1": np.array([-1.0, 0.0])})
    assert terms["robot_0"] and infos["robot_0"]["collision_robot"] and infos["robot_1"]["collision_robot"]


def test_too_many_robots_for_the_circle_is_a_clear_error():
    with pytest.raises(ValueError, match="robots do not fit the circle"):
        CrowdNavParallelEnv(robots=22, humans=0).reset(seed=0)
