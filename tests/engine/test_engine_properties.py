"""Physical properties of the forces: symmetry, bins, the approach cone, equilibrium (SPEC 2.1-2.6)."""
from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely import affinity
from shapely.geometry import LineString, Polygon, box

import sfm
from tests.scenes import random_obstacles, random_scene

WORLD_FIELDS = ("goal", "agent", "obstacle", "total")


def _rotation(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def _forces(scene, geometries, **kw):
    return sfm.compute_forces(
        scene["positions"], scene["velocities"], scene["goals"], obstacles=sfm.Obstacles.from_geometries(geometries),
        kinds=scene["kinds"], desired_speed=scene["desired_speed"], headings=scene["headings"], **kw,
    )


def _transform(scene, geometries, angle, shift):
    rot = _rotation(angle)
    moved = dict(scene)
    for key in ("positions", "goals"):
        moved[key] = scene[key] @ rot.T + shift
    moved["velocities"] = scene["velocities"] @ rot.T
    moved["headings"] = scene["headings"] + angle
    geoms = [affinity.translate(affinity.rotate(g, angle, origin=(0, 0), use_radians=True), *shift) for g in geometries]
    return moved, geoms


def _close(a, b, scale):
    bound = 1e-7 * (scale + np.abs(b).reshape(len(b), -1).max(axis=1, initial=0)) + 1e-12
    err = np.abs(a - b).reshape(len(a), -1).max(axis=1, initial=0)
    assert np.all(err <= bound), f"rows {np.flatnonzero(err > bound)} differ by {err[err > bound]}"


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 30),
    angle=st.floats(-math.pi, math.pi),
    shift=st.tuples(st.floats(-50, 50), st.floats(-50, 50)),
)
def test_rotation_and_translation_equivariance(seed, n, angle, shift):
    rng = np.random.default_rng(seed)
    scene = random_scene(rng, n)
    geometries = random_obstacles(rng, 12.0)
    moved, moved_geoms = _transform(scene, geometries, angle, np.array(shift))
    rot = _rotation(angle)
    a = _forces(scene, geometries)
    b = _forces(moved, moved_geoms)
    scale = np.linalg.norm(a.total, axis=1) + np.abs(a.agent_bins).sum(axis=(1, 2)) + np.abs(a.obstacle_bins).sum(axis=(1, 2))
    for name in WORLD_FIELDS:
        _close(getattr(b, name), getattr(a, name) @ rot.T, scale)
    _close(b.agent_bins, a.agent_bins @ rot.T, scale)
    _close(b.obstacle_bins, a.obstacle_bins @ rot.T, scale)
    # Heading-frame bins do not move at all.
    ha = _forces(scene, geometries, bin_frame="heading")
    hb = _forces(moved, moved_geoms, bin_frame="heading")
    _close(hb.agent_bins, ha.agent_bins, scale)
    _close(hb.obstacle_bins, ha.obstacle_bins, scale)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 40), n_bins=st.integers(1, 12),
       frame=st.sampled_from(["world", "heading"]))
def test_bins_sum_to_totals(seed, n, n_bins, frame):
    rng = np.random.default_rng(seed)
    scene = random_scene(rng, n)
    f = _forces(scene, random_obstacles(rng, 12.0), n_bins=n_bins, bin_frame=frame)
    agent, obstacle = f.agent, f.obstacle
    if frame == "heading":
        c, s = np.cos(f.headings), np.sin(f.headings)
        agent = np.column_stack([c * agent[:, 0] + s * agent[:, 1], -s * agent[:, 0] + c * agent[:, 1]])
        obstacle = np.column_stack([c * obstacle[:, 0] + s * obstacle[:, 1], -s * obstacle[:, 0] + c * obstacle[:, 1]])
    scale_a = np.abs(f.agent_bins).sum(axis=(1, 2))[:, None]
    scale_o = np.abs(f.obstacle_bins).sum(axis=(1, 2))[:, None]
    assert np.all(np.abs(f.agent_bins.sum(axis=1) - agent) <= 1e-12 * (1 + scale_a))
    assert np.all(np.abs(f.obstacle_bins.sum(axis=1) - obstacle) <= 1e-12 * (1 + scale_o))
    assert f.agent_bins.shape == (n, n_bins, 2)


