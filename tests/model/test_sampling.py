"""Test-time sampling (learned/model/sampling.py): batched k-means, direct and k-means sampling."""
from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from learned.model.networks import CVAEConfig, Generator, GeneratorConfig, config_dict
from learned.model.kmeans import _kmeans_compiled, _kmeans_numpy, kmeans
from learned.model.sampling import sample
from learned.model.options import SamplingOptions
from tests.learned_fixtures import synthetic_set

SMALL = GeneratorConfig(cvae=CVAEConfig(decoder_dims=(32, 16, 32)))


def _model(cfg: GeneratorConfig = SMALL, seed: int = 0) -> Generator:
    torch.manual_seed(seed)
    return Generator(**config_dict(cfg)).eval()


def test_kmeans_recovers_well_separated_clusters() -> None:
    rng = np.random.default_rng(0)
    B, k = 6, 20
    true = rng.uniform(-50, 50, (B, k, 2))
    labels = np.concatenate([np.arange(k), rng.integers(0, k, 1000 - k)])
    pts = true[:, labels] + rng.normal(0, 0.05, (B, 1000, 2))
    centres = kmeans(pts, k, np.random.default_rng(1))
    assert centres.shape == (B, k, 2)
    for b in range(B):
        # each true centre has exactly one found centre next to it
        d = np.linalg.norm(true[b][:, None] - centres[b][None], axis=-1)
        assert np.all(d.min(1) < 0.05) and len(set(d.argmin(1).tolist())) == k


def test_kmeans_returns_20_distinct_centres_even_with_repeated_points() -> None:
    rng = np.random.default_rng(2)
    pts = np.concatenate([rng.normal(0, 1, (3, 1000, 2)),  # a blob: no natural clusters
                          np.repeat(rng.normal(0, 1, (3, 25, 2)), 40, axis=1)])  # 25 distinct points only
    centres = kmeans(pts, 20, np.random.default_rng(3))
    for c in centres:
        assert len(np.unique(np.round(c, 9), axis=0)) == 20
    # seeded: the same generator state gives the same centres
    np.testing.assert_array_equal(centres, kmeans(pts, 20, np.random.default_rng(3)))
    with pytest.raises(ValueError, match="N >= k"):
        kmeans(pts[:, :10], 20, rng)


def test_compiled_kmeans_equals_the_numpy_one() -> None:
    """Same seeding draws, same arithmetic: the same centres, bit for bit. The sets: blobs at the scale of
    goal candidates, sets with fewer distinct points than k would like (emptied clusters re-seeded),
    heavy tails, and the same run split over threads or not, converged or stopped early."""
    from concurrent.futures import ThreadPoolExecutor

    rng = np.random.default_rng(5)
    pts = np.concatenate([rng.normal(0, 1, (60, 1000, 2)) * rng.uniform(0.1, 3.0, (60, 1, 2)) + rng.normal(0, 5, (60, 1, 2)),
                          np.repeat(rng.normal(0, 1, (4, 25, 2)), 40, axis=1),  # 25 distinct points
                          rng.standard_t(2, (4, 1000, 2))])  # far outliers
    ref = _kmeans_numpy(pts, 20, np.random.default_rng(6))
    np.testing.assert_array_equal(kmeans(pts, 20, np.random.default_rng(6)), ref)
    with ThreadPoolExecutor(2) as pool:
        np.testing.assert_array_equal(kmeans(pts, 20, np.random.default_rng(6), map_fn=pool.map, block=3), ref)
    np.testing.assert_array_equal(kmeans(pts, 20, np.random.default_rng(6), iters=2),
                                  _kmeans_numpy(pts, 20, np.random.default_rng(6), iters=2))
    # d > 2 goes to NumPy; the compiled loop handles it too (ties aside) and finds the same centres here
    wide = rng.normal(0, 1, (6, 500, 24))
    np.testing.assert_array_equal(kmeans(wide, 5, np.random.default_rng(7)), _kmeans_numpy(wide, 5, np.random.default_rng(7)))
    np.testing.assert_allclose(_kmeans_compiled(wide.astype(np.float32), 5, np.random.default_rng(7)),
                               _kmeans_numpy(wide, 5, np.random.default_rng(7)), atol=1e-6)


