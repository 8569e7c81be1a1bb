"""Bad input gets a clear error; edge cases (N = 0, 1, coincident agents, inside obstacles) stay finite."""
from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import LineString, Point, Polygon, box

import sfm


def _scene(n=3):
    rng = np.random.default_rng(0)
    return rng.uniform(0, 5, (n, 2)), rng.normal(0, 1, (n, 2)), rng.uniform(0, 5, (n, 2))


@pytest.mark.parametrize("name", ["positions", "velocities", "goals"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nan_and_inf_are_named_with_their_row(name, bad):
    x, v, g = _scene(5)
    arrays = dict(positions=x, velocities=v, goals=g)
    arrays[name][3, 1] = bad
    with pytest.raises(ValueError, match=f"{name} has NaN or inf at row 3"):
        sfm.compute_forces(arrays["positions"], arrays["velocities"], arrays["goals"])


def test_wrong_shapes_and_lengths():
    x, v, g = _scene(4)
    with pytest.raises(ValueError, match=r"positions must have shape \(N, 2\), got \(4, 3\)"):
        sfm.compute_forces(np.zeros((4, 3)), v, g)
    with pytest.raises(ValueError, match="velocities has 3 rows but positions has 4"):
        sfm.compute_forces(x, v[:3], g)
    with pytest.raises(ValueError, match="goals has 5 rows"):
        sfm.compute_forces(x, v, np.zeros((5, 2)))
    with pytest.raises(ValueError, match=r"desired_speed must be a scalar or have shape \(4,\)"):
        sfm.compute_forces(x, v, g, desired_speed=np.ones(3))
    with pytest.raises(ValueError, match="kinds must have shape"):
        sfm.compute_forces(x, v, g, kinds=[0, 1])
    with pytest.raises(ValueError, match="numeric array"):
        sfm.compute_forces([["a", "b"]], [[0, 0]], [[0, 0]])


def test_negative_speeds_and_bad_kinds():
    x, v, g = _scene(4)
    with pytest.raises(ValueError, match="desired_speed is negative at row 2"):
        sfm.compute_forces(x, v, g, desired_speed=[1.0, 1.0, -0.1, 1.0])
    with pytest.raises(ValueError, match="k is negative at row 0"):
        sfm.compute_forces(x, v, g, k=[-1.0, 1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="desired_speed has NaN or inf at row 1"):
        sfm.compute_forces(x, v, g, desired_speed=[1.0, np.nan, 1.0, 1.0])
    with pytest.raises(ValueError, match="kinds has 2 at row 1"):
        sfm.compute_forces(x, v, g, kinds=[0, 2, 0, 0])
    with pytest.raises(ValueError, match="kinds must be integers"):
        sfm.compute_forces(x, v, g, kinds=[0, 0.5, 0, 0])


def test_bad_options():
    x, v, g = _scene(3)
    with pytest.raises(ValueError, match="bin_frame"):
        sfm.compute_forces(x, v, g, bin_frame="robot")
    with pytest.raises(ValueError, match="n_bins"):
        sfm.compute_forces(x, v, g, n_bins=0)
    with pytest.raises(ValueError, match="neighbor_search"):
        sfm.compute_forces(x, v, g, neighbor_search="kdtree")
    with pytest.raises(ValueError, match="obstacles must be an sfm.Obstacles"):
        sfm.compute_forces(x, v, g, obstacles=[box(0, 0, 1, 1)])
    with pytest.raises(ValueError, match="Params.B must be > 0|Interaction.B must be > 0"):
        sfm.Params(obstacle=sfm.Interaction(A=1.0, B=0.0, d=0.0))
    with pytest.raises(ValueError, match="Params.t_min must be > 0"):
        sfm.Params(t_min=0.0)
    with pytest.raises(ValueError, match="Params.delta"):
        sfm.Params(delta="future")
    with pytest.raises(ValueError, match="Params.agent_cutoff must be finite"):
        sfm.Params(agent_cutoff=float("nan"))
    with pytest.raises(ValueError, match=r"Params.rear_push must be in \[0, 1\]"):
        sfm.Params(rear_push=1.5)
    with pytest.raises(ValueError, match="Params.yield_time must be >= 0"):
        sfm.Params(yield_time=-0.1)
    with pytest.raises(ValueError, match="Params.yield_cone must be in"):
        sfm.Params(yield_cone=math.pi / 2)
    for bad in (0.0, -2.0, True, "2"):
        with pytest.raises(ValueError, match="Params.person_cutoff must be None or a finite number > 0"):
            sfm.Params(person_cutoff=bad)
    with pytest.raises(ValueError, match="Params.person_cutoff must be finite"):
        sfm.Params(person_cutoff=math.inf)
    assert sfm.Params(person_cutoff=2).cutoffs == (2.0, 6.0) and sfm.Params().cutoffs == (6.0, 6.0)


@pytest.mark.parametrize("n", [0, 1])
def test_zero_and_one_agent(n):
    x, v, g = _scene(n)
    obstacles = sfm.Obstacles.from_geometries([box(1, 1, 2, 2)])
    f = sfm.compute_forces(x, v, g, obstacles=obstacles)
    assert f.total.shape == (n, 2) and f.agent_bins.shape == (n, 4, 2) and f.obstacle_bins.shape == (n, 4, 2)
    assert np.all(f.agent == 0.0) and np.all(np.isfinite(f.total))
    empty = sfm.compute_forces(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)))
    assert len(empty) == 0
    state = sfm.State.create(x, g)
    final, traj = sfm.rollout(state, 3, obstacles=obstacles)
    assert traj.shape == (4, n, 2)


def test_coincident_agents_get_no_force_from_each_other_and_no_nan():
    x = np.array([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0], [3.0, 1.0]])
    v = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 0.0], [-1.0, 0.0]])
    f = sfm.compute_forces(x, v, x + 5.0)
    g = sfm.compute_forces(x[[0, 3]], v[[0, 3]], x[[0, 3]] + 5.0)
    assert np.all(np.isfinite(f.total))
    np.testing.assert_allclose(f.agent[0], g.agent[0], rtol=1e-14)  # only agent 3 acts on agent 0


