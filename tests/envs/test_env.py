"""The Gymnasium environments as Gymnasium's own checker and a user see them: every id registered, the
checker passes, episodes repeat bit for bit, CrowdNav's actions and reward, and bad input is refused."""
import math
import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import learned.envs
from learned.envs import robot as kin
from learned.envs.env import CrowdNavEnv


@pytest.mark.parametrize("env_id", sorted(learned.envs.ENV_IDS))
def test_gymnasiums_checker_passes_on_every_registered_environment(env_id):
    env = gymnasium.make(env_id, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's warnings count as failures
        check_env(env.unwrapped)
    frame = env.unwrapped.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3 and frame.std() > 0


def test_make_works_in_a_fresh_interpreter_with_the_module_prefix():
    code = ("import gymnasium, sys; env = gymnasium.make('learned.envs:sofgan/CircleCrossing-v0'); "
            "o, _ = env.reset(seed=0); print(sorted(o)); assert 'torch' not in sys.modules")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "humans_mask" in out


def _episode(env, seed, steps=60):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    out = [obs]
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        out.append((obs, r, term, trunc, info))
        if term or trunc:
            obs, _ = env.reset()
            out.append(obs)
    return out


def test_the_same_seed_repeats_the_episode_bit_for_bit():
    a = _episode(gymnasium.make("sofgan/PillarRoom-v0"), 5)
    b = _episode(gymnasium.make("sofgan/PillarRoom-v0"), 5)
    c = _episode(gymnasium.make("sofgan/PillarRoom-v0"), 6)
    assert gymnasium.utils.env_checker.data_equivalence(a, b, exact=True)
    assert not gymnasium.utils.env_checker.data_equivalence(a, c)


def test_reset_without_a_seed_continues_the_seeded_generator():
    env1, env2 = CrowdNavEnv(), CrowdNavEnv()
    env1.reset(seed=1), env2.reset(seed=1)
    o1, o2 = env1.reset()[0], env2.reset()[0]
    assert np.array_equal(o1["humans"], o2["humans"])
    assert not np.array_equal(o1["humans"], env1.reset(seed=2)[0]["humans"])


def test_an_empty_scene_reaches_the_goal_on_the_step_crowdnav_says():
    env = CrowdNavEnv(humans=0)
    obs, _ = env.reset(seed=0)
    assert np.allclose(obs["robot"][:2], [0, 8])  # goal 8 m ahead
    for n in range(1, 100):
        obs, reward, term, trunc, info = env.step(np.array([0.0, 1.0]))
        if term:
            break
    # 1 m/s for 0.25 s a step: within the 0.3 m radius of the goal after 31 steps (7.75 m)
    assert n == 31 and reward == 1.0 and info["success"] and not trunc
    assert info["time_to_goal"] == pytest.approx(7.75) and info["path_length"] == pytest.approx(7.75)
    assert info["min_distance"] == math.inf and info["intrusions"] == 0


def test_walking_into_a_human_is_a_collision_and_near_misses_cost_crowdnavs_discomfort():
    env = CrowdNavEnv(humans=1, visible=False)
    env.reset(seed=0)
    c = env.unwrapped.episodes.crowds
    c.human_pos[0] = c.human_goal[0] = [0.0, -2.5]  # standing 1.5 m ahead of the robot at (0, -4)
    c.human_vel[0] = 0.0
    steps = [env.step(np.array([0.0, 1.0])) for _ in range(4)]
    # gaps after each 0.25 m step: 0.65, 0.40, 0.15 (inside the 0.2 m discomfort), -0.10 (contact)
    assert [s[1] for s in steps[:2]] == [0.0, 0.0]
    assert steps[2][1] == pytest.approx((0.15 - 0.2) * 0.5 * 0.25)
    assert steps[2][4]["intrusions"] == 1 and not steps[2][2]
    obs, r, term, trunc, info = steps[3]
    assert term and info["collision"] and info["collision_human"] and r == -0.25
    assert info["min_distance"] == pytest.approx(-0.1)
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.array([0.0, 1.0]))


