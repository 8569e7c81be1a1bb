"""Behaviour of simulated crowds under the engine (SPEC 2.5): avoidance, walls, reaching goals."""
from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Point, box
from shapely.prepared import prep

import sfm


@pytest.mark.parametrize("delta", ["current", "predicted"])
@pytest.mark.parametrize("offset", [1e-3, 0.05, 0.3])
def test_head_on_agents_swerve_and_pass(delta, offset):
    state = sfm.State.create([[-5.0, 0.0], [5.0, offset]], [[5.0, 0.0], [-5.0, offset]], [[1.3, 0.0], [-1.3, 0.0]])
    _, traj = sfm.rollout(state, 400, params=sfm.Params(delta=delta))  # 20 s
    gap = np.linalg.norm(traj[:, 0] - traj[:, 1], axis=1)
    assert gap.min() > 0.3
    assert np.abs(traj[:, 0, 1]).max() > 0.1  # a visible swerve, not a stop
    assert traj[-1, 0, 0] > 4.0 and traj[-1, 1, 0] < -4.0  # both passed and got home


def test_corridor_walls_are_never_entered():
    walls = [box(-1, 2.0, 31, 3.0), box(-1, -3.0, 31, -2.0)]  # a 4 m wide, 30 m long corridor
    obstacles = sfm.Obstacles.from_geometries(walls)
    rng = np.random.default_rng(0)
    n = 40
    left = rng.random(n) < 0.5
    x0 = np.where(left, rng.uniform(0, 8, n), rng.uniform(22, 30, n))
    positions = np.column_stack([x0, rng.uniform(-1.6, 1.6, n)])
    goals = np.column_stack([np.where(left, 35.0, -5.0), rng.uniform(-1.5, 1.5, n)])  # goals beyond the ends
    state = sfm.State.create(positions, goals, desired_speed=rng.uniform(1.0, 1.6, n))
    _, traj = sfm.rollout(state, 600, obstacles=obstacles)  # 30 s of counter-flow
    union = prep(walls[0].union(walls[1]))
    inside = [union.contains(Point(p)) for p in traj.reshape(-1, 2)]
    assert not any(inside)
    in_corridor = (traj[..., 0] > -1) & (traj[..., 0] < 31)
    assert np.all(np.abs(traj[..., 1])[in_corridor] < 2.0)
    # And they did walk the corridor, not stand still.
    assert np.mean(np.abs(traj[-1, :, 0] - traj[0, :, 0])) > 15.0


def test_crowd_of_200_crossing_a_room_reaches_its_goals():
    side = 24.0
    room = sfm.Obstacles.from_geometries([box(-1, -1, side + 1, side + 1).exterior, ])
    ys = np.linspace(2.0, side - 2.0, 20)
    xs = np.array([1.5, 2.5, 3.5, 4.5, 5.5])
    gx, gy = np.meshgrid(xs, ys)
    left = np.column_stack([gx.ravel(), gy.ravel()])  # 100 agents on the left
    right = left.copy()
    right[:, 0] = side - right[:, 0]
    right[:, 1] += 0.4  # lanes offset from the other group
    positions = np.concatenate([left, right])
    goals = np.concatenate([right - [0, 0.4], left + [0, 0.4]])  # swap sides
    state = sfm.State.create(positions, goals)
    assert len(state) == 200
    _, traj = sfm.rollout(state, 1200, obstacles=room)  # 60 s
    closest = np.linalg.norm(traj - goals[None], axis=2).min(axis=0)
    assert np.all(closest < 0.5), f"{np.sum(closest >= 0.5)} agents never reached their goal"
    assert np.all(np.isfinite(traj))


def test_robot_is_avoided_more_widely_than_a_person():
    """The person <- robot row (A 2.66, d 0.4) keeps people farther from a robot than from a person."""
    def closest(kind):
        s = sfm.State.create([[-5.0, 0.0], [5.0, 0.1]], [[5.0, 0.0], [-5.0, 0.1]], [[1.3, 0.0], [-1.3, 0.0]],
                             kinds=[0, kind])
        _, traj = sfm.rollout(s, 400)
        return np.linalg.norm(traj[:, 0] - traj[:, 1], axis=1).min()

    assert closest(sfm.ROBOT) > closest(sfm.PERSON) + 0.1


def test_agents_can_join_and_leave_between_steps():
    state = sfm.State.create([[0.0, 0.0], [5.0, 0.0]], [[10.0, 0.0], [-5.0, 0.0]])
    state = sfm.step(state)
    state = state.add([[2.0, 3.0]], [[2.0, -3.0]], kinds=[sfm.ROBOT])
    assert state.ids.tolist() == [0, 1, 2] and state.kinds.tolist() == [0, 0, 1]
    state = sfm.step(state).remove(np.array([0]))
    assert state.ids.tolist() == [1, 2]
    state = state.add([[1.0, 1.0]], [[0.0, 0.0]])
    assert state.ids.tolist() == [1, 2, 3]
    final, traj = sfm.rollout(state, 10)
    assert traj.shape == (11, 3, 2) and final.time == pytest.approx(0.05 * 12)


def test_speed_is_clipped_to_the_maximum():
    # An agent deep in a strong obstacle force still moves at most 1.3 x desired speed.
    obstacles = sfm.Obstacles.from_geometries([box(0, 0, 10, 10)])
    state = sfm.State.create([[5.0, 0.2]], [[5.0, 5.0]], desired_speed=1.0)
    state = sfm.step(state, obstacles=obstacles)
    assert np.linalg.norm(state.velocities[0]) == pytest.approx(1.3)
    assert state.velocities[0, 1] < 0  # pushed out through the nearest side


def test_merging_abutting_wall_pieces_removes_the_double_push_at_the_joint() -> None:
    from shapely.geometry import LineString, box

    at = np.array([[5.0, 0.5], [2.0, 0.3], [5.0, -0.4]])  # above the joint, beside it, below it
    zero = np.zeros_like(at)

    def push(geoms, **kw):
        return sfm.compute_forces(at, zero, at, obstacles=sfm.Obstacles.from_geometries(geoms, **kw)).obstacle

    whole = push([LineString([(0, 0), (10, 0)])])
    pieces = [LineString([(0, 0), (5, 0)]), LineString([(10, 0), (5, 0)])]  # abutting, one of them reversed
    # Each chain pushes from its own nearest point: at the joint, twice; exp((0.2 - 0.5)/0.1) * 10 = 0.498 m/s².
    np.testing.assert_allclose(push(pieces)[0], 2 * whole[0], rtol=1e-12)
    np.testing.assert_allclose(push(pieces, merge=True), whole, rtol=1e-12, atol=1e-15)
    # Two abutting boxes merge into one solid: nothing is pushed out along the inner joint.
    left, right = box(0, -2, 5, -1), box(5, -2, 10, -1)
    np.testing.assert_allclose(push([left, right], merge=True), push([box(0, -2, 10, -1)]), rtol=1e-12, atol=1e-15)
    assert len(sfm.Obstacles.from_geometries([left, right], merge=True)) == 1
    with pytest.raises(ValueError, match="obstacle 1"):
        sfm.Obstacles.from_geometries([left, None], merge=True)
    # A single line (one closed ring here) is merged already, and pushes as it did unmerged.
    ring = box(-1, -3, 11, 3).exterior
    np.testing.assert_array_equal(push([ring], merge=True), push([ring]))
