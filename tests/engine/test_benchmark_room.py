"""The engine benchmark's room (`sfm/benchmark_room.py`): counts, density, clearance, goals, seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from sfm.benchmark_room import (
    DENSITY,
    DESIRED_SPEED,
    GOAL_INSET,
    JITTER,
    PILLAR_CLEARANCE,
    counterflow_scene,
)

SIZES = (10, 100, 1000)


@pytest.mark.parametrize("obstacles", [False, True])
@pytest.mark.parametrize("n", SIZES)
def test_exact_count_and_shapes(n: int, obstacles: bool) -> None:
    s = counterflow_scene(n, obstacles=obstacles)
    assert s.n == n
    assert s.positions.shape == s.velocities.shape == s.goals.shape == (n, 2)
    assert np.all(s.velocities == 0.0)
    assert s.desired_speed == DESIRED_SPEED == 1.3
    assert s.side == pytest.approx(max(10.0, math.sqrt(n / 0.7)))
    assert np.all(np.isfinite(s.positions))
    assert np.all((s.positions > 0.0) & (s.positions < s.side))
    # Distinct agents: lattice spacing minus twice the jitter, and never closer than 2 body radii.
    d = np.linalg.norm(s.positions[:, None] - s.positions[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    assert d.min() > 0.6


@pytest.mark.parametrize("n", [100, 1000, 10000])
@pytest.mark.parametrize("obstacles", [False, True])
def test_density(n: int, obstacles: bool) -> None:
    s = counterflow_scene(n, obstacles=obstacles)
    assert s.density == pytest.approx(DENSITY, rel=1e-12)
    # Locally uniform too: a central square of about half the side, its edges on lattice cell
    # boundaries so that the jitter moves no agent across them, holds 0.7 per free m² up to the
    # randomly dropped surplus points (bounded here by 15 %).
    k = round(s.side / s.spacing)
    lo, hi = s.spacing * (k // 4), s.spacing * (k - k // 4)
    inside = np.all((s.positions >= lo) & (s.positions < hi), axis=1).sum()
    box = shapely.box(lo, lo, hi, hi)
    free_area = (hi - lo) ** 2 - sum(p.intersection(box).area for p in s.pillars)
    assert inside / free_area == pytest.approx(DENSITY, rel=0.15)
    # Nearest neighbours sit one lattice spacing apart, up to the jitter.
    d = np.linalg.norm(s.positions[:, None] - s.positions[None], axis=-1) if n <= 1000 else None
    if d is not None:
        np.fill_diagonal(d, np.inf)
        spacing = 1.0 / math.sqrt(DENSITY)
        assert np.median(d.min(axis=1)) == pytest.approx(spacing, rel=2 * JITTER + 0.05)


def test_small_room_keeps_minimum_side() -> None:
    s = counterflow_scene(10, obstacles=True)
    assert s.side == 10.0
    assert s.density == pytest.approx(0.1)


@pytest.mark.parametrize("n", SIZES)
def test_no_agent_near_a_pillar(n: int) -> None:
    s = counterflow_scene(n, obstacles=True)
    assert len(s.pillars) == 20
    pillars = shapely.union_all(s.pillars)
    points = shapely.points(s.positions)
    assert not np.any(shapely.contains(pillars, points))
    assert shapely.distance(pillars, points).min() >= PILLAR_CLEARANCE
    # Every agent and goal lies in the walkable area (room minus pillars).
    walkable = s.walkable_area()
    assert np.all(shapely.contains(walkable, points))
    assert np.all(shapely.contains(walkable, shapely.points(s.goals)))


def test_pillars_and_segments() -> None:
    s = counterflow_scene(1000, obstacles=True)
    for p in s.pillars:
        x0, y0, x1, y1 = p.bounds
        assert (x1 - x0, y1 - y0) == pytest.approx((1.0, 0.6))
        assert p.exterior.is_ccw
    # 5 distinct columns and 4 distinct rows, evenly spaced, inside the room.
    cx = np.unique(np.round([p.centroid.x for p in s.pillars], 9))
    cy = np.unique(np.round([p.centroid.y for p in s.pillars], 9))
    assert cx.size == 5 and cy.size == 4
    assert np.allclose(np.diff(cx), cx[0]) and np.allclose(np.diff(cy), cy[0])
    assert len(s.walls) == 4 and all(len(w.coords) == 2 for w in s.walls)

    seg = s.segments()
    assert seg.shape == (84, 2, 2)
    assert np.allclose(seg[:80], s.pillar_segments()) and np.allclose(seg[80:], s.wall_segments())
    # Segment lengths: each pillar has two 1.0 m and two 0.6 m edges; each wall is one side long.
    lengths = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    assert np.allclose(np.sort(lengths[:80]), [0.6] * 40 + [1.0] * 40)
    assert np.allclose(lengths[80:], s.side)
    # The segments trace exactly the pillar and room boundaries.
    lines = shapely.union_all([shapely.LineString(x) for x in seg])
    boundary = shapely.union_all([p.exterior for p in s.pillars] + [s.room().exterior])
    assert lines.symmetric_difference(boundary).length == pytest.approx(0.0, abs=1e-9)
    assert s.pillar_corners().shape == (20, 4, 2)
    assert len(s.walkable_area().interiors) == 20


def test_without_obstacles_has_no_geometry() -> None:
    s = counterflow_scene(100, obstacles=False)
    assert s.pillars == [] and s.walls == []
    assert s.segments().shape == (0, 2, 2)


@pytest.mark.parametrize("obstacles", [False, True])
@pytest.mark.parametrize("n", SIZES + (7,))
def test_counterflow_goals(n: int, obstacles: bool) -> None:
    s = counterflow_scene(n, obstacles=obstacles)
    right = s.goals[:, 0] > s.side / 2
    assert right.sum() == n // 2
    # The left half of the agents (by x) walks right, the rest walks left.
    assert s.positions[right, 0].max() <= s.positions[~right, 0].min()
    assert np.allclose(s.goals[right, 0], s.side - GOAL_INSET)
    assert np.allclose(s.goals[~right, 0], GOAL_INSET)
    assert np.array_equal(s.goals[:, 1], s.positions[:, 1])
    # Every goal is on the far side: each agent has to cross the room's middle.
    assert np.all(s.positions[right, 0] < s.goals[right, 0])
    assert np.all(s.positions[~right, 0] > s.goals[~right, 0])


@pytest.mark.parametrize("obstacles", [False, True])
def test_seed_determinism(obstacles: bool) -> None:
    a = counterflow_scene(1000, obstacles=obstacles, seed=3)
    b = counterflow_scene(1000, obstacles=obstacles, seed=3)
    c = counterflow_scene(1000, obstacles=obstacles, seed=4)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.goals, b.goals)
    assert not np.array_equal(a.positions, c.positions)
    # The jitter is bounded: every agent stays within 10 % of a spacing of its lattice site.
    offset = a.positions / a.spacing - 0.5
    assert np.abs(offset - np.round(offset)).max() <= JITTER + 1e-9
    if not obstacles:
        assert a.spacing == pytest.approx(a.side / math.ceil(math.sqrt(1000)))


def test_arrays_are_read_only() -> None:
    s = counterflow_scene(10, obstacles=False)
    with pytest.raises(ValueError):
        s.positions[0, 0] = 1.0


@pytest.mark.parametrize("bad", [-1, 2.5, True])
def test_bad_n(bad: object) -> None:
    with pytest.raises(ValueError, match="n must be"):
        counterflow_scene(bad, obstacles=False)  # type: ignore[arg-type]


def test_zero_agents() -> None:
    s = counterflow_scene(0, obstacles=True)
    assert s.n == 0 and s.positions.shape == (0, 2) and s.segments().shape == (84, 2, 2)
