"""Periodic worlds (SPEC 2.8): agents feel and touch each other across the seam, and positions wrap.

The independent reference is the same crowd tiled: three copies side by side (nine for two wrapped axes),
stepped once by the plain engine. Within one step the middle copy's agents meet exactly the neighbours
that the periodic world's images stand for, so their result must equal the periodic step's (to rounding).
"""
import numpy as np
import pytest
from shapely.geometry import LineString

import sfm

L, W = 16.0, 4.0  # a corridor: the period at least twice the 6 m agent cut-off
CROWD = sfm.Params.crowd()
# Walls along the corridor running far past both ends: the same walls near the seam on either side.
WALLS = sfm.Obstacles.from_geometries([LineString([(-3 * L, 0), (4 * L, 0)]), LineString([(-3 * L, W), (4 * L, W)])])


def _crowd(n, seed, width=W, length=L, bidirectional=False):
    """``n`` random walkers, the first two touching across the seam (0.25 m apart: bodies 0.4 m wide)."""
    rng = np.random.default_rng(seed)
    pos = np.column_stack([rng.uniform(0, length, n), rng.uniform(0.3, width - 0.3, n)])
    pos[:2] = [[0.1, width / 2], [length - 0.15, width / 2]]
    heading = np.where(np.arange(n) % 2 == 1, -1.0, 1.0) if bidirectional else np.ones(n)
    vel = np.column_stack([heading * rng.uniform(0.5, 1.2, n), rng.normal(0, 0.1, n)])
    return pos, vel, pos + np.column_stack([heading * 1000.0, np.zeros(n)])


def _tiled(values, shifts, points=True):
    return np.concatenate([values + s if points else values for s in shifts])


@pytest.mark.parametrize("bidirectional", [False, True])
def test_a_periodic_crowd_step_equals_the_middle_of_three_tiles(bidirectional):
    # Dense (2 P/m²): contact lists and headway lanes cross the seam.
    pos, vel, goals = _crowd(int(2.0 * L * W), seed=3, bidirectional=bidirectional)
    state = sfm.State.create(pos, goals, vel, params=CROWD)
    wrapped = sfm.step(state, 0.05, obstacles=WALLS, params=CROWD, periodic=sfm.Periodic(x=(0.0, L)))

    shifts = [np.array([-L, 0.0]), np.zeros(2), np.array([L, 0.0])]
    tiles = sfm.State.create(_tiled(pos, shifts), _tiled(goals, shifts), _tiled(vel, shifts, points=False),
                             params=CROWD)
    middle = sfm.step(tiles, 0.05, obstacles=WALLS, params=CROWD).select(np.repeat([0, 1, 0], len(pos)) == 1)
    np.testing.assert_allclose(wrapped.velocities, middle.velocities, rtol=0, atol=1e-12)
    # Positions agree once the tiled one is wrapped too (nobody gets near the seam by more than a step).
    expected = middle.positions.copy()
    expected[:, 0] %= L
    np.testing.assert_allclose(wrapped.positions, expected, rtol=0, atol=1e-12)


def test_two_wrapped_axes_equal_the_middle_of_nine_tiles():
    side = 13.0
    rng = np.random.default_rng(5)
    n = int(1.5 * side * side)
    pos = rng.uniform(0, side, (n, 2))
    vel = rng.normal(0, 0.6, (n, 2))
    goals = pos + rng.normal(0, 1, (n, 2)) * 100.0
    state = sfm.State.create(pos, goals, vel, params=CROWD)
    wrapped = sfm.step(state, 0.05, params=CROWD, periodic=sfm.Periodic(x=(0.0, side), y=(0.0, side)))

    shifts = [np.array([i, j]) * side for i in (-1, 0, 1) for j in (-1, 0, 1)]
    tiles = sfm.State.create(_tiled(pos, shifts), _tiled(goals, shifts), _tiled(vel, shifts, points=False),
                             params=CROWD)
    middle = sfm.step(tiles, 0.05, params=CROWD).select(np.repeat(np.arange(9) == 4, n))
    np.testing.assert_allclose(wrapped.velocities, middle.velocities, rtol=0, atol=1e-12)
    np.testing.assert_allclose(wrapped.positions, middle.positions % side, rtol=0, atol=1e-12)


