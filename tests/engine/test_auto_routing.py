"""Automatic routing (`sfm.step(..., routing=True)`, `sfm.Routes.auto`): an agent whose goal is hidden behind an
obstacle gets a route around it by itself; one that sees its goal walks exactly as without routing."""
import numpy as np
import pytest
from shapely.geometry import Point, box

import sfm

CROWD = sfm.Params.crowd()
BLOCK = box(-0.5, -0.5, 0.5, 0.5)
PILLAR = sfm.Obstacles.from_geometries([BLOCK], merge=True)


def test_a_goal_behind_a_pillar_is_reached_only_with_routing():
    state = sfm.State.create([[-5.0, 0.0]], [[4.5, 0.0]], params=CROWD)
    stuck, _ = sfm.rollout(state, 400, 0.05, obstacles=PILLAR, params=CROWD)
    routed, traj = sfm.rollout(state, 400, 0.05, obstacles=PILLAR, params=CROWD, routing=True)
    assert np.hypot(*(stuck.positions[0] - [4.5, 0.0])) > 4.0  # stalls in front of the pillar
    assert np.hypot(*(routed.positions[0] - [4.5, 0.0])) < 0.1
    assert not any(BLOCK.contains(Point(*q)) for q in traj[:, 0])
    assert routed.routes.ids.tolist() == [0]


def test_agents_that_see_their_goals_walk_exactly_as_without_routing():
    rng = np.random.default_rng(0)
    pos = np.column_stack([rng.uniform(-6, -2, 20), rng.uniform(2, 6, 20)])  # all above the pillar
    state = sfm.State.create(pos, pos + [8.0, 0.0], params=CROWD)
    _, plain = sfm.rollout(state, 60, 0.05, obstacles=PILLAR, params=CROWD)
    end, auto = sfm.rollout(state, 60, 0.05, obstacles=PILLAR, params=CROWD, routing=True)
    np.testing.assert_array_equal(auto, plain)
    assert len(end.routes.ids) == 0  # looked at, none routed


def test_agents_added_later_are_routed_when_their_goal_is_hidden():
    state = sfm.State.create([[-5.0, 3.0]], [[5.0, 3.0]], params=CROWD)
    state = sfm.step(state, 0.05, obstacles=PILLAR, params=CROWD, routing=True)
    state = state.add([[-5.0, 0.0], [-5.0, 6.0]], [[4.5, 0.0], [5.0, 6.0]], params=CROWD)  # ids 1 (hidden), 2
    for _ in range(400):
        state = sfm.step(state, 0.05, obstacles=PILLAR, params=CROWD, routing=True)
    assert state.routes.ids.tolist() == [1]
    assert np.hypot(*(state.positions[1] - [4.5, 0.0])) < 0.1


def test_routing_in_a_periodic_world_is_refused():
    state = sfm.State.create([[-5.0, 0.0], [5.0, 5.0]], [[4.5, 0.0], [6.0, 5.0]])
    with pytest.raises(ValueError, match="routed"):
        sfm.step(state, obstacles=PILLAR, routing=True, periodic=sfm.Periodic(x=(-10.0, 10.0)))
