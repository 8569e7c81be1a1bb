"""Independent worlds in one engine call: agents of different worlds never push or touch each other.

Each check compares one call over K worlds with K separate calls (the independent reference), on the
all-pairs path (small worlds), the grid path (worlds of hundreds) and the crowd preset's contact and headway.
"""
import numpy as np
import pytest
from shapely.geometry import box

import sfm

OBSTACLES = sfm.Obstacles.from_geometries([box(3.0, 3.0, 4.0, 5.0)])


def _scenes(k, n, size, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(0, size, (k, n, 2)), rng.normal(0, 1, (k, n, 2)), rng.uniform(0, size, (k, n, 2))


@pytest.mark.parametrize("k, n, size", [(12, 7, 8.0), (3, 300, 30.0)])  # all-pairs worlds, grid worlds
def test_forces_of_k_worlds_equal_k_separate_calls(k, n, size):
    pos, vel, goals = _scenes(k, n, size)
    worlds = np.repeat(np.arange(k) * 3 + 1, n)  # any non-negative numbers name worlds
    joint = sfm.compute_forces(pos.reshape(-1, 2), vel.reshape(-1, 2), goals.reshape(-1, 2), obstacles=OBSTACLES,
                               worlds=worlds, n_bins=8)
    for j in range(k):
        alone = sfm.compute_forces(pos[j], vel[j], goals[j], obstacles=OBSTACLES, n_bins=8)
        rows = slice(j * n, (j + 1) * n)
        np.testing.assert_allclose(joint.total[rows], alone.total, rtol=0, atol=1e-12)
        np.testing.assert_allclose(joint.agent_bins[rows], alone.agent_bins, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(joint.time_to_collision[rows], alone.time_to_collision)


def test_people_on_top_of_each_other_in_two_worlds_do_not_interact():
    # The same two head-on walkers, each in a world of its own: no agent force at all.
    pos = np.array([[0.0, 0.0], [1.0, 0.05]])
    vel = np.array([[1.0, 0.0], [-1.0, 0.0]])
    apart = sfm.compute_forces(pos, vel, pos + vel * 5, worlds=np.array([0, 1]))
    together = sfm.compute_forces(pos, vel, pos + vel * 5)
    assert np.all(apart.agent == 0.0)
    assert np.all(np.abs(together.agent).sum(1) > 0.1)


def test_crowd_steps_of_k_worlds_equal_k_separate_rollouts():
    k, n = 4, 60
    pos, vel, goals = _scenes(k, n, 6.0, seed=1)  # dense: contact and headway lanes are busy
    params = sfm.Params.crowd()
    worlds = np.repeat(np.arange(k), n)
    state = sfm.State.create(pos.reshape(-1, 2), goals.reshape(-1, 2), vel.reshape(-1, 2) * 0.3, worlds=worlds)
    _, joint = sfm.rollout(state, 20, 0.05, obstacles=OBSTACLES, params=params)
    for j in range(k):
        _, alone = sfm.rollout(sfm.State.create(pos[j], goals[j], vel[j] * 0.3), 20, 0.05, obstacles=OBSTACLES,
                               params=params)
        np.testing.assert_allclose(joint[:, j * n:(j + 1) * n], alone, rtol=0, atol=1e-9)


def test_a_state_keeps_its_world_numbers_through_step_add_and_remove():
    state = sfm.State.create(np.zeros((2, 2)) + [[0, 0], [5, 0]], [[9, 0], [9, 0]], worlds=[7, 1000])
    state = sfm.step(state, 0.1)
    np.testing.assert_array_equal(state.worlds, [7, 1000])
    state = state.add([[1.0, 1.0]], [[2.0, 2.0]], worlds=[3]).remove(np.array([0]))
    np.testing.assert_array_equal(state.worlds, [1000, 3])
    assert sfm.State.create([[0.0, 0.0]], [[1.0, 0.0]]).add([[1.0, 1.0]], [[2.0, 2.0]]).worlds is None


@pytest.mark.parametrize("worlds, message", [
    ([0.5, 1.0], "integers"), ([0, -1], "negative at row 1"), ([0, 1, 2], r"shape \(2,\)")])
def test_bad_worlds_are_named(worlds, message):
    with pytest.raises(ValueError, match=message):
        sfm.compute_forces(np.zeros((2, 2)), np.zeros((2, 2)), np.ones((2, 2)), worlds=np.array(worlds))
    with pytest.raises(ValueError, match=message):
        sfm.State.create(np.zeros((2, 2)), np.ones((2, 2)), worlds=np.array(worlds))
