"""The crowd preset (`sfm.Params.crowd`, SPEC 2.7): bodies that do not pass through each other, walls that
hold whatever pushes, aligned encounters that resolve, arrival, and results independent of the thread
count. Pass criteria from issue 10: no two centres closer than 0.3 m (0.2 m bodies), zero wall crossings at
dt 0.01, 0.05 and 0.1 s."""
from __future__ import annotations

from dataclasses import replace

import numba
import numpy as np
import pytest
from shapely.geometry import LineString

import sfm
from sfm.scenes import closest_approach, crossings, place, simulate
from sfm.verification import MIN_GAP, SCENARIOS

CROWD = sfm.Params.crowd()


def _run(state, seconds, dt=0.05, obstacles=None, params=CROWD):
    """The final state, the positions ``[steps + 1, N, 2]`` of a run and the closest approach of any two centres."""
    end, traj = simulate(state, seconds, dt, obstacles, params)
    return end, traj, closest_approach(traj)


def test_the_paper_parameters_step_exactly_as_before() -> None:
    """`Params()` leaves every crowd option off: `step` is `integrate` of `compute_forces` (SPEC 2.5)."""
    rng = np.random.default_rng(0)
    state = sfm.State.create(rng.uniform(0, 4, (30, 2)), rng.uniform(0, 4, (30, 2)), rng.normal(0, 0.5, (30, 2)))
    walls = sfm.Obstacles.from_geometries([LineString([(0, -1), (4, -1)])])
    forces = sfm.compute_forces(state.positions, state.velocities, state.goals, obstacles=walls)
    expected = sfm.integrate(state, forces, 0.05)
    got = sfm.step(state, 0.05, obstacles=walls)
    np.testing.assert_array_equal(got.positions, expected.positions)
    np.testing.assert_array_equal(got.velocities, expected.velocities)
    assert not sfm.Params().contact and CROWD.contact


@pytest.mark.parametrize("params", [sfm.Params(), replace(CROWD, rear_push=1.0), sfm.Params(delta="predicted"),
                                    sfm.Params(agent_model="helbing")], ids=["paper", "crowd", "predicted", "helbing"])
def test_a_step_reads_the_forces_of_compute_forces_bit_for_bit(params) -> None:
    """`sfm.step` computes its forces without bins or headings (`sfm.forces.step_forces`); they must be
    `compute_forces`' fields exactly, on the grid path (N > 48) with robots and obstacles. (The crowd
    preset's field of view is the step's alone: `tests/engine/test_field_of_view.py`.)"""
    from shapely.geometry import box

    from sfm.forces import checked_inputs, step_forces

    rng = np.random.default_rng(3)
    n = 400
    kinds = (rng.random(n) < 0.1).astype(np.int64)
    state = sfm.State.create(rng.uniform(0, 20, (n, 2)), rng.uniform(0, 20, (n, 2)), rng.normal(0, 0.8, (n, 2)),
                             kinds=kinds, desired_speed=rng.uniform(0.8, 1.6, n))
    walls = sfm.Obstacles.from_geometries([box(5, 5, 6, 7), LineString([(0, -0.5), (20, -0.5)])])
    _, pos, vel, goals, kinds_, desired, k = checked_inputs(state.positions, state.velocities, state.goals, walls,
                                                            params, state.kinds, state.desired_speed, None)
    goal, agent, obstacle = step_forces(pos, vel, goals, kinds_, desired, k, walls, params)
    want = sfm.compute_forces(state.positions, state.velocities, state.goals, obstacles=walls, params=params,
                              kinds=state.kinds, desired_speed=state.desired_speed)
    assert np.abs(want.agent).max() > 0 and np.abs(want.obstacle).max() > 0
    np.testing.assert_array_equal(goal, want.goal)
    np.testing.assert_array_equal(agent, want.agent)
    np.testing.assert_array_equal(obstacle, want.obstacle)


