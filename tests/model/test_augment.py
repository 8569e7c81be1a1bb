"""Augmentation (learned/model/augment.py): a mirrored or rotated batch equals the features `sfm` computes on the
mirrored or rotated scene; every world-frame field moves with the same map."""
from __future__ import annotations

import math

import numpy as np
import pytest
from shapely import affinity
from shapely.geometry import LineString, Polygon, box

torch = pytest.importorskip("torch")

import sfm
from learned.model.augment import augment, mirror_bin_permutation, mirror_bins, transform
from tests.learned_fixtures import synthetic_set


def _scene(seed: int = 0):
    rng = np.random.default_rng(seed)
    n = 14
    pos = rng.uniform(-4, 4, (n, 2))
    vel = rng.normal(0, 0.8, (n, 2))
    vel[:3] *= 0.01  # three standing pedestrians (|v| < 0.05 m/s): reference heading +x or the caller's
    geoms = [
        box(4.5, -1.0, 6.0, 1.5),
        Polygon([(-6, -6), (-1, -5.2), (-4, -4.5), (-5.5, -1)]),  # concave
        LineString([(-3, 5), (0.5, 4.6), (3, 5.5)]),
    ]
    pos[3] = (5.0, 0.0)  # inside the box: a huge force, it must still map exactly
    return pos, vel, geoms


def _bins(pos, vel, geoms, headings=None):
    f = sfm.compute_forces(np.ascontiguousarray(pos), np.ascontiguousarray(vel), np.ascontiguousarray(pos),
                           obstacles=sfm.Obstacles.from_geometries(geoms), n_bins=4, bin_frame="heading",
                           headings=headings)
    return np.stack([f.agent_bins, f.obstacle_bins], axis=1)  # [N, 2, M, 2] as one step of R_p


def test_mirror_permutation() -> None:
    assert mirror_bin_permutation(4) == [0, 3, 2, 1]  # ahead and behind stay, left and right swap
    for m in range(1, 9):
        perm = mirror_bin_permutation(m)
        assert sorted(perm) == list(range(m)) and [perm[p] for p in perm] == list(range(m))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mirror_of_bins_equals_sfm_on_the_mirrored_scene(seed: int) -> None:
    pos, vel, geoms = _scene(seed)
    flip = np.array([1.0, -1.0])
    original = _bins(pos, vel, geoms)
    mirrored = _bins(pos * flip, vel * flip, [affinity.scale(g, 1.0, -1.0, origin=(0, 0)) for g in geoms])
    assert np.abs(original[:, 1]).max() > 1e3 and np.abs(original[:, 0]).max() > 0.1  # both sets non-trivial
    ours = mirror_bins(torch.from_numpy(original)).numpy()
    np.testing.assert_allclose(ours, mirrored, rtol=1e-9, atol=1e-9)
    assert not np.allclose(original, mirrored)  # the mirror does change the bins


@pytest.mark.parametrize("theta", [0.4, 2.0, -2.9])
def test_rotation_leaves_heading_frame_bins_unchanged(theta: float) -> None:
    pos, vel, geoms = _scene(3)
    c, s = math.cos(theta), math.sin(theta)
    R = np.array([[c, -s], [s, c]])
    rotated_geoms = [affinity.rotate(g, theta, origin=(0, 0), use_radians=True) for g in geoms]
    original = _bins(pos, vel, geoms)
    # standing pedestrians: the rotated +x is the reference heading of the rotated scene (module docstring)
    rotated = _bins(pos @ R.T, vel @ R.T, rotated_geoms, headings=np.full(len(pos), theta))
    np.testing.assert_allclose(rotated, original, rtol=1e-9, atol=1e-9)
    # ... and for moving ones even with the default +x fallback
    moving = np.linalg.norm(vel, axis=1) >= 0.05
    default = _bins(pos @ R.T, vel @ R.T, rotated_geoms)
    np.testing.assert_allclose(default[moving], original[moving], rtol=1e-9, atol=1e-9)
    assert not np.allclose(default[~moving], original[~moving])


