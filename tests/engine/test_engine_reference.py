"""The compiled engine against the slow NumPy reference of SPEC 2.1-2.6 (tests/reference.py)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import sfm
from sfm.neighbors import CellGrid
from tests import reference
from tests.scenes import random_obstacles, random_scene

RTOL = 1e-9


def assert_rows_close(actual, expected, scale, what):
    """Each row equal to 1e-9 of the summed magnitude of its contributions (and of its own size)."""
    actual = actual.reshape(len(actual), -1)
    expected = expected.reshape(len(expected), -1)
    bound = RTOL * (np.abs(expected).max(axis=1) + scale) + 1e-300
    err = np.abs(actual - expected).max(axis=1) if actual.size else np.zeros(0)
    bad = np.flatnonzero(err > bound)
    assert bad.size == 0, f"{what}: row {bad[:5]} differs by {err[bad[:5]]} (bound {bound[bad[:5]]})"


VARIANTS = [
    dict(),
    dict(delta="predicted"),
    dict(agent_model="helbing"),
    dict(t_min=0.3, cone_angle=1.2),
    dict(cone_angle=2.0, delta="predicted"),  # a cone wider than pi/2
]


@pytest.mark.parametrize("variant", range(len(VARIANTS)))
@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("bin_frame", ["world", "heading"])
def test_engine_equals_reference(seed, variant, bin_frame):
    rng = np.random.default_rng(1000 * variant + seed)
    scene = random_scene(rng, n=int(rng.integers(2, 45)))
    geometries = random_obstacles(rng, 12.0)
    params = dataclasses.replace(sfm.Params(), **VARIANTS[variant])
    n_bins = int(rng.integers(1, 9))
    got = sfm.compute_forces(
        scene["positions"], scene["velocities"], scene["goals"],
        obstacles=sfm.Obstacles.from_geometries(geometries), params=params, kinds=scene["kinds"],
        desired_speed=scene["desired_speed"], n_bins=n_bins, bin_frame=bin_frame, headings=scene["headings"],
    )
    want = reference.forces(
        scene["positions"], scene["velocities"], scene["goals"], geometries=geometries, params=params,
        kinds=scene["kinds"], desired_speed=scene["desired_speed"], n_bins=n_bins, bin_frame=bin_frame,
        headings=scene["headings"],
    )
    # The scenes must exercise what they claim to: inside obstacles, robots, standing agents, interactions.
    assert np.any(want["obstacle_scale"] > 0)
    assert np.any(want["agent_scale"] > 0) or len(scene["positions"]) < 5
    scale_all = want["agent_scale"] + want["obstacle_scale"] + want["goal_scale"]
    assert_rows_close(got.goal, want["goal"], want["goal_scale"], "goal")
    assert_rows_close(got.agent, want["agent"], want["agent_scale"], "agent")
    assert_rows_close(got.obstacle, want["obstacle"], want["obstacle_scale"], "obstacle")
    assert_rows_close(got.total, want["total"], scale_all, "total")
    assert_rows_close(got.agent_bins, want["agent_bins"], want["agent_scale"], "agent_bins")
    assert_rows_close(got.obstacle_bins, want["obstacle_bins"], want["obstacle_scale"], "obstacle_bins")
    np.testing.assert_allclose(np.cos(got.headings), np.cos(want["headings"]), atol=1e-12)
    np.testing.assert_allclose(np.sin(got.headings), np.sin(want["headings"]), atol=1e-12)


def test_reference_scenes_put_agents_inside_obstacles():
    """Guard on the generator: some agents of these scenes stand inside polygons."""
    from shapely.geometry import Point

    inside = 0
    for seed in range(6):
        rng = np.random.default_rng(seed)
        scene = random_scene(rng, n=int(rng.integers(2, 45)))
        geometries = random_obstacles(rng, 12.0)
        polys = [g for g in geometries if g.geom_type in ("Polygon", "MultiPolygon")]
        inside += sum(any(p.contains(Point(x)) for p in polys) for x in scene["positions"])
    assert inside > 0


@pytest.mark.parametrize("seed", range(4))
def test_grid_equals_all_pairs(seed):
    rng = np.random.default_rng(seed)
    n = 1500
    side = np.sqrt(n / 0.7)
    positions = rng.uniform(0, side, (n, 2))
    positions[:20] = positions[20:40]  # coincident agents
    velocities = rng.normal(0, 1, (n, 2))
    goals = rng.uniform(0, side, (n, 2))
    kinds = (rng.random(n) < 0.05).astype(int)
    for params in (sfm.Params(), sfm.Params(agent_model="helbing"), sfm.Params(agent_cutoff=2.5)):
        grid = sfm.compute_forces(positions, velocities, goals, params=params, kinds=kinds)
        full = sfm.compute_forces(positions, velocities, goals, params=params, kinds=kinds, neighbor_search="all_pairs")
        np.testing.assert_allclose(grid.agent, full.agent, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(grid.agent_bins, full.agent_bins, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(grid.time_to_collision, full.time_to_collision)


@pytest.mark.parametrize("cutoff", [0.5, 2.0, 7.0])
def test_neighbor_pairs_equal_brute_force(cutoff):
    rng = np.random.default_rng(3)
    positions = rng.uniform(0, 30, (700, 2))
    positions[-5:] = positions[:5]
    d = np.linalg.norm(positions[:, None] - positions[None], axis=-1)
    i, j = np.nonzero(np.triu(d < cutoff, k=1))
    brute = np.column_stack([i, j])
    np.testing.assert_array_equal(reference.neighbor_pairs(positions, cutoff, CellGrid.build(positions, cutoff)), brute)
    np.testing.assert_array_equal(reference.neighbor_pairs(positions, cutoff, CellGrid.all_pairs(len(positions))),
                                  brute)


def test_grid_survives_far_spread_agents():
    """Two agents 1e7 m apart must not allocate a giant grid; forces stay those of all pairs."""
    positions = np.array([[0.0, 0.0], [1e7, 1e7], [1.0, 0.0], [1e7 + 1, 1e7]])
    velocities = np.array([[1.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [-1.0, 0.0]])
    grid = CellGrid.build(positions, 6.0)
    assert grid.nx * grid.ny <= 4 * (4 * len(positions) + 16)
    a = sfm.compute_forces(positions, velocities, positions + 10)
    b = sfm.compute_forces(positions, velocities, positions + 10, neighbor_search="all_pairs")
    np.testing.assert_allclose(a.agent, b.agent, rtol=1e-12)
    assert np.all(np.linalg.norm(a.agent, axis=1) > 0)


@pytest.mark.parametrize("delta, person_cutoff", [("current", None), ("predicted", None), ("current", 2.0),
                                                   ("predicted", 9.0)])
def test_engine_equals_reference_through_the_cell_grid(delta, person_cutoff):
    """Scenes above the small-scene threshold take the cell grid; they too equal the reference, also with a
    cut-off of its own for people as neighbours (shorter and longer than the robots' 6 m)."""
    rng = np.random.default_rng(77)
    scene = random_scene(rng, n=160, size=25.0)
    geometries = random_obstacles(rng, 25.0)
    params = sfm.Params(delta=delta, person_cutoff=person_cutoff)
    got = sfm.compute_forces(scene["positions"], scene["velocities"], scene["goals"],
                             obstacles=sfm.Obstacles.from_geometries(geometries), params=params,
                             kinds=scene["kinds"], desired_speed=scene["desired_speed"], bin_frame="heading",
                             headings=scene["headings"])
    want = reference.forces(scene["positions"], scene["velocities"], scene["goals"], geometries=geometries,
                            params=params, kinds=scene["kinds"], desired_speed=scene["desired_speed"],
                            bin_frame="heading", headings=scene["headings"])
    assert CellGrid.build(scene["positions"], params.agent_cutoff).nx > 1
    assert_rows_close(got.agent, want["agent"], want["agent_scale"], "agent")
    assert_rows_close(got.agent_bins, want["agent_bins"], want["agent_scale"], "agent_bins")
    assert_rows_close(got.total, want["total"], want["agent_scale"] + want["obstacle_scale"] + want["goal_scale"], "total")


def test_a_person_cut_off_among_people_alone_is_the_agent_cut_off():
    """Without robots every neighbour is a person: ``person_cutoff = c`` is ``agent_cutoff = c`` exactly (the grid
    of the person cut-off), and with one robot in the scene the robot still acts from beyond ``c``."""
    rng = np.random.default_rng(5)
    scene = random_scene(rng, n=300, size=30.0)
    people = np.zeros(300, np.int64)
    args = (scene["positions"], scene["velocities"], scene["goals"])
    short = sfm.compute_forces(*args, params=sfm.Params(person_cutoff=2.0), kinds=people)
    same = sfm.compute_forces(*args, params=sfm.Params(agent_cutoff=2.0), kinds=people)
    np.testing.assert_array_equal(short.agent, same.agent)
    six = sfm.compute_forces(*args, params=sfm.Params(), kinds=people)
    assert np.abs(short.agent - six.agent).max() > 1e-3  # the cut-off matters in this scene
    robot = people.copy()
    robot[0] = 1
    felt = sfm.compute_forces(*args, params=sfm.Params(person_cutoff=2.0), kinds=robot)
    d = np.linalg.norm(scene["positions"] - scene["positions"][0], axis=1)
    beyond = (d > 2.0) & (d < 6.0)
    changed = np.abs(felt.agent - short.agent).max(axis=1) > 1e-9  # (the grid's cells differ: its sums' order)
    assert changed[beyond].sum() > 3 and not changed[d >= 6.0].any()


def test_obstacle_grid_cells_list_exactly_the_boxes_that_reach_them():
    """`sfm.geometry._build_grid` against its definition: cell c lists, in ascending order, every box whose
    extent widened by the cut-off overlaps c (clipped to the grid)."""
    from sfm.geometry import _build_grid

    rng = np.random.default_rng(7)
    lo = rng.uniform(-20, 20, (40, 2))
    bbox = np.hstack([lo, lo + rng.exponential(2.0, (40, 2)) * (rng.random((40, 1)) < 0.8)])
    cutoff = 0.7
    g = _build_grid(bbox, cutoff)
    for c in range(g.nx * g.ny):
        ix, iy = c % g.nx, c // g.nx
        cx0, cy0 = np.floor((bbox[:, :2] - cutoff - g.origin) / g.cell).T
        cx1, cy1 = np.floor((bbox[:, 2:] + cutoff - g.origin) / g.cell).T
        want = np.flatnonzero((np.clip(cx0, 0, g.nx - 1) <= ix) & (ix <= np.clip(cx1, 0, g.nx - 1))
                              & (np.clip(cy0, 0, g.ny - 1) <= iy) & (iy <= np.clip(cy1, 0, g.ny - 1)))
        np.testing.assert_array_equal(g.items[g.cell_start[c]:g.cell_start[c + 1]], want)
    assert g.cell_start[-1] > len(bbox)  # boxes span several cells