def test_agents_inside_and_on_obstacles_get_finite_forces():
    obstacles = sfm.Obstacles.from_geometries([box(0, 0, 2, 2), LineString([(5, 0), (5, 4)])])
    x = np.array([[1.0, 1.0], [0.0, 1.0], [2.0, 2.0], [5.0, 1.0], [5.0, 4.0], [1.0, 1e-12]])
    f = sfm.compute_forces(x, np.zeros_like(x), x, obstacles=obstacles)
    assert np.all(np.isfinite(f.total)) and np.all(np.isfinite(f.obstacle_bins))
    assert np.all(np.linalg.norm(f.obstacle, axis=1) > 0)
    assert f.obstacle[1, 0] < 0  # on the left side of the box: pushed out to -x
    assert f.obstacle[3, 0] < 0  # on the wall, which runs +y: pushed to its left, -x


def test_invalid_and_empty_geometries_are_named():
    bowtie = Polygon([(0, 0), (1, 1), (1, 0), (0, 1)])
    with pytest.raises(ValueError, match="obstacle 1 is not a valid polygon: Self-intersection"):
        sfm.Obstacles.from_geometries([box(0, 0, 1, 1), bowtie])
    with pytest.raises(ValueError, match="obstacle 0 is empty"):
        sfm.Obstacles.from_geometries([Polygon()])
    with pytest.raises(ValueError, match="obstacle 0 is a Point"):
        sfm.Obstacles.from_geometries([Point(0, 0)])
    with pytest.raises(ValueError, match="obstacle 2 is a list"):
        sfm.Obstacles.from_geometries([box(0, 0, 1, 1), box(2, 2, 3, 3), [(0, 0), (1, 1)]])
    with pytest.raises(ValueError, match="fewer than 2 distinct points"):
        sfm.Obstacles.from_geometries([LineString([(0, 0), (0, 0)])])
    with pytest.raises(ValueError, match="non-finite"):
        sfm.Obstacles.from_geometries([LineString([(0, 0), (np.nan, 1)])])


def test_state_validation():
    with pytest.raises(ValueError, match="goals has 1 rows but positions has 2"):
        sfm.State.create([[0, 0], [1, 1]], [[0, 0]])
    state = sfm.State.create([[0, 0], [1, 1]], [[0, 0], [1, 1]])
    with pytest.raises(ValueError, match="dt must be a positive finite number"):
        sfm.step(state, dt=-0.1)
    with pytest.raises(ValueError, match="remove index out of range"):
        state.remove(np.array([5]))
    with pytest.raises(ValueError, match="steps must be a non-negative integer"):
        sfm.rollout(state, -1)


def test_goal_force_takes_scalars_and_other_dtypes():
    """`sfm.goal_force` (SPEC 2.1) broadcasts a scalar speed and k and reads float32 arrays as float64; an
    agent on its goal gets ``-k v``."""
    rng = np.random.default_rng(3)
    pos = rng.normal(size=(50, 2))
    goals = pos + rng.normal(size=(50, 2))
    goals[:3] = pos[:3]
    vel = rng.normal(size=(50, 2))
    e = (goals - pos) / np.maximum(np.linalg.norm(goals - pos, axis=1), 1e-300)[:, None]
    e[:3] = 0.0
    want = 1.52 * (1.3 * e - vel)
    np.testing.assert_allclose(sfm.goal_force(pos, vel, goals, 1.3, 1.52), want, rtol=1e-12, atol=1e-12)
    got32 = sfm.goal_force(pos.astype(np.float32), vel.astype(np.float32), goals.astype(np.float32),
                           np.full(50, 1.3), np.full(50, 1.52))
    assert got32.dtype == np.float64
    np.testing.assert_allclose(got32, want, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(sfm.goal_force(pos[:3], vel[:3], goals[:3], 1.3, 1.52), -1.52 * vel[:3])
    with pytest.raises(ValueError, match="velocities has 1 rows"):
        sfm.goal_force(pos, vel[:1], goals, 1.3, 1.52)  # no silent broadcast (nor a read past the array)
    with pytest.raises(ValueError, match="goals must have shape"):
        sfm.goal_force(pos, vel, goals[0], 1.3, 1.52)
    with pytest.raises(ValueError, match="desired_speed must be a scalar or have shape"):
        sfm.goal_force(pos, vel, goals, np.full(3, 1.3), 1.52)
    with pytest.raises(ValueError, match="k is negative"):
        sfm.goal_force(pos, vel, goals, 1.3, -1.0)
