"""Routes (`sfm.routes`): the planner's paths keep their clearance, waypoints advance, and a crowd whose exit
is hidden behind a pillar gets out (issue 10: "all 50 agents reach an exit hidden behind a pillar")."""
from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import LineString, Point, box

import sfm
from sfm.routes import RoadMap, Router
from sfm.verification import place
from tests.engine.test_crowd import CROWD

PILLAR = sfm.Obstacles.from_geometries([box(-2.0, -0.25, 2.0, 0.25)], merge=True)
EXIT = np.array([0.0, 2.0])


def test_a_route_goes_around_the_pillar_with_its_clearance() -> None:
    road = RoadMap.build(PILLAR, clearance=0.4)
    route = road.route([0.5, -3.0], EXIT)
    assert np.array_equal(route[-1], EXIT) and len(route) == 3  # two corners of the inflated pillar, then the exit
    path = LineString([[0.5, -3.0], *route])
    assert path.distance(box(-2.0, -0.25, 2.0, 0.25)) >= 0.4 * 0.99
    # the shortest way: around the nearer end (x = +2), 2.4 m out and back
    assert route[0][0] == pytest.approx(2.4) and path.length < 8.0
    np.testing.assert_array_equal(road.route([0.0, 3.0], EXIT), [EXIT])  # in sight: straight there


def test_an_unreachable_goal_is_headed_for_directly() -> None:
    room = sfm.Obstacles.from_geometries([box(5, 5, 8, 8).exterior])  # a closed room: no door
    np.testing.assert_array_equal(RoadMap.build(room, 0.3).route([0.0, 0.0], [6.5, 6.5]), [[6.5, 6.5]])


def test_waypoints_advance_in_order_and_stop_holds_the_last() -> None:
    state = sfm.State.create([[0.0, 0.0]], [[0.0, 0.0]], params=CROWD)
    router = Router({0: [[2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]}, on_arrival="stop")
    end, counts = router.rollout(state, 300, 0.05, params=CROWD)
    assert router.arrived == [0] and counts[-1] == 1
    assert np.hypot(*(end.positions[0] - [0.0, 2.0])) < 0.05 and np.hypot(*end.velocities[0]) < 0.05


def test_all_50_reach_an_exit_hidden_behind_a_pillar() -> None:
    rng = np.random.default_rng(0)
    state = sfm.State.create(place(rng, 50, -3, 3, -8, -2), np.tile(EXIT, (50, 1)), params=CROWD)
    routed = Router.plan(state, PILLAR, clearance=0.4, on_arrival="remove")
    end, counts = routed.rollout(state, 1200, 0.05, obstacles=PILLAR, params=CROWD)  # 60 s
    assert len(routed.arrived) == 50 and len(end) == 0
    assert Point(EXIT).distance(box(-2.0, -0.25, 2.0, 0.25)) > 1.0  # the exit is behind the pillar, not at it
    # Heading straight for the exit instead (a route of one waypoint): agents pile up in front of the pillar.
    direct = Router({int(i): EXIT[None] for i in state.ids}, on_arrival="remove")
    direct.rollout(state, 1200, 0.05, obstacles=PILLAR, params=CROWD)
    assert len(direct.arrived) < 50


def test_bad_routes_are_named() -> None:
    with pytest.raises(ValueError, match="on_arrival"):
        Router({}, on_arrival="vanish")
    with pytest.raises(ValueError, match="route of agent 3"):
        Router({3: [[0.0, 0.0, 1.0]]})
    with pytest.raises(ValueError, match="clearance"):
        RoadMap.build(PILLAR, clearance=0.0)


def test_agents_without_a_route_keep_their_goals_and_update_scales() -> None:
    import time

    state = sfm.State.create([[0.0, 0.0], [5.0, 5.0]], [[1.0, 1.0], [9.0, 9.0]], params=CROWD)
    router = Router({0: [[3.0, 0.0], [3.0, 3.0]]})
    out = router.update(state)
    np.testing.assert_array_equal(out.goals, [[3.0, 0.0], [9.0, 9.0]])
    # 5 000 routed agents: one update is array work, not a loop over agents
    rng = np.random.default_rng(0)
    big = sfm.State.create(rng.uniform(0, 100, (5000, 2)), rng.uniform(0, 100, (5000, 2)), params=CROWD)
    many = Router({i: rng.uniform(0, 100, (4, 2)) for i in range(5000)})
    many.update(big)
    t = time.perf_counter()
    for _ in range(10):
        many.update(big)
    assert (time.perf_counter() - t) / 10 < 0.02