def test_kmeans_centres_are_the_means_of_their_clusters() -> None:
    rng = np.random.default_rng(4)
    pts = rng.normal(0, 1, (2, 300, 24))
    c = kmeans(pts, 5, rng)
    for b in range(2):
        lab = ((pts[b][:, None] - c[b][None]) ** 2).sum(-1).argmin(1)
        for j in range(5):
            np.testing.assert_allclose(c[b, j], pts[b][lab == j].mean(0), atol=1e-5)


@pytest.mark.parametrize("cfg", [SMALL, GeneratorConfig(goal_input="force", embedding_dim=16)],
                         ids=["cvae", "no-cvae"])
@pytest.mark.parametrize("method", ["direct", "kmeans"])
def test_sample_shapes_and_seeding(cfg: GeneratorConfig, method: str) -> None:
    G = _model(cfg)
    data = synthetic_set([1, 4, 2], seed=5)
    s = sample(G, data, SamplingOptions(20, method, n_candidates=100), generator=torch.Generator().manual_seed(0))
    assert s.traj.shape == s.ftraj.shape == (20, 7, 12, 2) and np.isfinite(s.traj).all()
    again = sample(G, data, SamplingOptions(20, method, n_candidates=100), generator=torch.Generator().manual_seed(0))
    np.testing.assert_array_equal(s.traj, again.traj)
    other = sample(G, data, SamplingOptions(20, method, n_candidates=100), generator=torch.Generator().manual_seed(1))
    assert not np.array_equal(s.traj, other.traj)
    for p in range(7):  # 20 distinct samples per pedestrian
        assert len(np.unique(np.round(s.traj[:, p, -1], 6), axis=0)) == 20


def test_kmeans_sampling_runs_the_generator_on_the_cluster_centres_of_the_goals() -> None:
    G = _model()
    data = synthetic_set([3, 2], seed=6)
    seen = {}
    run = G.run

    def spy(batch, goals, noise):
        seen["goals"] = goals
        return run(batch, goals, noise)

    G.run = spy
    sample(G, data, SamplingOptions(20, "kmeans", n_candidates=300),
           generator=torch.Generator().manual_seed(0), rng=np.random.default_rng(0))
    goals = seen["goals"]
    assert goals.shape == (20, 5, 2)
    # the centres are cluster means of 300 candidates: inside their spread, and 20 distinct per pedestrian
    cand = G.cvae.sample_prior(data.peds(0, 5).X_r, 300, torch.Generator().manual_seed(0))
    lo, hi = cand.min(0).values, cand.max(0).values
    assert bool(((goals >= lo) & (goals <= hi)).all())
    for p in range(5):
        assert len(torch.unique(goals[:, p], dim=0)) == 20


def test_predictions_do_not_read_the_future() -> None:
    G = _model()
    data = synthetic_set([2, 3], seed=7)
    changed = type(data)(tensors=dict(data.tensors), seq_start_end=data.seq_start_end)
    changed.tensors["future"] = data.tensors["future"] + 10.0
    changed.tensors["g_r_GT"] = data.tensors["g_r_GT"] - 10.0
    for method in ("direct", "kmeans"):
        a = sample(G, data, SamplingOptions(20, method, n_candidates=50), generator=torch.Generator().manual_seed(0))
        b = sample(G, changed, SamplingOptions(20, method, n_candidates=50), generator=torch.Generator().manual_seed(0))
        np.testing.assert_array_equal(a.traj, b.traj)


def test_window_chunks_cover_every_pedestrian_and_never_split_a_window() -> None:
    from learned.model.sampling import window_chunks

    sizes = np.array([3, 1, 7, 2, 2, 5, 1])
    ends = np.cumsum(sizes)
    sse = np.column_stack([ends - sizes, ends])
    for max_peds in (1, 4, 7, 9, 100):
        chunks = window_chunks(sse, max_peds)
        assert chunks[0][0] == 0 and chunks[-1][1] == ends[-1]
        assert all(a[1] == b[0] for a, b in zip(chunks[:-1], chunks[1:]))  # contiguous
        bounds = set(sse[:, 0].tolist()) | {int(ends[-1])}
        for start, stop in chunks:
            assert start in bounds and stop in bounds  # whole windows
            # at most max_peds unless it is a single larger window
            assert stop - start <= max_peds or (stop - start) in sizes.tolist() and [start, stop] in sse.tolist()


