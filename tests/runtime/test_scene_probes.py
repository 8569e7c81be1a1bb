"""Probes of the shipped predictors in scenes a robot meets: each states a physical expectation and can fail.

Every split's shipped weights (with their fitted scene rollout, the predictor's default decoder), 20 samples of
1000 -> 20 k-means goals, seed 0. Where a probe's point is that the scene changes the samples, the same call
without the robot, the wall or the other person is the reference, and it must look different.
"""
from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import LineString, box

import sfm
from learned import Predictor
from learned.protocol.data import SCENES

STEP = 0.4


@pytest.fixture(scope="module", params=SCENES)
def predictor(request) -> Predictor:
    p = Predictor.from_pretrained(request.param, threads=1)
    assert p.path == "rollout", "the shipped weights carry a fitted rollout"
    return p


def _walker(start, velocity, steps=8) -> np.ndarray:
    """8 observed positions, the last one at ``start``, at constant ``velocity`` (m/s)."""
    t = (np.arange(steps) - (steps - 1)) * STEP
    return np.asarray(start, float) + t[:, None] * np.asarray(velocity, float)


def _predict(predictor, tracks, **kwargs):
    return predictor.predict(np.stack(tracks), samples=20, sampling="kmeans", seed=0, **kwargs)


def _closest(samples, point) -> np.ndarray:
    """``[k]`` each sample's closest distance (m) to a point."""
    return np.hypot(*(samples - np.asarray(point)).transpose(2, 0, 1)).min(axis=1)


def _crosses(samples, start, geometry) -> np.ndarray:
    """``[k]`` whether each sample's path (from ``start``) meets ``geometry``."""
    return np.array([LineString(np.vstack([start, s])).intersects(geometry) for s in samples])


def test_a_robot_standing_on_the_path_is_passed_by_all_but_one_sample(predictor):
    walk = _walker([0.0, 0.0], [1.2, 0.0])
    free = _predict(predictor, [walk])
    robot = _predict(predictor, [walk], robots=[[1.5, 0.0]])
    assert (_closest(free.samples[:, 0], [1.5, 0.0]) < 0.35).sum() >= 15  # without it: through it
    assert (_closest(robot.samples[:, 0], [1.5, 0.0]) < 0.35).sum() <= 1


def test_a_robot_plan_changes_what_the_person_does(predictor):
    # The robot walks toward the person along its path, or steps aside: only the first one moves the samples.
    walk = _walker([0.0, 0.0], [1.2, 0.0])
    robots = [[4.0, 0.0]]
    toward = np.column_stack([4.0 - 0.25 * np.arange(1, 13), np.zeros(12)])
    aside = np.column_stack([np.full(12, 4.0), 0.5 * np.arange(1, 13)])
    r_toward = _predict(predictor, [walk], robots=robots, robot_plans=toward[None])
    r_aside = _predict(predictor, [walk], robots=robots, robot_plans=aside[None])
    gap = [np.hypot(*(r.samples[:, 0] - plan[None]).transpose(2, 0, 1)).min() for r, plan in
           ((r_toward, toward), (r_aside, aside))]
    assert min(gap) > 0.35  # nobody walks into the robot along either plan
    lateral = [np.abs(r.samples[:, 0, :, 1]).mean() for r in (r_toward, r_aside)]
    assert lateral[0] > lateral[1] + 0.05  # the oncoming robot pushes the person off its line


def test_no_sample_crosses_a_wall_two_metres_ahead(predictor):
    walk = _walker([0.0, 0.0], [1.2, 0.0])
    wall = box(2.0, -4.0, 2.2, 4.0)
    free = _predict(predictor, [walk])
    walled = _predict(predictor, [walk], obstacles=sfm.Obstacles.from_geometries([wall]))
    assert _crosses(free.samples[:, 0], [0, 0], wall).sum() >= 15
    assert not _crosses(walled.samples[:, 0], [0, 0], wall).any()


def test_a_head_on_pair_does_not_collide(predictor):
    a = _walker([0.0, 0.0], [1.2, 0.0])
    b = _walker([5.0, 0.1], [-1.2, 0.0])
    r = _predict(predictor, [a, b])
    gaps = np.hypot(*(r.samples[:, 0] - r.samples[:, 1]).transpose(2, 0, 1)).min(axis=1)
    assert (gaps < 0.3).sum() <= 2


def test_through_a_doorway_and_never_through_its_wall(predictor):
    # A wall across the path with a 1.2 m door 0.4 m to the side: samples that get past the wall's line
    # went through the door.
    walk = _walker([0.0, 0.0], [1.2, 0.0])
    door = (-0.2, 1.0)
    pieces = [box(2.5, -4.0, 2.7, door[0]), box(2.5, door[1], 2.7, 4.0)]
    r = _predict(predictor, [walk], obstacles=sfm.Obstacles.from_geometries(pieces))
    for piece in pieces:
        assert not _crosses(r.samples[:, 0], [0, 0], piece).any()
    past = r.samples[:, 0, :, 0].max(axis=1) > 2.7
    assert past.sum() >= 10  # the door is open: most samples still get through


def test_a_fast_walker_behind_a_slow_one_keeps_its_distance(predictor):
    slow = _walker([1.5, 0.0], [0.5, 0.0])
    fast = _walker([0.0, 0.0], [1.5, 0.0])
    r = _predict(predictor, [slow, fast])
    gaps = np.hypot(*(r.samples[:, 0] - r.samples[:, 1]).transpose(2, 0, 1)).min(axis=1)
    assert (gaps < 0.3).sum() <= 2


def test_walking_along_a_wall_neither_crosses_it_nor_is_pushed_off_the_path(predictor):
    walk = _walker([0.0, 0.0], [1.2, 0.0])
    wall = box(-5.0, 0.5, 10.0, 0.7)  # 0.5 m to the left, parallel
    free = _predict(predictor, [walk])
    along = _predict(predictor, [walk], obstacles=sfm.Obstacles.from_geometries([wall]))
    assert not _crosses(along.samples[:, 0], [0, 0], wall).any()
    # Samples that stayed clear of the wall without it are moved by at most a few centimetres.
    clear = free.samples[:, 0, :, 1].max(axis=1) < 0.2
    assert clear.sum() >= 5
    assert np.abs(along.samples[clear, 0] - free.samples[clear, 0]).max() < 0.1
