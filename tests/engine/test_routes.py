"""Routes (`sfm.routes`): the planner's paths keep their clearance, waypoints advance, a crowd whose exit is
hidden behind a pillar gets out (all 50 of them), and a routed run can be branched without either branch,
or the caller's waypoints, being changed."""
from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import LineString, Point, box

import sfm
from sfm.routes import RoadMap, Routes
from sfm.scenes import place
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
    state = state.with_routes(Routes.of({0: [[2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]}, on_arrival="stop"))
    end, traj = sfm.rollout(state, 300, 0.05, params=CROWD)
    assert end.routes.arrived == (0,) and len(end) == 1 and np.isfinite(traj).all()
    assert np.hypot(*(end.positions[0] - [0.0, 2.0])) < 0.05 and np.hypot(*end.velocities[0]) < 0.05


def test_all_50_reach_an_exit_hidden_behind_a_pillar() -> None:
    rng = np.random.default_rng(0)
    state = sfm.State.create(place(rng, 50, -3, 3, -8, -2), np.tile(EXIT, (50, 1)), params=CROWD)
    routed = state.with_routes(Routes.plan(state, PILLAR, clearance=0.4, on_arrival="remove"))
    end, traj = sfm.rollout(routed, 1200, 0.05, obstacles=PILLAR, params=CROWD)  # 60 s
    assert len(end.routes.arrived) == 50 and len(end) == 0
    present = np.isfinite(traj[:, :, 0])
    assert present[0].all() and not present[-1].any() and (np.diff(present.sum(1)) <= 0).all()  # one by one
    assert Point(EXIT).distance(box(-2.0, -0.25, 2.0, 0.25)) > 1.0  # the exit is behind the pillar, not at it
    # Heading straight for the exit instead (a route of one waypoint): agents pile up in front of the pillar.
    direct = state.with_routes(Routes.of({int(i): EXIT[None] for i in state.ids}, on_arrival="remove"))
    end, _ = sfm.rollout(direct, 1200, 0.05, obstacles=PILLAR, params=CROWD)
    assert len(end.routes.arrived) < 50


def test_bad_routes_are_named() -> None:
    with pytest.raises(ValueError, match="on_arrival"):
        Routes.of({}, on_arrival="vanish")
    with pytest.raises(ValueError, match="route of agent 3"):
        Routes.of({3: [[0.0, 0.0, 1.0]]})
    with pytest.raises(ValueError, match="clearance"):
        RoadMap.build(PILLAR, clearance=0.0)


def test_agents_without_a_route_keep_their_goals_and_update_scales() -> None:
    import time

    state = sfm.State.create([[0.0, 0.0], [5.0, 5.0]], [[1.0, 1.0], [9.0, 9.0]], params=CROWD)
    out = state.with_routes(Routes.of({0: [[3.0, 0.0], [3.0, 3.0]]}))
    np.testing.assert_array_equal(out.goals, [[3.0, 0.0], [9.0, 9.0]])
    # 5 000 routed agents: one advance is array work, not a loop over agents
    rng = np.random.default_rng(0)
    big = sfm.State.create(rng.uniform(0, 100, (5000, 2)), rng.uniform(0, 100, (5000, 2)), params=CROWD)
    many = Routes.of({i: rng.uniform(0, 100, (4, 2)) for i in range(5000)})
    many.advance(big)
    t = time.perf_counter()
    for _ in range(10):
        many.advance(big)
    assert (time.perf_counter() - t) / 10 < 0.02


def test_a_routed_run_branches_and_never_changes_what_it_was_given() -> None:
    """Two continuations of one routed state (with re-planning and removal on the way) give the same result
    as each other and leave the state, its routes and the caller's waypoints as they were."""
    rng = np.random.default_rng(1)
    state = sfm.State.create(place(rng, 30, -3, 3, -8, -2), np.tile(EXIT, (30, 1)), params=CROWD)
    given = {int(i): [[float(EXIT[0]), float(EXIT[1])]] for i in state.ids}  # through the pillar: re-planned
    kept = {i: [list(p) for p in r] for i, r in given.items()}
    routed = state.with_routes(Routes.of(given, on_arrival="remove", road=RoadMap.build(PILLAR, 0.4)))
    before = {name: getattr(routed.routes, name).copy() for name in ("waypoints", "current", "slow_since", "done")}
    goals_before = routed.goals.copy()
    a, traj_a = sfm.rollout(routed, 600, 0.05, obstacles=PILLAR, params=CROWD)
    b, traj_b = sfm.rollout(routed, 600, 0.05, obstacles=PILLAR, params=CROWD)
    np.testing.assert_array_equal(traj_a, traj_b)
    assert a.routes.arrived == b.routes.arrived and len(a.routes.arrived) > 0
    assert a.routes.replans == b.routes.replans > 0 and a.routes.waypoints.shape[1] > 1  # routes grew
    assert given == kept  # the caller's waypoints
    for name, value in before.items():  # the branch point's plan and progress
        np.testing.assert_array_equal(getattr(routed.routes, name), value)
    np.testing.assert_array_equal(routed.goals, goals_before)
    assert routed.routes.arrived == () and routed.routes.replans == 0
    with pytest.raises(ValueError):  # the plan's arrays cannot be written by anybody
        routed.routes.current[0] = 2


def test_the_kit_measures_skip_agents_that_left() -> None:
    """A rollout marks an agent that left as NaN: it crosses nothing, is nowhere, and is nobody's neighbour."""
    from shapely.geometry import box as rect

    from sfm.scenes import closest_approach, crossings, outside_count

    traj = np.array([[[0.0, -1.0], [0.3, -1.0]], [[0.0, 1.0], [np.nan, np.nan]], [[0.0, 2.0], [np.nan, np.nan]]])
    assert crossings(traj, 0.0) == 1 and crossings(traj, 0.0, gap=(-0.5, 0.5)) == 0
    assert outside_count(traj, rect(-1, -1.5, 1, 1.5)) == 1  # the first agent at y = 2 only
    assert closest_approach(traj) == pytest.approx(0.3)