def test_periodic_forces_equal_the_middle_of_three_tiles():
    # compute_forces with the paper's parameters, bins in the heading frame; positions given outside the
    # range count as their wrapped copies for the agent forces.
    pos, vel, goals = _crowd(60, seed=8)
    pos[:5, 0] += L  # five agents given one period to the right
    periodic = sfm.compute_forces(pos, vel, goals, n_bins=6, bin_frame="heading", periodic=sfm.Periodic(x=(0.0, L)))
    inside = pos.copy()
    inside[:, 0] %= L
    shifts = [np.array([-L, 0.0]), np.zeros(2), np.array([L, 0.0])]
    tiles = sfm.compute_forces(_tiled(inside, shifts), _tiled(vel, shifts, points=False), _tiled(goals, shifts),
                               n_bins=6, bin_frame="heading")
    rows = slice(len(pos), 2 * len(pos))
    np.testing.assert_allclose(periodic.agent, tiles.agent[rows], rtol=0, atol=1e-12)
    np.testing.assert_allclose(periodic.agent_bins, tiles.agent_bins[rows], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(periodic.time_to_collision, tiles.time_to_collision[rows])
    assert np.abs(periodic.agent[:5]).max() > 0  # the moved agents do feel their neighbours


def test_a_shifted_crowd_walks_the_same_as_the_original():
    # Ten crowd steps of a dense periodic corridor and of the same corridor shifted by 7.25 m along it
    # (wrapped): the same walk to rounding. Without images the agents near either seam would differ.
    pos, vel, goals = _crowd(int(1.5 * L * W), seed=11)
    shift = 7.25
    moved = pos.copy()
    moved[:, 0] = (moved[:, 0] + shift) % L
    periodic = sfm.Periodic(x=(0.0, L))
    _, a = sfm.rollout(sfm.State.create(pos, goals, vel, params=CROWD), 10, 0.05, obstacles=WALLS, params=CROWD,
                       periodic=periodic)
    _, b = sfm.rollout(sfm.State.create(moved, moved + (goals - pos), vel, params=CROWD), 10, 0.05, obstacles=WALLS,
                       params=CROWD, periodic=periodic)
    dx = (b[..., 0] - shift - a[..., 0] + L / 2) % L - L / 2
    assert np.abs(dx).max() < 1e-9
    assert np.abs(b[..., 1] - a[..., 1]).max() < 1e-9


def test_an_agent_crossing_the_seam_is_wrapped_and_keeps_its_goal_ahead():
    periodic = sfm.Periodic(x=(-8.0, 8.0))
    state = sfm.State.create([[7.9, 1.0]], [[20.0, 1.0]], [[1.0, 0.0]])
    _, traj = sfm.rollout(state, 10, 0.05, periodic=periodic)
    final = sfm.step(state, 0.5, periodic=periodic)  # one long step across the seam
    plain = sfm.step(state, 0.5)
    assert -8.0 <= traj[:, 0, 0].min() and traj[:, 0, 0].max() < 8.0
    assert traj[-1, 0, 0] < -7.5  # came back in on the left
    assert plain.positions[0, 0] > 8.0
    np.testing.assert_allclose(final.positions, plain.positions - [16.0, 0.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(final.goals, plain.goals - [16.0, 0.0], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(final.velocities, plain.velocities)


def test_periodic_worlds_step_like_each_world_alone():
    k, n = 3, 50
    periodic = sfm.Periodic(x=(0.0, L))
    crowds = [_crowd(n, seed=20 + j) for j in range(k)]
    joint = sfm.State.create(np.concatenate([c[0] for c in crowds]), np.concatenate([c[2] for c in crowds]),
                             np.concatenate([c[1] for c in crowds]), worlds=np.repeat(np.arange(k), n))
    _, together = sfm.rollout(joint, 5, 0.05, obstacles=WALLS, params=CROWD, periodic=periodic)
    for j, (pos, vel, goals) in enumerate(crowds):
        _, alone = sfm.rollout(sfm.State.create(pos, goals, vel), 5, 0.05, obstacles=WALLS, params=CROWD,
                               periodic=periodic)
        np.testing.assert_allclose(together[:, j * n:(j + 1) * n], alone, rtol=0, atol=1e-12)


def test_bad_periodic_worlds_are_refused():
    state = sfm.State.create([[0.0, 0.0], [1.0, 0.0]], [[5.0, 0.0], [5.0, 0.0]])
    with pytest.raises(ValueError, match="shorter than twice"):
        sfm.step(state, periodic=sfm.Periodic(x=(0.0, 10.0)))  # 10 m < 2 x 6 m cut-off
    with pytest.raises(ValueError, match="lo < hi"):
        sfm.Periodic(x=(5.0, 5.0))
    with pytest.raises(ValueError, match="needs"):
        sfm.Periodic()
    with pytest.raises(ValueError, match="pair"):
        sfm.Periodic(y=3.0)
    with pytest.raises(ValueError, match="sfm.Periodic"):
        sfm.step(state, periodic=(0.0, 20.0))
    routed = state.with_routes(sfm.Routes.of({0: [[3.0, 0.0], [5.0, 0.0]]}))
    with pytest.raises(ValueError, match="routed"):
        sfm.step(routed, periodic=sfm.Periodic(x=(0.0, 20.0)))


def test_hard_bodies_hold_across_the_seam() -> None:
    """Two people walking at each other across the seam of a 14 m ring, slightly offset: with hard bodies
    (`Params.hard_bodies`, the crowd preset's) their centres, measured across the seam, never come closer than
    0.4 m - 1 cm; with the spring alone they do (the image's shift enters the hard-body passes as it does the
    contact)."""
    ring = sfm.Periodic(x=(0.0, 14.0))
    closest = {}
    for hard in (False, True):
        params = sfm.Params.crowd(hard_bodies=hard, headway_time=0.0, yield_time=0.0)
        state = sfm.State.create([[12.0, 0.0], [2.0, 0.05]], [[26.0, 0.0], [-12.0, 0.05]], params=params,
                                 desired_speed=1.3)
        best = np.inf
        for _ in range(120):
            state = sfm.step(state, 0.05, params=params, periodic=ring)
            dx = (state.positions[1, 0] - state.positions[0, 0] + 7.0) % 14.0 - 7.0
            best = min(best, float(np.hypot(dx, state.positions[1, 1] - state.positions[0, 1])))
        closest[hard] = best
    assert closest[True] >= 0.39 and closest[False] < 0.39, closest