def test_a_state_built_by_hand_is_checked_by_step() -> None:
    """A `State` made without `State.create` is not validated there: `step` names its bad array, and steps
    one with other dtypes, a list of radii or a scalar desired speed exactly as the created state."""
    ok = sfm.State.create([[0.0, 0.0], [0.25, 0.0]], [[5.0, 0.0], [-5.0, 0.0]], params=CROWD)  # float32-exact
    bad = sfm.State(positions=np.array([[0.0, 0.0], [np.nan, 0.0]]), velocities=ok.velocities, goals=ok.goals,
                    kinds=ok.kinds, desired_speed=ok.desired_speed, ids=ok.ids)
    for params in (CROWD, sfm.Params()):
        with pytest.raises(ValueError, match="positions has NaN or inf at row 1"):
            sfm.step(bad, 0.05, params=params)
    by_hand = sfm.State(positions=ok.positions.astype(np.float32), velocities=ok.velocities.astype(np.int64),
                        goals=ok.goals.tolist(), kinds=[0, 0], desired_speed=1.3, ids=ok.ids, radius=[0.2, 0.2])
    for params in (CROWD, sfm.Params()):
        want = sfm.step(ok, 0.05, params=params)
        got = sfm.step(by_hand, 0.05, params=params)
        np.testing.assert_array_equal(got.positions, want.positions)
        np.testing.assert_array_equal(got.velocities, want.velocities)
        assert got.positions.dtype == np.float64 and isinstance(got.radius, np.ndarray)


def test_a_walker_goes_around_a_standing_person_and_stops_on_its_goal() -> None:
    state = sfm.State.create([[0.0, 0.0], [3.0, 0.0]], [[8.0, 0.0], [3.0, 0.0]], params=CROWD)  # exactly aligned
    end, traj, closest = _run(state, 15.0)
    assert closest >= MIN_GAP
    assert np.linalg.norm(end.positions[0] - [8.0, 0.0]) < 0.05 and np.linalg.norm(end.velocities[0]) < 0.05
    assert np.linalg.norm(end.positions[1] - [3.0, 0.0]) < 0.2  # the standing person was not shoved away
    passed_on = traj[np.argmin(np.abs(traj[:, 0, 0] - 3.0)), 0, 1]
    assert passed_on < 0  # to the walker's right (side preference), deterministically


def test_without_bodies_the_same_walker_walks_through() -> None:
    """What the preset fixes (issue 10): the paper's forces alone let the walker pass through the person."""
    state = sfm.State.create([[0.0, 0.0], [3.0, 0.0]], [[8.0, 0.0], [3.0, 0.0]])
    _, _, closest = _run(state, 15.0, params=sfm.Params())
    assert closest < 0.05


def test_aligned_overtaking_keeps_bodies_apart() -> None:
    state = sfm.State.create([[0.0, 0.0], [1.5, 0.0]], [[40.0, 0.0], [40.0, 0.0]], [[1.6, 0.0], [0.8, 0.0]],
                             desired_speed=np.array([1.6, 0.8]), params=CROWD)
    end, traj, closest = _run(state, 20.0)
    assert closest >= MIN_GAP
    ahead = traj[:, 0, 0] > traj[:, 1, 0] + 1.0
    assert ahead.any(), "the fast walker never got past"


def test_nobody_passes_a_standing_person_in_a_corridor_narrower_than_two_bodies() -> None:
    half = 0.35  # a 0.7 m corridor: two bodies need 0.8 m
    walls = sfm.Obstacles.from_geometries([LineString([(-5, -half), (20, -half)]), LineString([(-5, half), (20, half)])],
                                          merge=True)
    state = sfm.State.create([[0.0, 0.0], [3.0, 0.0]], [[10.0, 0.0], [3.0, 0.0]], params=CROWD)
    _, traj, closest = _run(state, 15.0, obstacles=walls)
    assert closest >= MIN_GAP
    assert (traj[:, 0, 0] < traj[:, 1, 0] - MIN_GAP).all()  # always behind
    assert np.abs(traj[:, :, 1]).max() < half  # inside the corridor throughout