def test_window_shared_latents_are_shared_inside_windows_only() -> None:
    G = _model(GeneratorConfig(cvae=CVAEConfig(decoder_dims=(32, 16, 32)), latent_sharing="window"))
    data = synthetic_set([3, 1, 2], seed=8)
    batch = data.peds(0, 6)
    noise = G.noise(20, 6, torch.Generator().manual_seed(0), batch.X_rel, batch.window_of)
    for a, b, same in ((0, 1, True), (0, 2, True), (4, 5, True), (0, 3, False), (3, 4, False)):
        assert torch.equal(noise[:, a], noise[:, b]) == same
    assert len(torch.unique(noise[:, 0, 0])) == 20  # a fresh draw per sample
    # per-pedestrian sharing (the default) ignores window_of
    P = _model()
    n2 = P.noise(20, 6, torch.Generator().manual_seed(0), batch.X_rel, batch.window_of)
    assert not torch.equal(n2[:, 0], n2[:, 1])


def test_joint_clustering_of_window_shared_candidates() -> None:
    from learned.model.sampling import cluster

    rng = np.random.default_rng(9)
    # window 0: pedestrians 0, 1 whose candidate j moves together (shared latent); window 1: pedestrian 2
    z = rng.normal(0, 1, (400, 2, 2))  # [N, window, d]
    cand = np.stack([z[:, 0], 3.0 * z[:, 0] + 1.0, z[:, 1]], axis=1)  # [N, 3, 2]
    window_of = np.array([0, 0, 1])
    c = cluster(cand, 5, np.random.default_rng(1), window_of)
    assert c.shape == (5, 3, 2)
    # pedestrian 1's centres are the same affine map of pedestrian 0's: the centres are joint
    np.testing.assert_allclose(c[:, 1], 3.0 * c[:, 0] + 1.0, atol=1e-9)
    # every joint centre is the mean of the joint candidates nearest to it
    joint = cand[:, :2].reshape(400, 4)
    cj = c[:, :2].reshape(5, 4)
    lab = ((joint[:, None] - cj[None]) ** 2).sum(-1).argmin(1)
    for j in range(5):
        np.testing.assert_allclose(cj[j], joint[lab == j].mean(0), atol=1e-5)
    # a window of one pedestrian is clustered exactly as alone
    alone = cluster(cand[:, 2:], 5, np.random.default_rng(1))
    assert alone.shape == (5, 1, 2)
    with_w = cluster(cand[:, 2:], 5, np.random.default_rng(1), np.array([0]))
    np.testing.assert_allclose(with_w, alone, atol=1e-12)


@pytest.mark.parametrize("method", ["direct", "kmeans"])
def test_window_shared_sampling_gives_twins_in_a_window_the_same_samples(method: str) -> None:
    G = _model(GeneratorConfig(cvae=CVAEConfig(decoder_dims=(32, 16, 32)), latent_sharing="window"))
    data = synthetic_set([2, 1, 2], seed=10)
    tensors = {name: t.clone() for name, t in data.tensors.items()}
    for name, t in tensors.items():  # pedestrian 1 := pedestrian 0 (same window), 4 := 0 (another window)
        t[1] = t[0]
        t[4] = t[0]
    twins = type(data)(tensors=tensors, seq_start_end=data.seq_start_end)
    s = sample(G, twins, SamplingOptions(20, method, n_candidates=60),
               generator=torch.Generator().manual_seed(0), rng=np.random.default_rng(0))
    assert np.isfinite(s.traj).all() and s.traj.shape == (20, 5, 12, 2)
    np.testing.assert_allclose(s.traj[:, 1], s.traj[:, 0], atol=1e-6)  # same inputs, same draws
    assert np.abs(s.traj[:, 4] - s.traj[:, 0]).max() > 1e-3  # same inputs, other window's draws
    again = sample(G, twins, SamplingOptions(20, method, n_candidates=60),
                   generator=torch.Generator().manual_seed(0), rng=np.random.default_rng(0))
    np.testing.assert_array_equal(s.traj, again.traj)
