"""The scene rollout decoder (`learned.model.rollout`): free space is the goal-reaching path, samples and windows are
independent worlds, obstacles hold, and its parameters round-trip."""
from __future__ import annotations

import json
import math
import warnings
from dataclasses import replace

import numpy as np
import pytest
import torch
from shapely.geometry import box

import sfm
from learned.model.networks import goal_path_baseline
from learned.model.rollout import ROLLOUT_FILE, RolloutParams, Robots, Surroundings, roll_out

RNG = np.random.default_rng(0)


def _people(P, k, spread=8.0, seed=0):
    rng = np.random.default_rng(seed)
    last = rng.uniform(0, spread, (P, 2))
    step = rng.normal(0, 0.4, (P, 2))
    goals = last + step * 12 + rng.normal(0, 0.6, (k, P, 2))
    return last, step, goals


@pytest.mark.parametrize("radius, h", [(0.2, 0.02), (0.0, 0.2)])  # bodies: 0.02 s contact sub-steps
def test_alone_in_free_space_the_rollout_is_the_constant_acceleration_path(radius, h):
    # The engine's steps under the tracking alone land on x0 + v0 t + a t (t + h) / 2, the path that reaches
    # the goal at 4.8 s; and that path stays within its bound of goal-CA's 0.4 s version.
    last, step, goals = _people(1, 6)
    out = roll_out(last, step, goals, np.zeros(1, np.int64), RolloutParams(radius=radius))
    T, v0 = 4.8, step / 0.4
    a = 2 * (goals - last - v0 * T) / (T * (T + h))
    t = 0.4 * np.arange(1, 13)[:, None]
    exact = last[:, None] + v0[:, None] * t + a[:, :, None] * (t * (t + h) / 2)
    np.testing.assert_allclose(out, exact, rtol=0, atol=1e-9)
    ca, _ = goal_path_baseline(torch.from_numpy(step), torch.from_numpy(goals - last), 12)
    bound = (0.4 - h) / (4 * (T + h)) * np.linalg.norm(goals - last - v0 * T, axis=-1).max()
    assert np.abs(out - last[None, :, None] - ca.numpy()).max() <= bound + 1e-12
    np.testing.assert_allclose(out[:, :, -1], goals, rtol=0, atol=1e-9)


def test_samples_and_windows_are_independent_worlds():
    # Three windows of 4 people, 5 samples: each (window, sample) rolled out alone gives the same paths.
    last, step, goals = _people(12, 5, spread=3.0)
    window_of = np.repeat(np.arange(3), 4)
    params = RolloutParams()
    walls = sfm.Obstacles.from_geometries([box(1.0, 1.0, 1.5, 2.0)])
    joint = roll_out(last, step, goals, window_of, params, Surroundings(walls))
    for w in range(3):
        rows = window_of == w
        for j in range(5):
            alone = roll_out(last[rows], step[rows], goals[j:j + 1, rows], np.zeros(4, np.int64), params,
                             Surroundings(walls))
            np.testing.assert_allclose(joint[j:j + 1, rows], alone, rtol=0, atol=1e-9)
    # ... and the people of a window do push each other: not the same as everybody alone.
    moved = [np.abs(joint[:, p:p + 1] - roll_out(last[p:p + 1], step[p:p + 1], goals[:, p:p + 1],
                                                  np.zeros(1, np.int64), params, Surroundings(walls))).max()
             for p in range(12)]
    assert max(moved) > 1e-2


def test_per_window_obstacles_equal_separate_calls():
    last, step, goals = _people(6, 3, spread=3.0, seed=1)
    window_of = np.array([0, 0, 1, 1, 2, 2])
    a = sfm.Obstacles.from_geometries([box(1.0, 1.0, 2.0, 2.0)])
    b = sfm.Obstacles.from_geometries([box(0.0, 2.5, 3.0, 2.7)])
    params = RolloutParams()
    joint = roll_out(last, step, goals, window_of, params, Surroundings((a, b, a)))
    for w, obstacles in enumerate((a, b, a)):
        rows = window_of == w
        alone = roll_out(last[rows], step[rows], goals[:, rows], np.zeros(2, np.int64), params,
                         Surroundings(obstacles))
        np.testing.assert_allclose(joint[:, rows], alone, rtol=0, atol=1e-9)


def test_nobody_crosses_a_wall_and_a_standing_robot_is_passed_at_a_distance():
    last, step = np.zeros((1, 2)), np.array([[0.48, 0.0]])
    goals = np.array([5.76, 0.0]) + np.random.default_rng(2).normal(0, 0.3, (20, 1, 2))
    wall = sfm.Obstacles.from_geometries([box(2.0, -3.0, 2.2, 3.0)])
    out = roll_out(last, step, goals, np.zeros(1, np.int64), RolloutParams(), Surroundings(wall))
    assert out[..., 0].max() < 2.0  # every sample stops before the wall
    free = roll_out(last, step, goals, np.zeros(1, np.int64), RolloutParams())
    assert (free[..., 0].max(axis=(1, 2)) > 2.2).all()  # without it every sample goes through
    robot = Robots(np.tile([[1.5, 0.0]], (1, 13, 1)), np.zeros(1, np.int64))
    out = roll_out(last, step, goals, np.zeros(1, np.int64), RolloutParams(), Surroundings(robots=robot))
    closest = np.hypot(*(out[:, 0] - [1.5, 0.0]).transpose(2, 0, 1)).min(axis=1)
    closest_free = np.hypot(*(free[:, 0] - [1.5, 0.0]).transpose(2, 0, 1)).min(axis=1)
    assert (closest > 0.35).all() and (closest_free < 0.35).sum() >= 15
    # The ablation without robots walks through it again.
    off = roll_out(last, step, goals, np.zeros(1, np.int64), RolloutParams().ablated(robots=False),
                   Surroundings(robots=robot))
    np.testing.assert_allclose(off, free, rtol=0, atol=1e-12)