def test_counterflow_in_a_corridor() -> None:
    rng = np.random.default_rng(1)
    left, right = place(rng, 15, -6, -1, -1.5, 1.5), place(rng, 15, 1, 6, -1.5, 1.5)
    state = sfm.State.create(np.vstack([left, right]), np.vstack([left + [14, 0], right - [14, 0]]), params=CROWD)
    walls = sfm.Obstacles.from_geometries([LineString([(-12, -2), (12, -2)]), LineString([(-12, 2), (12, 2)])])
    _, traj, closest = _run(state, 12.0, obstacles=walls)
    assert closest >= MIN_GAP
    assert crossings(traj, -2.0) == 0 and crossings(traj, 2.0) == 0


@pytest.mark.parametrize("dt", [0.01, 0.05, 0.1])
def test_a_crowd_through_a_1_m_door_crosses_no_wall(dt: float) -> None:
    """60 people pushing through a 1 m door in a thin wall (two line pieces, merged), at three time steps."""
    rng = np.random.default_rng(2)
    pos = place(rng, 60, -4, 4, -7, -0.5)
    walls = sfm.Obstacles.from_geometries([LineString([(-30, 0), (-0.5, 0)]), LineString([(0.5, 0), (30, 0)])], merge=True)
    state = sfm.State.create(pos, np.tile([0.0, 8.0], (60, 1)), desired_speed=1.6, params=CROWD)
    end, traj, closest = _run(state, 60.0, dt, walls)
    assert crossings(traj, 0.0, gap=(-0.5, 0.5)) == 0
    if dt == 0.05:
        assert closest >= MIN_GAP
    assert (end.positions[:, 1] > 0).sum() >= 50  # most of them made it through in 60 s


def test_a_crowd_pressed_against_a_thin_wall_does_not_break_through() -> None:
    """RiMEA 12's failure (issue 10): 100 people driven hard at a wall between them and their goals."""
    rng = np.random.default_rng(3)
    pos = place(rng, 100, -3, 3, -6, -0.3)
    wall = sfm.Obstacles.from_geometries([LineString([(-30, 0), (30, 0)])])  # no way around it
    state = sfm.State.create(pos, np.tile([0.0, 5.0], (100, 1)), desired_speed=2.5, params=CROWD)
    for dt in (0.05, 0.1):
        _, traj, _ = _run(state, 15.0, dt, wall)
        assert crossings(traj, 0.0) == 0, dt


def test_results_do_not_depend_on_the_thread_count() -> None:
    rng = np.random.default_rng(4)
    pos = place(rng, 200, -4, 4, -12, -0.5)
    walls = sfm.Obstacles.from_geometries([LineString([(-30, 0), (-0.5, 0)]), LineString([(0.5, 0), (30, 0)])], merge=True)
    state = sfm.State.create(pos, np.tile([0.0, 8.0], (200, 1)), params=CROWD)
    runs = []
    before = numba.get_num_threads()
    try:
        for threads in (1, numba.config.NUMBA_NUM_THREADS):
            numba.set_num_threads(threads)
            runs.append(_run(state, 3.0, 0.05, walls)[1])
    finally:
        numba.set_num_threads(before)
    np.testing.assert_array_equal(runs[0], runs[1])


def test_radius_is_a_state_field_that_follows_its_agents() -> None:
    state = sfm.State.create(np.zeros((3, 2)) + [[0, 0], [1, 0], [2, 0]], np.ones((3, 2)), radius=[0.1, 0.2, 0.3])
    state = state.add([[5.0, 5.0]], [[6.0, 6.0]], radius=0.25).remove(np.array([1]))
    np.testing.assert_array_equal(state.radius, [0.1, 0.3, 0.25])
    with pytest.raises(ValueError, match="radius is negative"):
        sfm.State.create([[0.0, 0.0]], [[1.0, 1.0]], radius=-0.1)
    with pytest.raises(ValueError, match="side_preference"):
        sfm.Params.crowd(side_preference=3.0)


