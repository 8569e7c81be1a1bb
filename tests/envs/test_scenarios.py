"""Episode layouts: everybody placed apart as documented, seeded, and scenes that keep people off the walls."""
import math

import numpy as np
import pytest
import shapely

from learned.envs import scenarios as S


@pytest.mark.parametrize("name", S.SCENARIOS)
def test_layouts_keep_everybody_apart_and_off_the_walls(name):
    sc = S.scenario(name)
    for seed in range(3):
        L = sc.place(np.random.default_rng(seed), sc.humans, 1, 0.3)
        H = sc.humans
        assert L.human_start.shape == L.human_goal.shape == (H, 2) and L.human_speed.shape == (H,)
        starts = np.concatenate([L.robot_start, L.human_start])
        gap = np.hypot(*(starts[:, None] - starts[None]).transpose(2, 0, 1)) + np.eye(H + 1) * 99
        assert gap.min() >= 2 * 0.3 + S.DISCOMFORT - 1e-9  # robot radius 0.3 sets the spacing
        assert np.all(np.isfinite(L.human_speed)) and np.all(L.human_speed > 0)
        if sc.walls:
            walls = shapely.union_all(sc.walls)
            everyone = np.concatenate([starts, L.human_goal, L.robot_goal])
            assert shapely.distance(walls, shapely.points(everyone)).min() >= S.CROWD_RADIUS - 1e-9


def test_the_same_seed_gives_the_same_layout_and_another_seed_another():
    sc = S.scenario("circle_crossing")
    a, b = (sc.place(np.random.default_rng(7), 5, 1, 0.3) for _ in range(2))
    c = sc.place(np.random.default_rng(8), 5, 1, 0.3)
    assert np.array_equal(a.human_start, b.human_start) and not np.array_equal(a.human_start, c.human_start)


def test_circle_crossing_is_crowdnavs():
    L = S.circle_crossing(np.random.default_rng(0), 5, 1, 0.3)
    assert np.allclose(L.robot_start, [[0, -4]]) and np.allclose(L.robot_goal, [[0, 4]])
    assert np.allclose(L.human_goal, -L.human_start)  # the point opposite the start
    r = np.hypot(*L.human_start.T)
    assert np.all(np.abs(r - 4.0) <= math.sqrt(2) * 0.5 + 1e-9)  # on the circle, ±0.5 m in x and y
    assert np.all(L.human_radius == 0.3) and np.all(L.human_speed == 1.0)


def test_recorded_walks_keep_clear_of_the_scene_map():
    start, end, speed, clearance = S.recorded_walks("zara1")
    walls = shapely.union_all(S.scenario("zara1").walls)
    lines = shapely.linestrings(np.stack([start, end], 1))
    assert len(start) > 100 and shapely.distance(lines, walls).min() >= S.CROWD_RADIUS
    assert speed.min() >= S.RECORDED_SPEEDS[0] and speed.max() <= S.RECORDED_SPEEDS[1]


def test_too_many_humans_and_unknown_names_are_clear_errors():
    with pytest.raises(ValueError, match="do not fit"):
        S.scenario("circle_crossing").place(np.random.default_rng(0), 200, 1, 0.3)
    with pytest.raises(ValueError, match="unknown scenario 'mall'.*circle_crossing"):
        S.scenario("mall")


@pytest.mark.parametrize("scene", S.ETH_UCY)
def test_recorded_robots_start_clear_of_the_map(scene):
    sc = S.scenario(scene)
    walls = shapely.union_all(sc.walls)
    for seed in range(40):
        L = sc.place(np.random.default_rng(seed), sc.humans, 1, 0.3)
        line = shapely.linestrings(np.stack([L.robot_start, L.robot_goal], 1))
        assert shapely.distance(walls, line).min() >= 0.3 + S.ROBOT_MARGIN - 1e-9