def test_a_wall_of_abutting_pieces_pushes_as_one_wall_without_a_warning():
    # People walking along a wall built of two boxes that meet at x = 2: the rollout takes it merged, so it
    # equals the rollout beside the same wall built whole, and sfm.step has no joint to warn about.
    last, step = np.array([[0.0, 0.3], [0.5, -0.35]]), np.array([[0.48, 0.0], [0.44, 0.0]])
    goals = last + step * 12 + np.random.default_rng(3).normal(0, 0.2, (20, 2, 2))
    pieces = sfm.Obstacles.from_geometries([box(-2.0, 0.5, 2.0, 0.7), box(2.0, 0.5, 8.0, 0.7)])
    whole = sfm.Obstacles.from_geometries([box(-2.0, 0.5, 8.0, 0.7)])
    assert pieces.abutting_pieces == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = roll_out(last, step, goals, np.zeros(2, np.int64), RolloutParams(), Surroundings(pieces))
    ref = roll_out(last, step, goals, np.zeros(2, np.int64), RolloutParams(), Surroundings(whole))
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-9)
    assert out[..., 1].max() < 0.5  # and it holds


@pytest.mark.parametrize("B", [0.1, 0.0125, 0.3])
def test_the_rollouts_obstacle_cut_off_drops_only_what_spec_2_2s_drops(B):
    # SPEC 2.2 skips obstacles beyond 3 m, where the default interaction is exp((0.2 - 3) / 0.1) of its strength;
    # the rollout skips its own (fitted) interaction at the same fraction: the default's cut-off is 3 m, and
    # forces with and without the cut-off differ by at most that fraction of A, on points 0-4 m from the walls.
    params = RolloutParams(obstacle=sfm.Interaction(A=2.0, B=B, d=0.2))
    engine = params.engine()
    assert engine.obstacle_cutoff == pytest.approx(0.2 + 28.0 * B)
    if B == 0.1:
        assert engine.obstacle_cutoff == pytest.approx(sfm.Params().obstacle_cutoff)
    walls = sfm.Obstacles.from_geometries([box(0.0, 0.0, 4.0, 1.0), box(-3.0, 3.0, -2.0, 9.0)])
    pos = np.random.default_rng(1).uniform(-6.0, 8.0, (3000, 2))
    zero = np.zeros_like(pos)
    near = sfm.compute_forces(pos, zero, pos + 1.0, obstacles=walls, params=engine).obstacle
    every = sfm.compute_forces(pos, zero, pos + 1.0, obstacles=walls,
                               params=replace(engine, obstacle_cutoff=40.0)).obstacle
    lost = np.abs(near - every).max()
    assert lost <= 2.0 * 2.0 * math.exp((0.2 - 3.0) / 0.1)  # two walls' worth of the negligible fraction of A
    assert np.abs(every).max() > 1.0  # and the points do feel the walls


def test_a_robot_moves_along_its_plan_and_a_short_plan_holds_its_last_point():
    # A robot that crosses the person's path ahead pushes later than one that stays aside.
    last, step = np.zeros((1, 2)), np.array([[0.48, 0.0]])
    goals = np.array([[[5.76, 0.0]]])
    aside = Robots(np.tile([[3.0, 3.0]], (1, 13, 1)), np.zeros(1, np.int64))
    crossing = Robots(np.concatenate([[[[3.0, 3.0]]], np.tile([[[3.0, 0.0]]], (1, 3, 1))], axis=1),
                      np.zeros(1, np.int64))  # 4 points: the plan ends at (3, 0) and holds it
    far = roll_out(last, step, goals, np.zeros(1, np.int64), RolloutParams(), Surroundings(robots=aside))
    near = roll_out(last, step, goals, np.zeros(1, np.int64), RolloutParams(), Surroundings(robots=crossing))
    assert np.hypot(*(near[0, 0] - [3.0, 0.0]).T).min() > 0.35
    assert np.abs(far[0, 0, :, 1]).max() < 0.05 < np.abs(near[0, 0, :, 1]).max()


def test_rollout_params_round_trip_and_bad_values(tmp_path):
    params = RolloutParams(k_v=3.0, person=sfm.Interaction(A=2.0, B=0.3, d=0.0), person_cutoff=2.0,
                           fit={"trials": 5})
    path = params.save(tmp_path)
    assert path.name == ROLLOUT_FILE
    back = RolloutParams.load(tmp_path)
    assert back == params and back.fit == {"trials": 5}
    assert back.engine().cutoffs == (2.0, 6.0)  # people within 2 m, robots within SPEC's 6 m
    with pytest.raises(ValueError, match="person_cutoff"):
        RolloutParams(person_cutoff=0.0)
    with pytest.raises(ValueError, match="dt must divide"):
        RolloutParams(dt=0.3)
    with pytest.raises(ValueError, match="k_p"):
        RolloutParams(k_p=-1.0)
    (tmp_path / ROLLOUT_FILE).write_text(json.dumps({"k_v": 1.0, "tau": 2.0}))
    with pytest.raises(ValueError, match="unknown rollout parameters"):
        RolloutParams.load(tmp_path)
    with pytest.raises(ValueError, match=r"robot paths must have shape \(R, L \+ 1, 2\)"):
        Robots(np.zeros((2, 2)), np.zeros(2, np.int64))
    with pytest.raises(ValueError, match="disagree"):
        roll_out(np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((3, 1, 2)), np.zeros(2, np.int64), RolloutParams())
