"""Test-time sampling (learned/sampling.py): batched k-means, direct and k-means sampling, and the
``sofgan``/``fsofgan`` predictors in the evaluation registry."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from learned.checkpoint import save_generator
from learned.model import CVAEConfig, Generator, GeneratorConfig, config_dict
from learned.sampling import kmeans, make_predictor, register_predictors, sample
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
    s = sample(G, data, 20, method, generator=torch.Generator().manual_seed(0), n_candidates=100)
    assert s.traj.shape == s.ftraj.shape == (20, 7, 12, 2) and np.isfinite(s.traj).all()
    again = sample(G, data, 20, method, generator=torch.Generator().manual_seed(0), n_candidates=100)
    np.testing.assert_array_equal(s.traj, again.traj)
    other = sample(G, data, 20, method, generator=torch.Generator().manual_seed(1), n_candidates=100)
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
    sample(G, data, 20, "kmeans", generator=torch.Generator().manual_seed(0), rng=np.random.default_rng(0),
           n_candidates=300)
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
        a = sample(G, data, 20, method, generator=torch.Generator().manual_seed(0), n_candidates=50)
        b = sample(G, changed, 20, method, generator=torch.Generator().manual_seed(0), n_candidates=50)
        np.testing.assert_array_equal(a.traj, b.traj)


def test_predictor_on_a_real_test_split(tmp_path: Path) -> None:
    from learned.data import load_split
    from learned.evaluate import evaluate_windows, predictors

    G = _model()
    save_generator(tmp_path / "eth", G, {"obstacles": "mask"})
    w = load_split("eth", "test")
    predict = make_predictor("traj", weights=tmp_path, method="direct")
    pred = predict(w, 20, np.random.default_rng(0))
    assert pred.shape == (20, w.num_peds, 12, 2)
    # absolute positions: an untrained generator still starts near the last observed position
    assert np.median(np.linalg.norm(pred[:, :, 0] - np.asarray(w.obs)[None, :, -1], axis=-1)) < 2.0
    register_predictors(weights=tmp_path, method="direct")
    assert {"sofgan", "fsofgan"} <= set(predictors())
    r = evaluate_windows(w, "fsofgan", 20, np.random.default_rng(0))
    assert r["num_pedestrians"] == 364 and np.isfinite(r["scene_mode"]["ade"])
    with pytest.raises(ValueError, match="no SoFGAN weights"):
        make_predictor(weights=tmp_path / "nowhere")(w, 20, np.random.default_rng(0))