@pytest.mark.parametrize("name", ["free-flow", "rotated-free-flow", "bottleneck-1m", "fundamental-diagram",
                                  "corner", "two-rooms", "demographics", "offset-overtaking", "around-pillar",
                                  "premovement", "route-allocation", "exit-choice"])
def test_verification_scenarios_pass(name: str) -> None:
    """The scenarios of `sfm.verification` not covered above, with their criteria (docs/verification.md)."""
    check = SCENARIOS[name](CROWD)
    assert check.passed, check.line()


def test_a_large_room_empties_about_twice_as_fast_through_four_exits_as_through_two() -> None:
    """RiMEA 9, 1000 people (about 1.5 min). With fewer, walking to the exits dominates and the ratio
    falls below 2: 300 people gave 1.48."""
    from sfm.verification import large_room

    check = large_room(CROWD)
    assert check.passed, check.line()


def test_the_wall_lists_hold_exactly_the_segments_in_reach() -> None:
    """`sfm._contact.wall_lists` from the segment grid against a brute force over every segment (the box of
    the segment widened by the reach holds the agent), in shape, chain and segment order."""
    from shapely.geometry import Polygon

    from sfm._contact import wall_lists
    from sfm._threads import chunks

    rng = np.random.default_rng(4)
    shapes = [LineString([(0, 0), (10, 0), (10, 10), (0, 10), (0, 0)]), LineString([(2, 2), (4, 3), (5, 7)])]
    shapes += [Polygon(rng.uniform(1, 9, 2) + rng.uniform(-0.6, 0.6, (5, 2))).convex_hull for _ in range(6)]
    obstacles = sfm.Obstacles.from_geometries(shapes)
    chain, index, box = obstacles.segments
    assert len(chain) == obstacles.n_segments
    for c, s, b in zip(chain, index, box):  # each box is its segment's, from the chain's vertices
        a0, nv = obstacles.chain_start[c], obstacles.chain_start[c + 1] - obstacles.chain_start[c]
        ends = obstacles.vertices[[a0 + s, a0 + (s + 1) % nv]]
        np.testing.assert_array_equal(b, [*ends.min(axis=0), *ends.max(axis=0)])
    pos = rng.uniform(-1, 11, (400, 2))
    reach = rng.uniform(0.1, 0.35, len(pos))  # each agent's own, within the grid's cut-off
    start, got_chain, got_index = wall_lists(pos, reach, chain, index, box,
                                             *obstacles.segment_grid(0.35).kernel_args(), chunks(len(pos)))
    for p in range(len(pos)):
        r = reach[p]
        near = ((box[:, 0] - r <= pos[p, 0]) & (pos[p, 0] <= box[:, 2] + r)
                & (box[:, 1] - r <= pos[p, 1]) & (pos[p, 1] <= box[:, 3] + r))
        want = np.flatnonzero(near)
        np.testing.assert_array_equal(got_chain[start[p]:start[p + 1]], chain[want])
        np.testing.assert_array_equal(got_index[start[p]:start[p + 1]], index[want])
    assert 0 < start[-1] < len(pos) * len(chain) // 4  # some agents are near walls, most are not


def test_wall_grids_stay_few_when_the_fastest_speed_changes() -> None:
    """The wall lists' reach is rounded up to 5 cm (`sfm._contact`), so a run whose fastest agent changes
    every step (agents leaving, arriving) caches a few segment grids, not one per speed."""
    walls = sfm.Obstacles.from_geometries([LineString([(-5, -1), (5, -1)]), LineString([(-5, 1), (5, 1)])], merge=True)
    for speed in np.linspace(1.2, 1.4, 21):
        state = sfm.State.create([[0.0, 0.0], [1.0, 0.5]], [[4.0, 0.0], [4.0, 0.5]], desired_speed=speed, params=CROWD)
        sfm.step(state, 0.05, obstacles=walls, params=CROWD)
    segment_grids = [key for key in walls._grids if isinstance(key, tuple) and key[0] == "segments"]
    assert 1 <= len(segment_grids) <= 2  # reach 0.2 + 1.3 * speed * 0.05 spans 0.278 .. 0.291 m