def test_bins_put_each_direction_in_its_sector():
    """An obstacle straight ahead pushes back (bin 2 of 4); one on the left pushes right (bin 3)."""
    walls = [LineString([(2.0, -5.0), (2.0, 5.0)])]  # 2 m ahead of an agent walking +x
    f = sfm.compute_forces([[0.0, 0.0]], [[1.0, 0.0]], [[-5.0, 0.0]], obstacles=sfm.Obstacles.from_geometries(walls))
    assert np.flatnonzero(np.abs(f.obstacle_bins[0]).sum(axis=1)).tolist() == [2]
    walls = [LineString([(-5.0, 1.0), (5.0, 1.0)])]  # on its left
    f = sfm.compute_forces([[0.0, 0.0]], [[1.0, 0.0]], [[5.0, 0.0]], obstacles=sfm.Obstacles.from_geometries(walls))
    assert np.flatnonzero(np.abs(f.obstacle_bins[0]).sum(axis=1)).tolist() == [3]
    h = sfm.compute_forces([[0.0, 0.0]], [[0.0, 1.0]], [[5.0, 0.0]], obstacles=sfm.Obstacles.from_geometries(walls),
                           bin_frame="heading")
    # Walking +y towards the wall at y = 1: the push is straight back in the heading frame.
    np.testing.assert_allclose(h.obstacle_bins[0, 2], [-np.linalg.norm(h.obstacle[0]), 0.0], atol=1e-12)


def _pair_force(xq, vq, vp=(1.0, 0.0)):
    f = sfm.compute_forces([[0.0, 0.0], xq], [vp, vq], [[100.0, 0.0], [-100.0, 0.0]])
    return f.agent[0]


def test_cone_walking_away_gives_no_zanlungo_force():
    # q ahead of p and faster in the same direction: it walks away.
    assert np.all(_pair_force((2.0, 0.0), (2.0, 0.0)) == 0.0)
    # q behind p, walking away backwards.
    assert np.all(_pair_force((-2.0, 0.0), (-1.0, 0.0)) == 0.0)


def test_cone_passing_at_sixty_degrees_gives_no_force_but_forty_does():
    # Relative velocity of q at 60 degrees from r_qp (outside the pi/4 cone): no force.
    r = np.array([-3.0, 0.0])  # x_p - x_q with q at (3, 0)
    for angle_deg, expect_zero in ((60.0, True), (40.0, False)):
        a = math.radians(angle_deg)
        w = 1.5 * np.array([-math.cos(a), math.sin(a)])  # angle(w, r) = angle_deg
        assert math.isclose(math.degrees(math.acos(np.dot(w, r) / (np.linalg.norm(w) * 3))), angle_deg)
        vp = np.array([0.5, 0.0])
        f = _pair_force((3.0, 0.0), vp + w, vp)
        assert np.all(f == 0.0) == expect_zero


def test_lone_agent_at_desired_velocity_feels_nothing():
    f = sfm.compute_forces([[1.0, 2.0]], [[0.6, 0.8]], [[4.0, 6.0]], desired_speed=1.0)
    assert np.all(f.agent == 0.0) and np.all(f.obstacle == 0.0)
    np.testing.assert_allclose(f.total, 0.0, atol=1e-15)  # (3, 4) / 5 * 1.0 - (0.6, 0.8) up to rounding


def test_goal_force_matches_equation_one():
    f = sfm.compute_forces([[0.0, 0.0]], [[0.2, 0.0]], [[0.0, 10.0]], desired_speed=1.3, k=2.0)
    np.testing.assert_allclose(f.goal[0], 2.0 * (np.array([0.0, 1.3]) - np.array([0.2, 0.0])))
    on_goal = sfm.compute_forces([[3.0, 3.0]], [[0.5, 0.0]], [[3.0, 3.0]])
    np.testing.assert_allclose(on_goal.goal[0], -1.52 * np.array([0.5, 0.0]))


def test_zanlungo_pair_matches_hand_computation():
    # p at origin walking +x at 1 m/s; q at (4, 0.5) walking -x at 1 m/s.
    r = np.array([-4.0, -0.5])
    w = np.array([-2.0, 0.0])
    t = np.dot(r, w) / np.dot(w, w)  # 2 s
    dprime = r - w * t  # (0, -0.5)
    expected = 1.13 * (1.0 / t) * math.exp(-np.linalg.norm(r) / 0.71) * dprime / np.linalg.norm(dprime)
    f = sfm.compute_forces([[0.0, 0.0], [4.0, 0.5]], [[1.0, 0.0], [-1.0, 0.0]], [[9.0, 0.0], [-9.0, 0.0]])
    np.testing.assert_allclose(f.agent[0], expected, rtol=1e-13)
    assert f.time_to_collision[0] == 2.0
    predicted = sfm.compute_forces([[0.0, 0.0], [4.0, 0.5]], [[1.0, 0.0], [-1.0, 0.0]], [[9.0, 0.0], [-9.0, 0.0]],
                                   params=sfm.Params(delta="predicted"))
    np.testing.assert_allclose(predicted.agent[0], expected * math.exp((np.linalg.norm(r) - 0.5) / 0.71), rtol=1e-13)


def test_robot_pair_uses_robot_parameters():
    # Helbing isotropic model: f = A exp((d - dist) / B) with (A, B, d) of the pair (person <- robot).
    params = sfm.Params(agent_model="helbing")
    f = sfm.compute_forces([[0.0, 0.0], [1.0, 0.0]], np.zeros((2, 2)), [[0.0, 0.0], [1.0, 0.0]],
                           kinds=[0, 1], params=params)
    np.testing.assert_allclose(f.agent[0], [-2.66 * math.exp((0.4 - 1.0) / 0.79), 0.0], rtol=1e-13)
    np.testing.assert_allclose(f.agent[1], [2.66 * math.exp((0.4 - 1.0) / 0.79), 0.0], rtol=1e-13)