def test_the_time_limit_truncates():
    env = CrowdNavEnv(humans=0, time_limit=1.0)
    env.reset(seed=0)
    results = [env.step(np.zeros(2)) for _ in range(4)]
    assert [r[3] for r in results] == [False, False, False, True] and not any(r[2] for r in results)
    assert results[-1][4]["timeout"] and results[-1][1] == 0.0


def test_crowdnavs_discrete_actions():
    table = kin.discrete_table("holonomic", 1.0)
    assert table.shape == (81, 2) and np.array_equal(table[0], [0, 0])
    speeds = [(math.exp((i + 1) / 5) - 1) / (math.e - 1) for i in range(5)]
    assert np.allclose(np.hypot(*table[1:6].T), speeds) and np.allclose(table[1:6, 1], 0)  # direction 0: +x
    assert np.allclose(table[5 * 4 + 5], [0, speeds[4]])  # direction 4 of 16 is +y, fastest speed
    env = CrowdNavEnv(humans=0, actions="discrete", kinematics="unicycle")
    env.reset(seed=0)
    heading = env.unwrapped.episodes.heading[0, 0]
    env.step(80)  # fastest speed, the largest left turn
    assert env.unwrapped.episodes.heading[0, 0] == pytest.approx(heading + math.pi / 4)


@pytest.mark.parametrize("action, error", [
    (np.zeros(3), "shape"), (np.array([np.nan, 0.0]), "NaN"), ("left", "shape|NaN|could not"),
])
def test_bad_box_actions_are_refused(action, error):
    env = CrowdNavEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=error):
        env.step(action)


def test_bad_discrete_actions_and_stepping_before_reset_are_refused():
    env = CrowdNavEnv(actions="discrete")
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"in \[0, 81\)"):
        env.step(81)
    with pytest.raises(ValueError, match="integers"):
        env.step(0.5)


def test_unknown_ids_and_options_are_clear_errors():
    with pytest.raises(gymnasium.error.Error):
        gymnasium.make("sofgan/Mall-v0")
    with pytest.raises(ValueError, match="unknown scenario"):
        CrowdNavEnv(scenario="mall")
    with pytest.raises(ValueError, match="kinematics"):
        CrowdNavEnv(kinematics="tank")
    with pytest.raises(TypeError):
        CrowdNavEnv(speed=2)


def test_the_scan_measures_the_walls():
    env = CrowdNavEnv(scenario="corridor", humans=0, scan_beams=4)
    env.reset(seed=0)
    y = env.unwrapped.episodes.crowds.robot_pos[0, 0, 1]
    obs = env.unwrapped.episodes.observe()
    scan = obs["scan"][0, 0]  # beams +x, +y, -x, -y
    assert scan[1] == pytest.approx(2.0 - y, abs=1e-5) and scan[3] == pytest.approx(y + 2.0, abs=1e-5)
    assert scan[0] == pytest.approx(5.0) and scan[2] == pytest.approx(5.0)


def test_the_progress_term_pays_the_metres_of_approach():
    from learned.envs import Reward

    env = CrowdNavEnv(humans=0, reward=Reward(progress=0.5))
    env.reset(seed=0)
    assert env.step(np.array([0.0, 1.0]))[1] == pytest.approx(0.5 * 0.25)  # 0.25 m closer
    assert env.step(np.array([1.0, 0.0]))[1] == pytest.approx(0.5 * (7.75 - np.hypot(7.75, 0.25)))
    with pytest.raises(ValueError, match="Reward.progress"):
        Reward(progress=float("nan"))


def test_bool_numbers_and_non_numeric_actions_are_refused():
    with pytest.raises(ValueError, match="time_limit must be a positive number"):
        CrowdNavEnv(time_limit=True)
    with pytest.raises(ValueError, match="predictions"):
        CrowdNavEnv(predictions=True)
    env = CrowdNavEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="real numbers"):
        env.step(np.array([True, False]))