def test_headway_caps_and_contact_lists_equal_a_brute_force_over_all_pairs() -> None:
    """The near field of a crowd step (`sfm._contact.near_field`: the speed-headway caps and the contact
    lists, from one scan) against a NumPy brute force over every pair, on a dense crowd with mixed radii.

    The lane rule: q counts for p when it is ahead along p's direction to its goal (0 < along < cut-off),
    laterally closer than r_p + r_q, and p is not ahead in q's own lane (two people facing each other). The
    lane's corners (along near the cut-off, lateral near r_p + r_q) lie beyond the cut-off circle: a grid of
    the cut-off alone missed some of them. Contact pairs: closer than r_p + r_q + (v_p + v_q) dt, v each
    agent's top speed (the sub-steps cap it), so that no pair that can touch within the step is left out."""
    from sfm._contact import near_field

    rng = np.random.default_rng(7)
    n, dt = 1500, 0.05
    pos = rng.uniform(0, 20, (n, 2))  # 3.75 P/m²
    goals = pos + rng.normal(0, 1, (n, 2)) * 5
    radius = rng.uniform(0.15, 0.35, n)
    # Slow walkers with wide bodies: the cut-off (0.53 m) is short against the lanes (up to 0.7 m wide).
    state = sfm.State.create(pos, goals, desired_speed=rng.uniform(0.3, 0.6, n), params=CROWD, radius=radius)
    near = near_field(state, CROWD, dt)

    to_goal = goals - pos
    e = to_goal / np.linalg.norm(to_goal, axis=1, keepdims=True)
    v_max = CROWD.max_speed_factor * state.desired_speed.max()
    cutoff = CROWD.headway_gap + CROWD.headway_time * v_max + 1e-6
    r = pos[None, :, :] - pos[:, None, :]  # r[p, q] = x_q - x_p
    along = np.einsum("pqk,pk->pq", r, e)
    lateral = np.abs(r[..., 0] * e[:, None, 1] - r[..., 1] * e[:, None, 0])
    lanes = radius[:, None] + radius[None, :]
    in_lane = (along > 0) & (along < cutoff) & (lateral < lanes)
    np.fill_diagonal(in_lane, False)
    facing = in_lane & (along.T > 0) & (lateral.T < lanes)  # p is also ahead in q's lane (at any distance)
    s = np.where(in_lane & ~facing, along, np.inf).min(axis=1)
    # Yielding: a body within the cone ahead, not walking at p within the same cone, counts as
    # a + (T / T_y) g ahead, g its free gap: the cap is then g / T_y.
    dist = np.hypot(r[..., 0], r[..., 1])
    cos2 = np.cos(CROWD.yield_cone) ** 2
    cone = (along > 0) & (along**2 >= cos2 * dist**2)
    at_p = (along.T > 0) & (along.T**2 >= cos2 * dist**2)  # q's direction has p inside its cone
    yielding = cone & ~at_p
    np.fill_diagonal(yielding, False)
    gap = np.maximum(dist - lanes, 0.0)
    s_yield = CROWD.headway_gap + CROWD.headway_time / CROWD.yield_time * gap
    s_yield = np.where(yielding & (s_yield < cutoff), s_yield, np.inf).min(axis=1)  # within the lane's reach
    assert np.sum(s_yield < s) > n // 10  # the yielding rule decides some caps
    s = np.minimum(s, s_yield)
    want = np.maximum(s - CROWD.headway_gap, 0.0) / CROWD.headway_time
    assert np.sum(np.isfinite(want)) > n // 3  # the rule is exercised
    corner = in_lane & ~facing & (np.hypot(r[..., 0], r[..., 1]) >= 1.3 * cutoff)
    assert corner.sum() > 10  # and so are lane corners well beyond the cut-off circle
    np.testing.assert_array_equal(np.isinf(near.speed_cap), np.isinf(want))
    np.testing.assert_allclose(near.speed_cap, want, rtol=0, atol=1e-9)  # the same products, summed otherwise

    reach = radius + CROWD.max_speed_factor * state.desired_speed * dt
    touch = reach[:, None] + reach[None, :] + 1e-6
    d2 = np.sum(r**2, axis=2)
    start, items = near.contact_start, near.contact_items
    for p in range(n):
        want_p = np.flatnonzero(d2[p] < touch[p] ** 2)
        np.testing.assert_array_equal(items[start[p]:start[p + 1]], want_p[want_p != p])
    global_touch = 2 * radius.max() + 2 * v_max * dt  # the one radius for all of before: longer lists
    assert start[-1] < 0.8 * (np.sum(d2 < global_touch**2) - n)