def test_u_shaped_corridor_pushes_from_both_walls():
    """SPEC 2.2: one U-shaped polygon around a 2 m corridor; the centre line feels both walls equally."""
    u = Polygon([(0, -2), (10, -2), (10, 2), (0, 2), (0, 1), (9, 1), (9, -1), (0, -1)])
    obstacles = sfm.Obstacles.from_geometries([u])
    f = sfm.compute_forces([[4.0, 0.0]], [[0.0, 0.0]], [[4.0, 0.0]], obstacles=obstacles)
    one_wall = 10.0 * math.exp((0.2 - 1.0) / 0.1)
    assert abs(f.obstacle[0, 1]) < 1e-12 * one_wall
    # Both walls act: the lower wall pushes +y (bin 1, left), the upper one -y (bin 3). The outer faces of
    # the 1 m thick walls, 2 m away, are local minima of the distance too and add their e^-10 share, exactly
    # as SPEC 2.2 words the rule.
    back_face = 10.0 * math.exp((0.2 - 2.0) / 0.1)
    np.testing.assert_allclose(f.obstacle_bins[0, 1], [0.0, one_wall + back_face], rtol=1e-12)
    np.testing.assert_allclose(f.obstacle_bins[0, 3], [0.0, -(one_wall + back_face)], rtol=1e-12)
    assert f.obstacle[0, 0] == 0.0  # the end of the U is 5 m away, beyond the 3 m cut-off


def test_wall_of_collinear_segments_acts_once():
    single = sfm.Obstacles.from_geometries([LineString([(0, 0), (10, 0)])])
    xs = np.linspace(0, 10, 51)
    split = sfm.Obstacles.from_geometries([LineString(np.column_stack([xs, np.zeros(51)]))])
    as_box = sfm.Obstacles.from_geometries([Polygon([(0, 0), *[(x, 0) for x in xs[1:]], (10, -5), (0, -5)])])
    # Beside the middle of a segment, beside a shared vertex exactly, and past the end.
    points = np.array([[3.1, 0.5], [4.0, 0.5], [5.0, 0.7], [11.0, 0.4], [-0.5, -0.3]])
    n = len(points)
    kw = dict(velocities=np.zeros((n, 2)), goals=points)
    a = sfm.compute_forces(points, obstacles=single, **kw)
    b = sfm.compute_forces(points, obstacles=split, **kw)
    np.testing.assert_allclose(b.obstacle, a.obstacle, rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(a.obstacle[2], [0.0, 10.0 * math.exp((0.2 - 0.7) / 0.1)], rtol=1e-12)
    c = sfm.compute_forces(points[:3], np.zeros((3, 2)), points[:3], obstacles=as_box)
    np.testing.assert_allclose(c.obstacle, a.obstacle[:3], rtol=1e-12)


def test_convex_polygon_acts_once_from_its_nearest_point():
    obstacles = sfm.Obstacles.from_geometries([box(0, 0, 1, 1)])
    # Diagonally off a corner: one force from the corner.
    f = sfm.compute_forces([[1.3, 1.4]], [[0.0, 0.0]], [[1.3, 1.4]], obstacles=obstacles)
    d = math.hypot(0.3, 0.4)
    np.testing.assert_allclose(f.obstacle[0], 10 * math.exp((0.2 - d) / 0.1) * np.array([0.3, 0.4]) / d, rtol=1e-12)


def test_inside_a_polygon_pushes_out_through_the_nearest_side():
    obstacles = sfm.Obstacles.from_geometries([box(0, 0, 4, 2)])
    f = sfm.compute_forces([[1.0, 0.3]], [[0.0, 0.0]], [[1.0, 0.3]], obstacles=obstacles)
    np.testing.assert_allclose(f.obstacle[0], [0.0, -10 * math.exp((0.2 + 0.3) / 0.1)], rtol=1e-12)
    deep = sfm.Obstacles.from_geometries([box(-500, -500, 500, 500)])
    g = sfm.compute_forces([[0.0, 0.0]], [[0.0, 0.0]], [[1.0, 0.0]], obstacles=deep)
    assert np.all(np.isfinite(g.total)) and np.linalg.norm(g.obstacle) > 1e100


def test_obstacles_beyond_the_cutoff_are_skipped():
    obstacles = sfm.Obstacles.from_geometries([LineString([(-5, 3.01), (5, 3.01)]), LineString([(-5, -2.99), (5, -2.99)])])
    f = sfm.compute_forces([[0.0, 0.0]], [[0.0, 0.0]], [[0.0, 0.0]], obstacles=obstacles)
    np.testing.assert_allclose(f.obstacle[0], [0.0, 10 * math.exp((0.2 - 2.99) / 0.1)], rtol=1e-12)