def _rot(theta: float, flip: bool) -> torch.Tensor:
    c, s = math.cos(theta), math.sin(theta)
    R = torch.tensor([[c, -s], [s, c]], dtype=torch.float64)
    return R @ torch.diag(torch.tensor([1.0, -1.0 if flip else 1.0], dtype=torch.float64))


def test_transform_moves_every_vector_field_with_its_window() -> None:
    data = synthetic_set([2, 3, 1], seed=2)
    batch = data.select_windows(np.arange(3))
    theta = torch.tensor([0.3, 2.0, -1.0], dtype=torch.float64)
    flip = torch.tensor([False, True, True])
    out = transform(batch, theta, flip)
    for w, (a, b) in enumerate(batch.seq_start_end.tolist()):
        A = _rot(float(theta[w]), bool(flip[w]))
        for name in ("X_rel", "F_total_obs", "X_r", "f_goal", "velocity", "g_r_GT", "future", "last_pos"):
            x = getattr(batch, name)[a:b].double()
            y = getattr(out, name)[a:b].double()
            torch.testing.assert_close(y, x @ A.T, rtol=1e-5, atol=1e-5)
        if flip[w]:
            torch.testing.assert_close(out.R_p[a:b], mirror_bins(batch.R_p[a:b]))
        else:
            torch.testing.assert_close(out.R_p[a:b], batch.R_p[a:b])
    torch.testing.assert_close(out.desired_speed, batch.desired_speed)
    # consistency between fields survives: X_r is the running sum of X_rel, g_r_GT the end of the track
    torch.testing.assert_close(out.X_r, torch.cumsum(out.X_rel, dim=1), rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(out.g_r_GT, out.X_r[:, -1] + out.future[:, -1], rtol=1e-4, atol=1e-4)


def test_goal_force_of_the_transformed_track_is_the_transformed_goal_force() -> None:
    data = synthetic_set([3, 2], seed=5)
    batch = data.select_windows(np.arange(2))
    out = transform(batch, torch.tensor([1.1, -0.4], dtype=torch.float64), torch.tensor([True, False]))
    X_r, v = out.X_r.double().numpy(), out.velocity.double().numpy()
    P, T, _ = X_r.shape
    goals = np.repeat(X_r[:, -1:], T, axis=1)
    f = sfm.goal_force(X_r.reshape(-1, 2), v.reshape(-1, 2), goals.reshape(-1, 2),
                       np.repeat(out.desired_speed.double().numpy(), T), np.full(P * T, 1.52))
    np.testing.assert_allclose(f.reshape(P, T, 2), out.f_goal.double().numpy(), rtol=1e-4, atol=1e-4)


def test_augment_draws_from_the_generator_and_honours_its_switches() -> None:
    data = synthetic_set([2, 2, 2, 2], seed=1)
    batch = data.select_windows(np.arange(4))
    a = augment(batch, torch.Generator().manual_seed(3))
    b = augment(batch, torch.Generator().manual_seed(3))
    torch.testing.assert_close(a.X_rel, b.X_rel)
    assert not torch.allclose(a.X_rel, batch.X_rel)
    none = augment(batch, torch.Generator().manual_seed(3), rotate=False, mirror=False)
    torch.testing.assert_close(none.X_rel, batch.X_rel)
    torch.testing.assert_close(none.R_p, batch.R_p)
    mirror_only = augment(batch, torch.Generator().manual_seed(3), rotate=False)
    # a mirror only ever negates y
    assert torch.equal(mirror_only.X_rel[..., 0], batch.X_rel[..., 0])
    assert torch.equal(mirror_only.X_rel[..., 1].abs(), batch.X_rel[..., 1].abs())
    # the same two draws per window whatever the switches: the random stream does not depend on them
    g1, g2 = torch.Generator().manual_seed(9), torch.Generator().manual_seed(9)
    augment(batch, g1)
    augment(batch, g2, rotate=False, mirror=False)
    assert torch.equal(g1.get_state(), g2.get_state())