def test_contact_lists_longer_than_the_scans_slots_equal_a_brute_force() -> None:
    """Contact without lanes (the scene rollout's engine: bodies, no headway rule) on a crowd so dense and fast
    that many agents have more contacts than `near_scan` keeps from its first scan (`_SLOTS`, then scanned
    again): every list equals a NumPy brute force over all pairs, sorted."""
    from sfm import _contact

    rng = np.random.default_rng(3)
    n, dt = 1200, 0.2
    pos = rng.uniform(0, 30, (n, 2))
    params = sfm.Params(body_stiffness=1500.0, walls_hold=True)
    state = sfm.State.create(pos, pos + rng.normal(0, 3, (n, 2)), desired_speed=rng.uniform(0.2, 4.0, n),
                             params=params, radius=rng.uniform(0.15, 0.3, n))
    near = _contact.near_field(state, params, dt)
    assert near.speed_cap is None
    reach = state.radius + params.max_speed_factor * state.desired_speed * dt
    touch = reach[:, None] + reach[None, :] + 1e-6
    d2 = np.sum((pos[None] - pos[:, None]) ** 2, axis=2)
    start, items = near.contact_start, near.contact_items
    counts = np.diff(start)
    assert np.sum(counts > _contact._SLOTS) > n // 4 and np.sum(counts <= _contact._SLOTS) > n // 10
    for p in range(n):
        want = np.flatnonzero(d2[p] < touch[p] ** 2)
        np.testing.assert_array_equal(items[start[p]:start[p + 1]], want[want != p])


@pytest.mark.parametrize("room", ["square", "corner", "wide", "deep"])
def test_a_crowd_leaves_every_closed_room_through_its_door(room: str) -> None:
    """`sfm.verification.door_room`: with routing on, 40 people all get out through a 1 m door within 2 min,
    nobody crosses the wall beside it, and the flow is that of a crowd queueing at a door (above 1 P/(m s)).
    The literature band (1.3-1.9) is the sweep's to judge (`python -m bench.door_flow`, docs/verification.md)."""
    from sfm.verification import door_room

    out = door_room(CROWD, 0.1, room=room, agents=40, seconds=120.0)
    assert out["through"] == 40 and out["wall_crossings"] == 0
    assert out["flow"] > 1.0 and out["closest_m"] >= MIN_GAP


def test_exit_choice_weighs_the_walk_against_the_queue() -> None:
    """`sfm.scenes.exit_choice` on ten people 1-1.9 m from one exit and 8.1-9 m from the other (speed 1 m/s,
    1 P/s per exit): by hand, the nearer exit until its queue makes the walk to the far one quicker (the 8th
    person: 1.7 + 7 s against 8.3 s), then the two alternate by the same sums."""
    from sfm.scenes import exit_choice

    pos = np.column_stack([1.0 + 0.1 * np.arange(10), np.zeros(10)])
    choice = exit_choice(pos, np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([1.0, 1.0]), speed=1.0, flow=1.0)
    assert choice.tolist() == [0, 0, 0, 0, 0, 0, 0, 1, 0, 1]


