"""The environments' crowd: the verification scenes still pass at the environment's step, the robot moves
exactly as commanded, and the humans react to it only when it is visible."""
import numpy as np
import pytest

import sfm
from learned.envs import scenarios as S
from learned.envs.crowd import Crowds
from sfm import verification as V


@pytest.mark.parametrize("check", [V.counterflow, V.narrow_corridor, V.overtaking, V.around_pillar])
def test_the_crowd_preset_passes_its_checks_at_the_environment_step(check):
    result = check(sfm.Params.crowd(), dt=0.25)
    assert result.passed, result.line()


def _crowds(visible):
    c = Crowds(S.scenario("circle_crossing"), 2, visible=visible)
    c.reset(np.arange(2), [np.random.default_rng(0), np.random.default_rng(1)])
    return c


def test_the_robot_goes_where_its_command_takes_it():
    c = _crowds(True)
    start = c.robot_pos.copy()
    v = np.array([[[0.3, 0.4]], [[-1.0, 0.0]]])
    c.step(v)
    assert np.allclose(c.robot_pos, start + 0.25 * v, rtol=0, atol=1e-12)
    assert np.array_equal(c.robot_vel, v)


def test_an_invisible_robot_changes_nothing_and_a_visible_one_moves_people_away():
    # A robot standing in the middle of the circle: every human's straight path runs close to it.
    paths = {}
    for visible in (False, True):
        c = _crowds(visible)
        c.robot_pos[:] = 0.0
        track = []
        for _ in range(40):
            c.step(np.zeros((2, 1, 2)))
            track.append(c.human_pos.copy())
        paths[visible] = np.array(track)
    c = _crowds(False)  # the same humans stepped by the engine alone: an invisible robot must equal this
    params = sfm.Params.crowd()
    state = sfm.State.create(c.human_pos, c.human_goal, desired_speed=c.human_speed, radius=c.human_radius,
                             worlds=c.human_world, params=params)
    ref = []
    for _ in range(40):
        state = sfm.step(state, 0.25, params=params)
        ref.append(state.positions)
    assert np.allclose(paths[False], np.array(ref), rtol=0, atol=1e-12)
    closest = lambda p: np.hypot(p[..., 0], p[..., 1]).min()  # noqa: E731
    assert closest(paths[False]) < 0.3 and closest(paths[True]) > closest(paths[False]) + 0.2


def test_worlds_do_not_feel_each_other():
    # World 0 and world 1 get the same episode; with the robot of world 1 elsewhere, world 0's humans
    # move exactly as in a batch of one.
    both = Crowds(S.scenario("circle_crossing"), 2)
    both.reset(np.arange(2), [np.random.default_rng(3), np.random.default_rng(3)])
    one = Crowds(S.scenario("circle_crossing"), 1)
    one.reset(np.arange(1), [np.random.default_rng(3)])
    for _ in range(20):
        both.step(np.array([[[0.0, 1.0]], [[1.0, 0.0]]]))
        one.step(np.array([[[0.0, 1.0]]]))
    rows0 = both.padded[0]
    assert np.allclose(both.human_pos[rows0], one.human_pos[one.padded[0]], atol=1e-9)