def test_small_worlds_scanned_whole_give_the_grids_near_field(monkeypatch) -> None:
    """`near_field` scans all pairs of a world of at most `_NEAR_ALL_PAIRS` agents instead of building a grid:
    the caps and the contact lists (sorted) equal the grid's, for 40 dense worlds of 12 agents."""
    from sfm import _contact

    rng = np.random.default_rng(11)
    n = 480
    pos = rng.uniform(0, 3, (n, 2))  # 1.3 P/m² a world
    state = sfm.State.create(pos, pos + rng.normal(0, 3, (n, 2)), rng.normal(0, 0.5, (n, 2)),
                             desired_speed=rng.uniform(0.5, 1.5, n), radius=rng.uniform(0.15, 0.3, n),
                             worlds=np.arange(n) // 12, params=CROWD)
    assert _contact._NEAR_ALL_PAIRS >= 12
    whole = _contact.near_field(state, CROWD, 0.05)
    monkeypatch.setattr(_contact, "_NEAR_ALL_PAIRS", 0)
    grid = _contact.near_field(state, CROWD, 0.05)
    assert np.array_equal(whole.speed_cap, grid.speed_cap)
    assert np.array_equal(whole.contact_start, grid.contact_start)
    assert np.array_equal(whole.contact_items, grid.contact_items)
    assert len(whole.contact_items) > 100 and np.isfinite(whole.speed_cap).sum() > 50  # the rules were exercised


def test_a_step_skips_the_checks_only_for_arrays_that_pass_them() -> None:
    """`sfm._validate.ready`: true for a created state's arrays; false, so that `step` runs the checks that
    name the problem, for each way one array can be wrong."""
    from sfm import _validate

    rng = np.random.default_rng(2)
    n = 7
    s = sfm.State.create(rng.uniform(0, 5, (n, 2)), rng.uniform(0, 5, (n, 2)), rng.normal(0, 1, (n, 2)),
                         kinds=np.r_[np.zeros(n - 1, int), 1], worlds=np.arange(n) % 2, groups=np.full(n, -1),
                         params=CROWD)

    def ready(**change):
        a = dict(positions=s.positions, velocities=s.velocities, goals=s.goals, desired=s.desired_speed,
                 radius=s.radius, kinds=s.kinds, worlds=s.worlds, groups=s.groups) | change
        return _validate.ready(n, (a["positions"], a["velocities"], a["goals"]), (a["desired"], a["radius"]),
                               a["kinds"], sfm.params.N_KINDS, a["worlds"], a["groups"])

    def with_value(array, row, value):
        out = array.copy()
        out[row] = value
        return out

    assert ready() and ready(worlds=None, groups=None)
    wrong = {
        "positions": [with_value(s.positions, 3, np.nan), s.positions.astype(np.float32),
                      np.asfortranarray(s.positions), s.positions[:, :1], s.positions.tolist()],
        "velocities": [with_value(s.velocities, 0, np.inf), s.velocities[:-1]],
        "goals": [with_value(s.goals, 6, -np.inf)],
        "desired": [with_value(s.desired_speed, 2, -0.1), with_value(s.desired_speed, 2, np.nan)],
        "radius": [with_value(s.radius, 1, -0.2), s.radius.astype(np.float32)],
        "kinds": [with_value(s.kinds, 4, 2), with_value(s.kinds, 4, -1), s.kinds.astype(np.int32)],
        "worlds": [with_value(s.worlds, 5, -1)],
        "groups": [with_value(s.groups, 5, -2)],
    }
    for name, values in wrong.items():
        for value in values:
            assert not ready(**{name: value}), name
    # and the step then names the problem, as without the shortcut
    bad = sfm.State(positions=s.positions, velocities=with_value(s.velocities, 0, np.inf), goals=s.goals,
                    kinds=s.kinds, desired_speed=s.desired_speed, ids=s.ids, radius=s.radius)
    with pytest.raises(ValueError, match="velocities has NaN or inf at row 0"):
        sfm.step(bad, 0.05, params=CROWD)


def test_the_near_window_holds_every_yielding_neighbour_when_yielding_is_slower_than_headway(monkeypatch) -> None:
    """With yield_time > headway_time a yielding neighbour counts out to a gap of yield_time v_max plus the lane
    cut-off's 1e-6 scaled by yield_time / headway_time: the window must hold it, else the grid's cell layout
    decides (found by a review: a neighbour just beyond a window of slack 1e-6, seen by the all-pairs scan of a
    small world and not by the grid)."""
    from sfm import _contact

    params = sfm.Params.crowd(headway_time=0.1, yield_time=0.6, max_speed_factor=0.8, body_stiffness=0.0,
                              body_friction=0.0, arrival_radius=0.0)
    goals = np.tile([100.0, 0.0], (3, 1))
    probe = sfm.State.create(np.zeros((3, 2)), goals, desired_speed=1.0, radius=0.2)
    w = _contact.near_window(probe, params, params.dt)
    # the farthest a yielding neighbour counts: 2 r + T_y v_max + 1e-6 T_y / T (here 0.88 + 6e-6 m)
    reach = 0.4 + params.yield_time * params.max_speed_factor + 1e-6 * params.yield_time / params.headway_time
    x1 = w * (1 - 1e-7)  # just below a cell boundary: a neighbour beyond the window is two cells on
    state = sfm.State.create(np.array([[0.0, 0.0], [x1, 0.0], [x1 + reach - 3e-6, 0.0]]), goals, desired_speed=1.0,
                             radius=0.2)
    whole = _contact.near_field(state, params, params.dt)
    monkeypatch.setattr(_contact, "_NEAR_ALL_PAIRS", 0)
    grid = _contact.near_field(state, params, params.dt)
    assert np.array_equal(whole.speed_cap, grid.speed_cap)
    assert np.isfinite(whole.speed_cap[1])  # the third agent does cap the second


@pytest.mark.parametrize("dt", [0.01, 0.05, 0.1])
def test_bodies_stay_apart_where_nobody_is_crushed(dt: float) -> None:
    """Issue 25, item 2 (`Params.hard_bodies`, on in the preset): a walker stopping behind a standing person in a
    corridor too narrow to pass, and 15 against 15 in a 4 m corridor, keep every pair of 0.2 m bodies at least
    0.4 m - 1 cm apart; the spring alone lets them press 2-4 cm into each other. A waiting person bumped by the
    others is not shoved (RiMEA 5 still passes: nobody sets off before its time)."""
    from sfm.verification import counterflow, narrow_corridor, premovement

    spring = replace(CROWD, hard_bodies=False)
    for scenario in (narrow_corridor, counterflow):
        check = scenario(CROWD, dt)
        assert check.passed and check.numbers["closest_m"] >= 0.39, check.line()
    assert min(scenario(spring, dt).numbers["closest_m"] for scenario in (narrow_corridor, counterflow)) < 0.39
    assert premovement(CROWD, dt).passed


def test_hard_bodies_do_not_depend_on_the_thread_count() -> None:
    """The hard-body passes are Jacobi passes (each agent reads the previous pass of everyone, writes its own row):
    one and two threads give the same crowd bit for bit."""
    rng = np.random.default_rng(3)
    pos = np.stack(np.meshgrid(np.arange(25) * 0.42, np.arange(24) * 0.42), -1).reshape(-1, 2)
    pos += rng.uniform(-0.01, 0.01, pos.shape)  # 600 people, 2 cm apart: every body touches its neighbours
    state = sfm.State.create(pos, pos[::-1].copy(), params=CROWD)
    runs = []
    for threads in (1, 2):
        s = state
        for _ in range(10):
            s = sfm.step(s, 0.1, params=CROWD, threads=threads)
        runs.append(s.positions)
    np.testing.assert_array_equal(runs[0], runs[1])
